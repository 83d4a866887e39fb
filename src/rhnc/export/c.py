"""C99 source of the receding-horizon law ``mu_0``: a header, a source file, an example and a Makefile.

The generated function ``int <name>_control(const T x[N], T u[M])`` (``T``
``float`` or ``double``) holds the stage-0 weights as ``static const``
arrays, allocates nothing, keeps no mutable state (so it is reentrant) and
needs only ``<math.h>`` and ``<stdint.h>``. A state with a NaN or infinite component gives the
zero command and return value 1; otherwise it returns 0. Every command is
finite and within ``[-U_j, U_j]`` (in float, each ``U_j`` rounded down to a float).

Speed (issue 20, ``benchmarks/bench_c_floor.py``): the weights are stored transposed, one contiguous row per
input, each row padded with zeros to a whole number of 32-byte vectors, so that a layer is a sequence of
``a += W[j] * x[j]`` over whole vectors: no reduction, hence nothing the compiler may not reorder. Under GCC or
Clang that loop is written with vector types, register-blocked (up to 8 vector accumulators, and for a narrow
layer interleaved partial sums over ``j`` so the multiply-add latency is hidden); any other C99 compiler, or
``-D<NAME>_PORTABLE``, takes the plain-loop version of the same arithmetic. ``tanh`` is evaluated branch free on
whole layers so that it vectorises too (see :data:`TANH_MAX_ERROR`); ``-D<NAME>_EXACT_TANH`` uses
``<math.h>``'s instead. Build with ``-O2`` or ``-O3``; ``-march=native`` (or at least ``-mavx2 -mfma``) lets the
compiler use the vector units.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rhnc.export._layout import FORMULA, bound, check_name, command_layout, stage_arrays, state_layout
from rhnc.policy.network import INPUT_CLIP
from rhnc.problems.factory import layout_for

__all__ = ["PRECISIONS", "TANH_MAX_ERROR", "VECTOR_BYTES", "c_sources", "export_c", "padded", "tanh_source"]

PRECISIONS = ("double", "float")

VECTOR_BYTES = 64  # every weight row and activation buffer is a whole number of these
# the vector widths the generated code is written for, chosen at compile time by what the target has (bytes)
_VARIANTS = (
    (64, "defined(__AVX512F__)"),
    (32, "defined(__AVX__)"),
    (16, "defined(__SSE2__) || defined(__ARM_NEON) || defined(__aarch64__) || defined(__ALTIVEC__)"),
)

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
    return "#include <stdint.h>\n\n" + _tanh_def(name, precision)


def _tanh_def(name: str, precision: str) -> str:
    return _TANH[precision].replace("NAME", name).replace("UPPER", name.upper())


def lanes(precision: str, vbytes: int = VECTOR_BYTES) -> int:
    """Elements of one vector of ``vbytes`` bytes in ``precision``."""
    return vbytes // (8 if precision == "double" else 4)


def padded(width: int, precision: str) -> int:
    """``width`` rounded up to a whole number of vectors."""
    v = lanes(precision)
    return -(-width // v) * v


def _literal(value: float, precision: str) -> str:
    """A C literal that parses back to exactly ``value`` rounded to ``precision`` (shortest round-trip digits).

    Finite values only (the arrays are checked): their repr always holds a ``.`` or an exponent.
    """
    return str(np.float32(value)) + "f" if precision == "float" else repr(float(value))


def _array(values: np.ndarray, precision: str, indent: str = "    ") -> str:
    """Brace initialiser of a 1-D or 2-D array, one row per line."""
    if values.ndim == 1:
        return "{" + ", ".join(_literal(v, precision) for v in values) + "}"
    rows = (indent + _array(r, precision) for r in values)
    return "{\n" + ",\n".join(rows) + "\n}"


def c_sources(ctrl, name: str = "rhnc_policy", precision: str = "double", source: str = "") -> dict[str, str]:
    """The generated files as ``{file name: text}``.

    Parameters
    ----------
    ctrl
        A :class:`rhnc.policy.runtime.Controller`.
    name
        Prefix of the files, the function and the macros (a C identifier).
    precision
        ``"double"`` or ``"float"``: the type ``T`` of the state, the command, the weights and the arithmetic.
    source
        The controller file's name, quoted in the header.
    """
    name = check_name(name)
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    cfg, w = ctrl.config, stage_arrays(ctrl, 0)
    T, up = precision, name.upper()
    zero = _literal(0.0, T)
    u_max = np.broadcast_to(bound(ctrl.u_max, T), (ctrl.m,))
    n, m, k, depth = ctrl.n, ctrl.m, ctrl.angles, ctrl.depth
    widths = [w[f"W{i}"].shape[0] for i in range(1, depth + 1)]
    float_note = (
        "\n * (A double beyond the float range becomes infinite when converted to float, so it counts as non-finite.)"
        if T == "float"
        else ""
    )

    rows = [
        f" *   x[{s['index']}]  {s['name']:<7} {'[' + s['unit'] + ']':<8} scale s = {w['scale'][s['index']]:<10.6g} "
        f"{s['meaning']}"
        for s in state_layout(cfg)
    ]
    cmds = [
        f" *   u[{c['index']}]  {c['name']:<7} {'[' + c['unit'] + ']':<8} {c['meaning']}" for c in command_layout(cfg)
    ]
    header = f"""/* {name}.h: receding-horizon neural controller generated by rhnc from {source or "a controller file"}.
 *
 * Task '{cfg.task.name}' (arm {cfg.task.arm}, chain order {cfg.task.order}), trained for a control period
 * dt = {ctrl.dt:g} s. This is stage 0, mu_0, of the T = {ctrl.stages} stage networks: the receding-horizon law
 * u = mu_0(x), applied afresh at every control step.
 *
 * State x[{n}] ({up}_N): {_state_words(cfg)}:
{chr(10).join(rows)}{_feature_words(k, up, name)}
 * Command u[{m}] ({up}_M), component j bounded by |u[j]| <= U[j], U = {{{", ".join(repr(float(b)) for b in u_max)}}}
 * (largest: {up}_U_MAX):
{chr(10).join(cmds)}
 *
 * Evaluation ({" x ".join(map(str, widths))} hidden units, {T} arithmetic, no pseudo-inverse nor kinematics):
 *   {FORMULA}
 *
 * Return value: 0 if every x[j] is finite; 1 if some x[j] is NaN or infinite, and then u is all zero.{float_note}
 * Every u[j] written is finite and within [-U[j], U[j]].
 * No heap, no global mutable state (reentrant, thread-safe), only <math.h> and <stdint.h>: link with -lm.
 * Fast: -O3 -march=native -ffp-contract=fast (vector layers and tanh); -D{up}_PORTABLE: plain C99 loops;
 * -D{up}_EXACT_TANH: <math.h>'s tanh (the generated one is within {TANH_MAX_ERROR[T]["ulp"]} ulp).
 * Do not compile with -ffast-math or -ffinite-math-only: they remove the non-finite test.
 */
