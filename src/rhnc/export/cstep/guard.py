"""The joint-limit guard of the C step: the bounds on the next command (joint limits, coupled constraints, the
commands in flight, speed limits) and the identity-task solve, with the linear algebra of
:mod:`rhnc.export.cstep.linalg`.
"""

from __future__ import annotations

import numpy as np

from rhnc.arms.resolved_rate import JointConstraints
from rhnc.export.cstep.linalg import held_rows_body, held_svd_source
from rhnc.export.cstep.literals import arr, lit
from rhnc.online.loop import LIMIT_MARGIN

__all__ = ["bounds_source", "gmul_source", "guard_source", "identity_solve_source"]


def gmul_source(G: np.ndarray, name: str, T: str) -> str:
    """``static void <name>_gmul(const T v[NJ], T out[NK])``: ``out = G v`` with the zeros of ``G`` left out and
    its ones as no multiplication (mostly joint-limit rows: one entry each), the sums in ``j`` order as the dense
    loop has them."""
    rows = []
    for i, row in enumerate(np.asarray(G, dtype=np.float64)):
        terms = [f"v[{j}]" if g == 1.0 else f"{lit(g, T)} * v[{j}]" for j, g in enumerate(row) if g != 0.0]
        rows.append(f"    out[{i}] = {' + '.join(terms) if terms else lit(0.0, T)};")
    return f"""static void {name}_gmul(const {T} v[NJ], {T} out[NK])
{{
{chr(10).join(rows)}
}}"""


def bounds_source(cfg, arm, name: str, T: str) -> str:
    """The constraint rows ``G``, their bounds and margins, and ``static void <name>_bounds(...)``: the bounds
    ``lo <= G u <= hi`` on the next joint command (:meth:`rhnc.online.loop.Loop._safe_bounds`)."""
    cons = JointConstraints.of_arm(arm)
    G, lo, hi = cons.G, cons.lo, cons.hi
    pc = cfg.plant
    margins = LIMIT_MARGIN * np.linalg.norm(G, axis=1)
    qd_max = np.asarray(arm.qd_max, dtype=np.float64)
    speed_rows = ""
    if np.isfinite(qd_max).any():
        speed_rows = "".join(
            f"""
    hi[{j}] = hi[{j}] < {lit(v, T)} ? hi[{j}] : {lit(v, T)};
    lo[{j}] = lo[{j}] > {lit(-v, T)} ? lo[{j}] : {lit(-v, T)};
    lo[{j}] = lo[{j}] < hi[{j}] ? lo[{j}] : hi[{j}];"""
            for j, v in enumerate(qd_max)
            if np.isfinite(v)
        )
    L, gs, delay = pc.delay_steps + pc.guard_steps, pc.guard_steps, pc.delay_steps
    return f"""static const {T} {name}_G[NK][NJ] = {arr(G, T)};
static const {T} {name}_GLO[NK] = {arr(lo, T)};
static const {T} {name}_GHI[NK] = {arr(hi, T)};
static const {T} {name}_GM[NK] = {arr(margins, T)}; /* LIMIT_MARGIN * |G row| */

{gmul_source(G, name, T)}

/* rhnc.online.loop.Loop._safe_bounds: bounds lo <= G u <= hi on the next command (constraint_velocity_bounds with the
 * {delay} command(s) in flight and the {gs} sent before them as possibly in flight, then the speed limits) */
static void {name}_bounds(const {name}_step_state *st, const {T} q[NJ], const {T} qd[NJ], {T} lo[NK], {T} hi[NK])
{{
    {T} y[NJ], z[NK], g[NK], up[NK], down[NK];
    int i, j, h;
    for (j = 0; j < NJ; ++j) {{
        {T} flight = {lit(0.0, T)};
        for (h = {gs}; h < {L}; ++h) {{ /* the newest delay_steps commands sent */
            flight += st->sent[(st->head + h) % {max(L, 1)}][j];
        }}
        y[j] = q[j] + {lit(pc.servo_tau, T)} * qd[j] + {lit(cfg.dynamics.dt, T)} * flight;
    }}
    {name}_gmul(y, z);
    for (i = 0; i < NK; ++i) {{
        up[i] = {lit(0.0, T)};
        down[i] = {lit(0.0, T)};
    }}
    for (h = 0; h < {gs}; ++h) {{ /* the older guard_steps commands: each only towards its bound */
        {name}_gmul(st->sent[(st->head + h) % {max(L, 1)}], g);
        for (i = 0; i < NK; ++i) {{
            if (g[i] > {lit(0.0, T)}) {{
                up[i] += g[i];
            }} else {{
                down[i] += g[i];
            }}
        }}
    }}
    for (i = 0; i < NK; ++i) {{
        up[i] = {lit(cfg.dynamics.dt, T)} * up[i];
        down[i] = {lit(cfg.dynamics.dt, T)} * down[i];
        lo[i] = ({name}_GLO[i] + {name}_GM[i] - z[i] - down[i]) / {lit(cfg.dynamics.dt, T)};
        hi[i] = ({name}_GHI[i] - {name}_GM[i] - z[i] - up[i]) / {lit(cfg.dynamics.dt, T)};
        lo[i] = lo[i] < hi[i] ? lo[i] : hi[i];
    }}{speed_rows}
}}"""


