"""Linear algebra of the C step, shared by the guard and the resolved rate: the one-sided Jacobi SVD that stands
for LAPACK's, and the active-set loop of :func:`rhnc.arms.resolved_rate.resolved_rate`.
"""

from __future__ import annotations

import numpy as np

from rhnc.arms.resolved_rate import BOUND_TOL
from rhnc.export.cstep.literals import lit

__all__ = ["held_rows_body", "held_svd_source", "jacobi_svd_body"]


def jacobi_svd_body(T: str, A: str, V: str, rows: str, cols: str, per_column: str = "") -> str:
    """The body of a one-sided Jacobi SVD of the ``rows x cols`` C array ``A``, rotated in place until its columns
    are orthogonal, the rotations accumulated in ``V`` (``cols x cols``), the column norms (the singular values)
    left in ``sv``; ``per_column``: C appended after each ``sv[c]`` is set."""
    f = "f" if T == "float" else ""
    eps = float(np.finfo(np.float32 if T == "float" else np.float64).eps)
    return f"""    {T} fro = {lit(0.0, T)};
    int sweep, p, r, c;
    for (r = 0; r < {cols}; ++r) {{
        for (c = 0; c < {cols}; ++c) {{
            {V}[r][c] = r == c ? {lit(1.0, T)} : {lit(0.0, T)};
        }}
    }}
    for (r = 0; r < {rows}; ++r) {{
        for (c = 0; c < {cols}; ++c) {{
            fro += {A}[r][c] * {A}[r][c];
        }}
    }}
    for (sweep = 0; sweep < 60; ++sweep) {{
        int rotated = 0;
        for (p = 0; p < {cols} - 1; ++p) {{
            for (c = p + 1; c < {cols}; ++c) {{
                {T} al = {lit(0.0, T)}, be = {lit(0.0, T)}, ga = {lit(0.0, T)}, zeta, t, cs, sn;
                for (r = 0; r < {rows}; ++r) {{
                    al += {A}[r][p] * {A}[r][p];
                    be += {A}[r][c] * {A}[r][c];
                    ga += {A}[r][p] * {A}[r][c];
                }}
                /* converged pair, or a column that is zero to rounding (rotating noise would never converge) */
                if (ga == {lit(0.0, T)} || fabs{f}(ga) <= {lit(eps, T)} * sqrt{f}(al * be) || al <= {lit((64 * eps) ** 2, T)} * fro
                    || be <= {lit((64 * eps) ** 2, T)} * fro) {{
                    continue;
                }}
                rotated = 1;
                zeta = (be - al) / ({lit(2.0, T)} * ga);
                t = fabs{f}(zeta) > {lit(1e15 if T == "double" else 1e7, T)}
                        ? {lit(0.5, T)} / zeta
                        : copysign{f}({lit(1.0, T)}, zeta) / (fabs{f}(zeta) + sqrt{f}({lit(1.0, T)} + zeta * zeta));
                cs = {lit(1.0, T)} / sqrt{f}({lit(1.0, T)} + t * t);
                sn = cs * t;
                for (r = 0; r < {rows}; ++r) {{
                    const {T} wp = {A}[r][p], wc = {A}[r][c];
                    {A}[r][p] = cs * wp - sn * wc;
                    {A}[r][c] = sn * wp + cs * wc;
                }}
                for (r = 0; r < {cols}; ++r) {{
                    const {T} vp = {V}[r][p], vc = {V}[r][c];
                    {V}[r][p] = cs * vp - sn * vc;
                    {V}[r][c] = sn * vp + cs * vc;
                }}
            }}
        }}
        if (!rotated) {{
            break;
        }}
    }}
    for (c = 0; c < {cols}; ++c) {{
        {T} acc = {lit(0.0, T)};
        for (r = 0; r < {rows}; ++r) {{
            acc += {A}[r][c] * {A}[r][c];
        }}
        sv[c] = sqrt{f}(acc);{per_column}
    }}"""


def held_svd_source(name: str, T: str) -> str:
    """``static void <name>_svd(int h, T W[NK][NJ], T V[NJ][NJ], T sv[NJ])``: the one-sided Jacobi SVD of the held
    constraint rows (the guard's and the resolved rate's)."""
    return f"""/* One-sided Jacobi SVD of the held rows A (h x NJ): A V = W with orthogonal columns; |W_j| the singular values. */
static void {name}_svd(int h, {T} W[NK][NJ], {T} V[NJ][NJ], {T} sv[NJ])
{{
{jacobi_svd_body(T, "W", "V", "h", "NJ")}
}}"""


def held_rows_body(name: str, T: str, task: str, speed_max: float) -> str:
    """The C of :func:`rhnc.arms.resolved_rate.resolved_rate` after its input ``x`` is set: the ``task`` call solved
    again with each constraint row it breaks held at its bound, then ``qd`` scaled to ``speed_max`` and into the
    bounds that admit 0, into ``out``."""
    f = "f" if T == "float" else ""
    z0, tol = lit(0.0, T), lit(BOUND_TOL, T)
    return f"""    for (i = 0; i < NK; ++i) {{
        held[i] = 0;
        b[i] = {z0};
    }}
    for (it = 0; it < NJ; ++it) {{
        {task}
        any = 0;
        {name}_gmul(qd, g);
        for (i = 0; i < NK; ++i) {{
            over[i] = !held[i] && (g[i] < lo[i] - {tol} || g[i] > hi[i] + {tol});
            any |= over[i];
        }}
        if (!any) {{
            break;
        }}
        for (i = 0; i < NK; ++i) {{
            if (over[i]) {{
                b[i] = g[i] < lo[i] ? lo[i] : (g[i] > hi[i] ? hi[i] : g[i]);
                held[i] = 1;
            }}
        }}
    }}
    peak = {z0};
    for (j = 0; j < NJ; ++j) {{
        peak = fabs{f}(qd[j]) > peak ? fabs{f}(qd[j]) : peak;
    }}
    if (peak > {lit(speed_max, T)}) {{
        s = {lit(speed_max, T)} / peak;
    }}
    for (i = 0; i < NK; ++i) {{ /* g = G qd of the final qd (the loop ends with it, by break or exhaustion) */
        const {T} lo0 = (lo[i] < {z0} ? lo[i] : {z0}) - {tol}; /* each row met to within BOUND_TOL */
        const {T} hi0 = (hi[i] > {z0} ? hi[i] : {z0}) + {tol};
        const {T} gi = g[i];
        {T} ratio = {lit(1.0, T)};
        if (gi > hi0) {{
            ratio = hi0 / gi;
        }} else if (gi < lo0) {{
            ratio = lo0 / gi;
        }}
        s = ratio < s ? ratio : s;
    }}
    for (j = 0; j < NJ; ++j) {{
        out[j] = s * qd[j];
    }}"""
