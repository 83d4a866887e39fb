"""The tanh of the generated C network: branch free, so that a loop over a layer vectorises.

:func:`tanh_def` is ``static T <name>_tanh(T a)`` (``-D<NAME>_EXACT_TANH``: ``<math.h>``'s instead),
:func:`tanh_n_def` its application to a whole padded layer, :func:`tanh_source` the definition alone (for a
benchmark); :data:`TANH_MAX_ERROR` is its measured accuracy.
"""

from __future__ import annotations

__all__ = ["TANH_MAX_ERROR", "tanh_def", "tanh_n_def", "tanh_source"]

# Largest error of the generated tanh, measured against x87 long-double tanhl: in float exhaustively over every
# float in [0, 10] (odd symmetry exact), in double on 2e7 points spread over [0, 25] and down to 2^-60.
# <math.h>'s tanhf/tanh measured the same way: 2.19 and 2.17 ulp.
TANH_MAX_ERROR = {"float": {"ulp": 1.33, "abs": 7.9e-8}, "double": {"ulp": 2.49, "abs": 2.8e-16}}

# tanh without branches, so that a loop over a layer vectorises: |a| is clamped (19 in double, 9 in float, beyond
# which tanh rounds to 1), exp(2|a|) = 2^k exp(r) by Cephes' reduction and polynomial (S. Moshier), 2^k built in
# the exponent bits, tanh = (e - 1) / (e + 1); below 0.625 Cephes' odd rational (double) or polynomial (float)
# form instead, chosen by a mask; the sign put back by its bit. Needs IEEE 754 binary32/binary64 (the layout of
# float/double on every FPU rhnc targets); -D<NAME>_EXACT_TANH uses <math.h> instead.
_TANH = {
    "double": """static double NAME_tanh(double a)
{
#ifdef UPPER_EXACT_TANH
    return tanh(a);
#else
    union { double d; uint64_t u; } v, s, n, m;
    uint64_t sign, small;
    double z, x, k, r, rr, p, q, ss, n1, d1, n2, d2;
    v.d = a;
    sign = v.u & 0x8000000000000000u;
    v.u &= 0x7fffffffffffffffu;
    v.u = v.u < 0x4033000000000000u ? v.u : 0x4033000000000000u; /* z = min(|a|, 19) */
    z = v.d;
    x = 2.0 * z;
    s.d = x * 1.4426950408889634074 + 6755399441055744.0; /* k = round(x / ln 2) in the low bits */
    k = s.d - 6755399441055744.0;
    s.u = (s.u << 52) + ((uint64_t)1023 << 52); /* 2^k */
    r = (x - k * 6.93145751953125e-1) - k * 1.42860682030941723212e-6;
    rr = r * r;
    p = r * ((1.26177193074810590878e-4 * rr + 3.02994407707441961300e-2) * rr + 9.99999999999999999910e-1);
    q = ((3.00198505138664455042e-6 * rr + 2.52448340349684104192e-3) * rr + 2.27265548208155028766e-1) * rr
        + 2.00000000000000000009e0;
    n1 = s.d * (q + p) - (q - p); /* exp(2z) - 1 = (2^k (q + p) - (q - p)) / (q - p) */
    d1 = s.d * (q + p) + (q - p);
    ss = z * z;
    d2 = ((ss + 1.12811678491632931402e2) * ss + 2.23548839060100448583e3) * ss + 4.84406305325125486048e3;
    n2 = z * d2
         + z * ss * ((-9.64399179425052238628e-1 * ss - 9.92877231001918586564e1) * ss - 1.61468768441708447952e3);
    small = (uint64_t)0 - (uint64_t)(v.u < 0x3fe4000000000000u); /* all ones when z < 0.625 */
    n.d = n2;
    m.d = n1;
    n.u = (n.u & small) | (m.u & ~small);
    n1 = n.d;
    n.d = d2;
    m.d = d1;
    n.u = (n.u & small) | (m.u & ~small);
    n.d = n1 / n.d;
    n.u |= sign;
    return n.d;
#endif
}""",
    "float": """static float NAME_tanh(float a)
{
#ifdef UPPER_EXACT_TANH
    return tanhf(a);
#else
    union { float f; uint32_t u; } v, s, t, w;
    uint32_t sign, small;
    float z, x, k, r, e, p, ss, l;
    v.f = a;
    sign = v.u & 0x80000000u;
    v.u &= 0x7fffffffu;
    v.u = v.u < 0x41100000u ? v.u : 0x41100000u; /* z = min(|a|, 9) */
    z = v.f;
    x = 2.0f * z;
    s.f = x * 1.44269504088896341f + 12582912.0f; /* k = round(x / ln 2) in the low bits */
    k = s.f - 12582912.0f;
    s.u = (s.u << 23) + ((uint32_t)127 << 23); /* 2^k */
    r = (x - k * 0.693359375f) + k * 2.12194440e-4f;
    e = (((((1.9875691500e-4f * r + 1.3981999507e-3f) * r + 8.3334519073e-3f) * r + 4.1665795894e-2f) * r
          + 1.6666665459e-1f) * r + 5.0000001201e-1f) * r * r + r + 1.0f;
    l = 1.0f - 2.0f / (s.f * e + 1.0f);
    ss = z * z;
    p = ((((-5.70498872745e-3f * ss + 2.06390887954e-2f) * ss - 5.37397155531e-2f) * ss + 1.33314422036e-1f) * ss
         - 3.33332819422e-1f) * ss * z + z;
    small = 0u - (uint32_t)(v.u < 0x3f200000u); /* all ones when z < 0.625 */
    t.f = l;
    w.f = p;
    t.u = ((w.u & small) | (t.u & ~small)) | sign;
    return t.f;
#endif
}""",
}

# tanh over a whole (padded) layer: one call site of NAME_tanh, so it is inlined and the loop vectorised; the
# inner loop's fixed count keeps that true at -O2 too. Not cloned per call site (GCC's -O3 -fipa-cp-clone would
# make a copy per block count, which for one or two blocks it compiles five times slower).
_TANH_N = """UPPER_NOCLONE
static void NAME_tanh_n(T *v, int blocks)
{
    int b, i;
    for (b = 0; b < blocks; ++b) {
        T *w = v + LANES * b;
        for (i = 0; i < LANES; ++i) {
            w[i] = NAME_tanh(w[i]);
        }
    }
}"""


def tanh_source(name: str, precision: str) -> str:
    """The C definition of ``static T <name>_tanh(T a)``, the tanh the generated code uses (with the
    ``#include <stdint.h>`` it needs)."""
    return "#include <stdint.h>\n\n" + tanh_def(name, precision)


def tanh_def(name: str, precision: str) -> str:
    """``static T <name>_tanh(T a)`` in ``precision`` (``"double"`` or ``"float"``)."""
    return _TANH[precision].replace("NAME", name).replace("UPPER", name.upper())


def tanh_n_def(name: str, precision: str, lanes: int) -> str:
    """``static void <name>_tanh_n(T *v, int blocks)``: tanh over ``blocks`` vectors of ``lanes`` elements."""
    return (
        _TANH_N.replace("UPPER", name.upper())
        .replace("NAME", name)
        .replace("LANES", str(lanes))
        .replace("T *", precision + " *")
    )