def identity_solve_source(cfg, name: str, T: str) -> str:
    """``static void <name>_guard_solve(...)``: the nearest command within the bounds, by the identity-task
    :func:`rhnc.arms.resolved_rate.resolved_rate` (and its task solution ``<name>_task``)."""
    f = "f" if T == "float" else ""
    pc = cfg.plant
    eps = float(np.finfo(np.float32 if T == "float" else np.float64).eps)
    rank_tol = 1e-9 if T == "double" else 1e-5  # rhnc.arms.resolved_rate._RANK_TOL; float cannot resolve 1e-9
    return f"""/* rhnc.arms.resolved_rate._task_solution on the identity task: the held rows met (least squares, minimum norm), then
 * x in their null space: qd = A^+ b + Z Z' (x - A^+ b) */
static void {name}_task(const {T} x[NJ], const int held[NK], const {T} b[NK], {T} qd[NJ])
{{
    {T} W[NK][NJ], V[NJ][NJ], sv[NJ], bh[NK], q0[NJ], d[NJ], smax = {lit(0.0, T)};
    int i, j, c, h = 0;
    for (i = 0; i < NK; ++i) {{
        if (held[i]) {{
            for (j = 0; j < NJ; ++j) {{
                W[h][j] = {name}_G[i][j];
            }}
            bh[h] = b[i];
            ++h;
        }}
    }}
    if (h == 0) {{
        for (j = 0; j < NJ; ++j) {{
            qd[j] = x[j];
        }}
        return;
    }}
    {name}_svd(h, W, V, sv);
    for (c = 0; c < NJ; ++c) {{
        smax = sv[c] > smax ? sv[c] : smax;
    }}
    for (j = 0; j < NJ; ++j) {{
        q0[j] = {lit(0.0, T)};
    }}
    for (c = 0; c < NJ; ++c) {{ /* numpy.linalg.lstsq: singular values above eps * max(h, NJ) * smax */
        if (sv[c] > {lit(eps, T)} * ({T})(h > NJ ? h : NJ) * smax) {{
            {T} wb = {lit(0.0, T)};
            for (i = 0; i < h; ++i) {{
                wb += W[i][c] * bh[i];
            }}
            wb = wb / (sv[c] * sv[c]);
            for (j = 0; j < NJ; ++j) {{
                q0[j] += V[j][c] * wb;
            }}
        }}
    }}
    for (j = 0; j < NJ; ++j) {{
        d[j] = x[j] - q0[j];
        qd[j] = {lit(0.0, T)};
    }}
    for (c = 0; c < NJ; ++c) {{ /* Z Z' (x - q0), Z the null space of the held rows (rank by _RANK_TOL): the held
                                 * coordinates of Z are exact zeros when the rows are joint limits, so those of qd
                                 * are their bounds exactly, as with LAPACK */
        if (!(sv[c] > {lit(rank_tol, T)} * (smax > {lit(1.0, T)} ? smax : {lit(1.0, T)}))) {{
            {T} vd = {lit(0.0, T)};
            for (j = 0; j < NJ; ++j) {{
                vd += V[j][c] * d[j];
            }}
            for (j = 0; j < NJ; ++j) {{
                qd[j] += V[j][c] * vd;
            }}
        }}
    }}
    for (j = 0; j < NJ; ++j) {{
        qd[j] = q0[j] + qd[j];
    }}
}}

/* rhnc.arms.resolved_rate.resolved_rate(I, u, lo, hi, G=G, speed_max=...): rows that u would break held at their
 * bounds and re-solved, then the whole vector scaled to the speed limit and into the bounds that admit 0 */
static void {name}_guard_solve(const {T} u[NJ], const {T} lo[NK], const {T} hi[NK], {T} out[NJ])
{{
    {T} x[NJ], qd[NJ], g[NK], b[NK], peak = {lit(0.0, T)}, s = {lit(1.0, T)};
    int held[NK], over[NK], it, i, j, any;
    for (j = 0; j < NJ; ++j) {{
        x[j] = isfinite(u[j]) ? u[j] : {lit(0.0, T)};
        peak = fabs{f}(x[j]) > peak ? fabs{f}(x[j]) : peak;
    }}
    if (peak > {lit(1.0e3, T)}) {{ /* XDOT_MAX */
        for (j = 0; j < NJ; ++j) {{
            x[j] = x[j] * ({lit(1.0e3, T)} / peak);
        }}
    }}
{held_rows_body(name, T, f"{name}_task(x, held, b, qd);", pc.joint_speed_max)}
}}"""


def guard_source(cfg, arm, name: str, T: str, identity_solve: bool = True) -> str:
    """The bounds, the SVD of the held rows and (``identity_solve``) the identity-task resolved-rate solve of
    :class:`rhnc.online.actuation.GuardedDirect`'s guard."""
    text = bounds_source(cfg, arm, name, T) + "\n\n" + held_svd_source(name, T)
    return text + "\n\n" + identity_solve_source(cfg, name, T) if identity_solve else text + "\n"