#ifndef {up}_H
#define {up}_H

#ifdef __cplusplus
extern "C" {{
#endif

#define {up}_N {n}
#define {up}_M {m}
#define {up}_ANGLES {k}
#define {up}_N_IN {n + 2 * k}
{chr(10).join(f"#define {up}_HIDDEN{'' if i == 1 else i} {h}" for i, h in enumerate(widths, start=1))}
#define {up}_U_MAX {_literal(float(u_max.max()), T)}
#define {up}_DT {_literal(ctrl.dt, T)}

int {name}_control(const {T} x[{up}_N], {T} u[{up}_M]);

#ifdef __cplusplus
}}
#endif

#endif /* {up}_H */
"""
    sizes = [n + 2 * k] + widths + [m]
    weights = "\n".join(
        f"static const {T} {name}_W{i}[{sizes[i - 1]}][{padded(sizes[i], T)}] {up}_ALIGN = "
        f"{_array(_padded_columns(w[f'W{i}'].T, T), T)};\n"
        f"static const {T} {name}_B{i}[{padded(sizes[i], T)}] {up}_ALIGN = "
        f"{_array(_padded_columns(w[f'b{i}'], T), T)};"
        for i in range(1, depth + 2)
    )
    buffers = "\n".join(f"    {T} h{i}[{padded(sizes[i], T)}] {up}_ALIGN;" for i in range(1, depth + 2))
    trig = (
        ""
        if not k
        else f"""
    for (j = 0; j < {up}_ANGLES; ++j) {{
        z[{up}_N + j] = cos(x[j]);
        z[{up}_N + {up}_ANGLES + j] = sin(x[j]);
    }}"""
    )
    if T == "float":
        trig = trig.replace("cos(", "cosf(").replace("sin(", "sinf(")
    variants = []
    for vbytes, cond in _VARIANTS:
        code = []
        for i in range(1, depth + 2):
            src = "z" if i == 1 else f"h{i - 1}"
            code.append(_vector_layer(name, T, i, src, f"h{i}", sizes[i - 1], padded(sizes[i], T), vbytes))
            code.append(f"    {name}_tanh_n(h{i}, {padded(sizes[i], T) // lanes(T)});")
        variants.append((vbytes, cond, "\n".join(code)))
    plain = []
    for i in range(1, depth + 2):
        src = "z" if i == 1 else f"h{i - 1}"
        plain.append(_plain_layer(name, T, i, src, f"h{i}", sizes[i - 1], padded(sizes[i], T)))
        plain.append(f"    {name}_tanh_n(h{i}, {padded(sizes[i], T) // lanes(T)});")
    layer_code = (
        "".join(
            f"#{'if' if v == 0 else 'elif'} {up}_VECTOR == {vbytes}\n{code}\n"
            for v, (vbytes, _, code) in enumerate(variants)
        )
        + "#else\n"
        + "\n".join(plain)
        + "\n#endif"
    )
    vector_select = (
        "".join(
            f"#{'if' if v == 0 else 'elif'} !defined({up}_PORTABLE) && defined(__GNUC__) && ({cond})\n"
            f"#define {up}_VECTOR {vbytes}\ntypedef {T} {name}_vec __attribute__((vector_size({vbytes})));\n"
            for v, (vbytes, cond, _) in enumerate(variants)
        )
        + f"#else\n#define {up}_VECTOR 0\n#endif\n"
    )
    out = f"h{depth + 1}"
    lanes_ = lanes(T)
    body = f"""/* {name}.c: generated by rhnc; see {name}.h for the state layout, units and bound. */
