"""The sines and cosines of the generated C: one loop over the joint angles that compilers vectorise, in float.

The network's angle features and the arm's kinematics (a residual controller's law, the C step) take the cosine and
sine of every joint angle. ``<math.h>``'s ``sincosf`` is a call per angle (about 5 ns each here, 70 ns of the
iCub joint controller's 0.43 us call for its 2 x 7); in float :func:`sincos_def` writes one loop over the angles with
Cephes' ``sinf``/``cosf`` (Moshier: the argument reduced by pi/4 in three parts, exact for ``|x| <= 8192``, then
the minimax polynomials of degree 7 and 8 on ``[-pi/4, pi/4]``; relative error below 2 ulp), branch-free so that
it vectorises, and ``<math.h>`` for the angles beyond 8192 rad or not finite. The loop reads the angles where
they are, however many: gathering them into a zeroed block of 8 first (as it did) writes each angle on its own and
reads the block back as one vector, which the processor cannot forward from the pending stores, so it waits for
them (the iCub's 7 angles: 27 ns that way, 11 ns read in place, ``-O3 -march=native``; at ``-O2``, where GCC
vectorises only loops of a fixed count, the block of 8 was 37 ns and the scalar loop is 48 ns). ``-D<NAME>_EXACT_TRIG`` uses
``<math.h>`` throughout. In double the loop is ``<math.h>``'s ``cos`` and ``sin`` (so the C step equals the NumPy
loop, which calls the same functions, to rounding).
"""

from __future__ import annotations

__all__ = ["TRIG_REDUCED_MAX", "sincos_def"]

TRIG_REDUCED_MAX = 8192.0  # [rad]: the float loop's reduction is exact up to here (Cephes sinf.c)


def sincos_def(name: str, T: str) -> str:
    """``static inline void <name>_sincos(const T *x, T *c, T *s, int n)``: ``c[j] = cos(x[j])``,
    ``s[j] = sin(x[j])`` for ``j < n``."""
    up = name.upper()
    exact = f"""static inline void {name}_sincos(const {T} *x, {T} *c, {T} *s, int n)
{{
    int j;
    for (j = 0; j < n; ++j) {{
        c[j] = cos{"f" if T == "float" else ""}(x[j]);
        s[j] = sin{"f" if T == "float" else ""}(x[j]);
    }}
}}"""
    if T == "double":
        return "/* cos and sin of n angles (<math.h>) */\n" + exact
    return f"""/* cos and sin of n angles: Cephes' sinf/cosf (see rhnc.export.c_trig), <math.h> beyond {TRIG_REDUCED_MAX:g} rad */
#ifdef {up}_EXACT_TRIG
{exact}
#else
static inline void {name}_sincos(const float *x, float *c, float *s, int n)
{{
    int j;
    for (j = 0; j < n; ++j) {{ /* the octant's choices as bit operations: no branch, so it vectorises */
        union {{
            float f;
            uint32_t u;
        }} X, A, S, C;
        uint32_t k, sb, cb, swap;
        float y, r, z, a;
        X.f = x[j];
        A.u = X.u & 0x7fffffffu; /* |x|, its bits clamped to {TRIG_REDUCED_MAX:g}'s (beyond, or NaN: redone below) */
        A.u = A.u < 0x46000000u ? A.u : 0x46000000u;
        a = A.f;
        k = ((uint32_t)(int32_t)(a * 1.27323954473516f) + 1u) & ~1u; /* even octant of a * 4 / pi */
        y = (float)(int32_t)k;
        r = ((a - y * 0.78515625f) - y * 2.4187564849853515625e-4f) - y * 3.77489497744594108e-8f;
        z = r * r;
        swap = 0u - ((k >> 1) & 1u); /* all ones in octants 2 and 6: cos(x) is +-sin(r) */
        S.f = r + r * z * (-1.6666654611e-1f + z * (8.3321608736e-3f + z * -1.9515295891e-4f));
        C.f = 1.0f - 0.5f * z
              + z * z * (4.166664568298827e-2f + z * (-1.388731625493765e-3f + z * 2.443315711809948e-5f));
        sb = (C.u & swap) | (S.u & ~swap);
        cb = (S.u & swap) | (C.u & ~swap);
        S.u = sb ^ ((((k >> 2) ^ (X.u >> 31)) & 1u) << 31);
        C.u = cb ^ ((((k >> 2) ^ (k >> 1)) & 1u) << 31);
        s[j] = S.f;
        c[j] = C.f;
    }}
    for (j = 0; j < n; ++j) {{
        if (!(fabsf(x[j]) <= {TRIG_REDUCED_MAX:.1f}f)) {{
            c[j] = cosf(x[j]);
            s[j] = sinf(x[j]);
        }}
    }}
}}
#endif"""
