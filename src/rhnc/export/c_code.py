"""C building blocks of the generated network (:mod:`rhnc.export.c`): literals, initialisers, the layers.

The weights are stored transposed, one contiguous row per input, each row padded with zeros to a whole number of
vectors (:data:`VECTOR_BYTES`), so that a layer is a sequence of ``a += W[j] * x[j]`` over whole vectors. Under
GCC or Clang that loop is written with vector types (:func:`layer_code`: one variant per vector width of
:data:`VARIANTS`, register-blocked by :func:`blocking`); any other compiler takes the plain-loop version of the
same arithmetic.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "VARIANTS",
    "VECTOR_BYTES",
    "array",
    "blocking",
    "layer_code",
    "lanes",
    "literal",
    "padded",
    "padded_columns",
    "plain_layer",
    "vector_layer",
    "weight_arrays",
]

VECTOR_BYTES = 64  # every weight row and activation buffer is a whole number of these
# the vector widths the generated code is written for, chosen at compile time by what the target has (bytes)
VARIANTS = (
    (64, "defined(__AVX512F__)"),
    (32, "defined(__AVX__)"),
    (16, "defined(__SSE2__) || defined(__ARM_NEON) || defined(__aarch64__) || defined(__ALTIVEC__)"),
)


def lanes(precision: str, vbytes: int = VECTOR_BYTES) -> int:
    """Elements of one vector of ``vbytes`` bytes in ``precision``."""
    return vbytes // (8 if precision == "double" else 4)


def padded(width: int, precision: str) -> int:
    """``width`` rounded up to a whole number of vectors."""
    v = lanes(precision)
    return -(-width // v) * v


def literal(value: float, precision: str) -> str:
    """A C literal that parses back to exactly ``value`` rounded to ``precision`` (shortest round-trip digits).

    Finite values only (the arrays are checked): their repr always holds a ``.`` or an exponent.
    """
    return str(np.float32(value)) + "f" if precision == "float" else repr(float(value))


def array(values: np.ndarray, precision: str, indent: str = "    ") -> str:
    """Brace initialiser of a 1-D or 2-D array, one row per line."""
    if values.ndim == 1:
        return "{" + ", ".join(literal(v, precision) for v in values) + "}"
    rows = (indent + array(r, precision) for r in values)
    return "{\n" + ",\n".join(rows) + "\n}"


def padded_columns(a: np.ndarray, precision: str) -> np.ndarray:
    """``a`` (1-D, or 2-D by rows) with zero columns appended up to a whole number of vectors."""
    width = padded(a.shape[-1], precision)
    pad = [(0, 0)] * (a.ndim - 1) + [(0, width - a.shape[-1])]
    return np.pad(a, pad)


def blocking(nv: int, nin: int) -> tuple[int, int]:
    """Vector accumulators per block ``R`` (a divisor of ``nv``, at most 8) and interleaved partial sums ``P``
    over the inputs, so that ``R * P`` (about 8) independent multiply-add chains hide the latency."""
    r = max(d for d in range(1, min(nv, 8) + 1) if nv % d == 0)
    p = max(1, min(8 // r, nin))
    return r, p


def vector_layer(name, T, i, src, out, nin, nout, vbytes) -> str:
    """Layer ``i`` with vectors of ``vbytes``: ``out = B + sum_j W[j] * src[j]`` (register-blocked)."""
    nv = nout // lanes(T, vbytes)
    r, p = blocking(nv, nin)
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


def plain_layer(name, T, i, src, out, nin, nout) -> str:
    """Layer ``i`` in plain C99: the same arithmetic as :func:`vector_layer` one element at a time."""
    return f"""    for (i = 0; i < {nout}; ++i) {{  /* layer {i} */
        {out}[i] = {name}_B{i}[i];
    }}
    for (j = 0; j < {nin}; ++j) {{
        const {T} xj = {src}[j];
        for (i = 0; i < {nout}; ++i) {{
            {out}[i] += {name}_W{i}[j][i] * xj;
        }}
    }}"""


def weight_arrays(name: str, T: str, w: dict, sizes: list[int]) -> str:
    """The ``static const`` definitions of every layer's transposed, padded weights ``W<i>`` and biases ``B<i>``
    (``sizes``: the input width, then each layer's output width)."""
    up = name.upper()
    return "\n".join(
        f"static const {T} {name}_W{i}[{sizes[i - 1]}][{padded(sizes[i], T)}] {up}_ALIGN = "
        f"{array(padded_columns(w[f'W{i}'].T, T), T)};\n"
        f"static const {T} {name}_B{i}[{padded(sizes[i], T)}] {up}_ALIGN = "
        f"{array(padded_columns(w[f'b{i}'], T), T)};"
        for i in range(1, len(sizes))
    )


def layer_code(name: str, T: str, sizes: list[int]) -> tuple[str, str]:
    """The preprocessor selection of the vector width (``<NAME>_VECTOR``, the vector type) and the layers' code,
    one branch per vector width and the plain C99 one, each layer followed by its tanh."""
    up = name.upper()
    variants = []
    for vbytes, cond in VARIANTS:
        code = []
        for i in range(1, len(sizes)):
            src = "z" if i == 1 else f"h{i - 1}"
            code.append(vector_layer(name, T, i, src, f"h{i}", sizes[i - 1], padded(sizes[i], T), vbytes))
            code.append(f"    {name}_tanh_n(h{i}, {padded(sizes[i], T) // lanes(T)});")
        variants.append((vbytes, cond, "\n".join(code)))
    plain = []
    for i in range(1, len(sizes)):
        src = "z" if i == 1 else f"h{i - 1}"
        plain.append(plain_layer(name, T, i, src, f"h{i}", sizes[i - 1], padded(sizes[i], T)))
        plain.append(f"    {name}_tanh_n(h{i}, {padded(sizes[i], T) // lanes(T)});")
    layers = (
        "".join(
            f"#{'if' if v == 0 else 'elif'} {up}_VECTOR == {vbytes}\n{code}\n"
            for v, (vbytes, _, code) in enumerate(variants)
        )
        + "#else\n"
        + "\n".join(plain)
        + "\n#endif"
    )
    select = (
        "".join(
            f"#{'if' if v == 0 else 'elif'} !defined({up}_PORTABLE) && defined(__GNUC__) && ({cond})\n"
            f"#define {up}_VECTOR {vbytes}\ntypedef {T} {name}_vec __attribute__((vector_size({vbytes})));\n"
            for v, (vbytes, cond, _) in enumerate(variants)
        )
        + f"#else\n#define {up}_VECTOR 0\n#endif\n"
    )
    return select, layers