#include <math.h>
#include <stdint.h>

#include "{name}.h"

/* Under GCC/Clang on a target with SIMD the layers use vector types as wide as the target's (AVX-512, AVX,
 * SSE2/NEON); -D{up}_PORTABLE (or any other compiler or target) takes plain C99 loops over the same arrays. */
{vector_select}#ifdef __GNUC__
#define {up}_ALIGN __attribute__((aligned({VECTOR_BYTES})))
#else
#define {up}_ALIGN
#endif
#if defined(__GNUC__) && !defined(__clang__)
#define {up}_NOCLONE __attribute__((noclone))
#else
#define {up}_NOCLONE
#endif

/* Stage-0 weights of rhnc.policy.network, transposed: W<i>[j] holds the weights from input j to every unit of layer i
 * (columns padded with zeros to whole vectors of {lanes_}), B<i> the biases (padded likewise); input scaling S
 * (N_IN); bounds U (M). */
static const {T} {name}_S[{up}_N_IN] = {_array(w["scale"], T)};
{weights}
static const {T} {name}_U[{up}_M] = {_array(u_max, T)};
static const {T} {name}_CLIP = {_literal(INPUT_CLIP, T)};

{_tanh_def(name, T)}

{_TANH_N.replace("UPPER", up).replace("NAME", name).replace("LANES", str(lanes_)).replace("T *", T + " *")}

int {name}_control(const {T} x[{up}_N], {T} u[{up}_M])
{{
    {T} z[{up}_N_IN];
{buffers}
    int i, j;

    for (j = 0; j < {up}_N; ++j) {{
        if (!isfinite(x[j])) {{
            for (i = 0; i < {up}_M; ++i) {{
                u[i] = {zero};
            }}
            return 1;
        }}
        z[j] = x[j];
    }}{trig}
    for (j = 0; j < {up}_N_IN; ++j) {{
        /* s * x overflows to +-inf for huge x; the clip brings it back */
        z[j] = {name}_S[j] * z[j];
        if (z[j] > {name}_CLIP) {{
            z[j] = {name}_CLIP;
        }} else if (z[j] < -{name}_CLIP) {{
            z[j] = -{name}_CLIP;
        }}
    }}
{layer_code}
    for (i = 0; i < {up}_M; ++i) {{
        u[i] = {name}_U[i] * {out}[i];
    }}
    return 0;
}}
"""
    first = next(s for s in state_layout(cfg) if s["unit"] == "m")  # the first position error
    where = (
        ""
        if first["index"] == 0
        else f"\n    x[{first['index']}] = {_literal(0.05, T)};  /* joints at 0 rad, at rest */"
    )
    example = f"""/* Example: one call of the generated controller. Build and run: make && ./example */
#include <math.h>
#include <stdio.h>

#include "{name}.h"

int main(void)
{{
    /* the target 5 cm away along the first axis, both at rest: {first["name"]} = 0.05 m, the rest 0 */
    {T} x[{up}_N] = {{{_literal(0.05 if first["index"] == 0 else 0.0, T)}}};
    {T} u[{up}_M];
    int j;
    int rc;
{where}
    rc = {name}_control(x, u);

    printf("x = (");
    for (j = 0; j < {up}_N; ++j) {{
        printf("%s%g", j ? ", " : "", (double)x[j]);
    }}
    printf(") -> u = (");
    for (j = 0; j < {up}_M; ++j) {{
        printf("%s%g", j ? ", " : "", (double)u[j]);
    }}
    printf("), return %d\\n", rc);

    /* a lost measurement (NaN) gives the zero command and a non-zero return value */
    x[0] = ({T})NAN;
    rc = {name}_control(x, u);
    printf("x[0] = NaN -> u[0] = %g, return %d\\n", (double)u[0], rc);
    return 0;
}}
"""
    makefile = f"""# Builds the example around the generated controller {name}.c (C99, no dependency but libm).
CC ?= cc
# -O3 -ffp-contract=fast: vectorised, with fused multiply-adds; add -march=native (or -mavx2 -mfma) for this CPU.
CFLAGS ?= -std=c99 -Wall -Wextra -O3 -ffp-contract=fast

example: main.o {name}.o
\t$(CC) $(CFLAGS) -o $@ main.o {name}.o -lm

main.o: main.c {name}.h
\t$(CC) $(CFLAGS) -c main.c

{name}.o: {name}.c {name}.h
\t$(CC) $(CFLAGS) -c {name}.c

clean:
\trm -f example main.o {name}.o

.PHONY: clean
"""
    return {f"{name}.h": header, f"{name}.c": body, "main.c": example, "Makefile": makefile}


def _padded_columns(a: np.ndarray, precision: str) -> np.ndarray:
    """``a`` (1-D, or 2-D by rows) with zero columns appended up to a whole number of vectors."""
    width = padded(a.shape[-1], precision)
    pad = [(0, 0)] * (a.ndim - 1) + [(0, width - a.shape[-1])]
    return np.pad(a, pad)


def _blocking(nv: int, nin: int) -> tuple[int, int]:
    """Vector accumulators per block ``R`` (a divisor of ``nv``, at most 8) and interleaved partial sums ``P``
    over the inputs, so that ``R * P`` (about 8) independent multiply-add chains hide the latency."""
    r = max(d for d in range(1, min(nv, 8) + 1) if nv % d == 0)
    p = max(1, min(8 // r, nin))
    return r, p


def _vector_layer(name, T, i, src, out, nin, nout, vbytes) -> tuple[str, str]:
    """Layer ``i`` with vectors of ``vbytes``: ``out = B + sum_j W[j] * src[j]`` (register-blocked)."""
    nv = nout // lanes(T, vbytes)
    r, p = _blocking(nv, nin)
    v = f"{name}_vec"
    acc = [[f"c{a}_{b}" for b in range(p)] for a in range(r)]
    decl = ", ".join(f"{acc[a][0]} = bv[b + {a}]" for a in range(r))
    if p > 1:
        decl += ", " + ", ".join(f"{acc[a][b]} = zero" for a in range(r) for b in range(1, p))
    lines = [
        f"    {{  /* layer {i}: {nin} inputs, {nout} outputs = {nv} vectors in blocks of {r}, {p} partial sums */",
        f"        const {v} *wv = (const {v} *)(const void *){name}_W{i};",
        f"        const {v} *bv = (const {v} *)(const void *){name}_B{i};",
        f"        {v} *ov = ({v} *)(void *){out};",
        *([f"        const {v} zero = {{0}};"] if p > 1 else []),
        "        int b;",
        f"        for (b = 0; b < {nv}; b += {r}) {{",
        f"            {v} {decl};",
    ]
    body = []
    for q in range(p):
        body.append(f"                const {T} x{q} = {src}[j + {q}];")
        body.append(f"                const {v} *w{q} = wv + (j + {q}) * {nv} + b;")
    for q in range(p):
        body += [f"                {acc[a][q]} += w{q}[{a}] * x{q};" for a in range(r)]
    if p > 1:
        lines.append(f"            for (j = 0; j + {p} <= {nin}; j += {p}) {{")
        lines += body
        lines.append("            }")
        lines.append(f"            for (; j < {nin}; ++j) {{")
    else:
        lines.append(f"            for (j = 0; j < {nin}; ++j) {{")
    lines += [
        f"                const {T} x0 = {src}[j];",
        f"                const {v} *w0 = wv + j * {nv} + b;",
        *[f"                {acc[a][0]} += w0[{a}] * x0;" for a in range(r)],
        "            }",
    ]
    for a in range(r):
        terms = acc[a]
        while len(terms) > 1:  # pairwise
            terms = [
                f"({terms[t]} + {terms[t + 1]})" if t + 1 < len(terms) else terms[t] for t in range(0, len(terms), 2)
            ]
        lines.append(f"            ov[b + {a}] = {terms[0]};")
    lines += ["        }", "    }"]
    return "\n".join(lines)


def _plain_layer(name, T, i, src, out, nin, nout) -> str:
    """Layer ``i`` in plain C99: the same arithmetic as :func:`_vector_layer` one element at a time."""
    return f"""    for (i = 0; i < {nout}; ++i) {{  /* layer {i} */
        {out}[i] = {name}_B{i}[i];
    }}
    for (j = 0; j < {nin}; ++j) {{
        const {T} xj = {src}[j];
        for (i = 0; i < {nout}; ++i) {{
            {out}[i] += {name}_W{i}[j][i] * xj;
        }}
    }}"""


def _state_words(cfg) -> str:
    return layout_for(cfg).describe()


def _feature_words(k: int, up: str, name: str) -> str:
    if not k:
        return ""
    return (
        f"\n * The networks also see cos x[j] and sin x[j] of the first {up}_ANGLES = {k} entries (the angles),\n"
        f" * scaled by S[{up}_N + j] and S[{up}_N + {up}_ANGLES + j]: computed inside {name}_control."
    )


def export_c(
    ctrl, out_dir: str | Path, name: str = "rhnc_policy", precision: str = "double", source: str = ""
) -> list[Path]:
    """Write ``out_dir/<name>.h``, ``<name>.c``, ``main.c`` and ``Makefile`` (see :func:`c_sources`)."""
    files = c_sources(ctrl, name, precision, source)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for fname, text in files.items():
        (out / fname).write_text(text)
        paths.append(out / fname)
    return paths
