"""The general resolved-rate step of a Cartesian controller's C step (:func:`rhnc.arms.resolved_rate.resolved_rate`
with the position Jacobian, damping, held constraint rows and the secondary velocity of a redundant arm).
"""

from __future__ import annotations

import math

import numpy as np

from rhnc.arms.resolved_rate import JointConstraints
from rhnc.export.cstep.linalg import held_rows_body, jacobi_svd_body
from rhnc.export.cstep.literals import arr, lit

__all__ = ["resolved_rate_source"]


def resolved_rate_source(cfg, arm, name: str, T: str) -> str:
    """The general resolved-rate step (:func:`rhnc.arms.resolved_rate.resolved_rate` with ``J``, damping and the
    secondary velocity) and :func:`rhnc.arms.resolved_rate.secondary_velocity`."""
    f = "f" if T == "float" else ""
    pc = cfg.plant
    cons = JointConstraints.of_arm(arm)
    norms = np.linalg.norm(cons.G, axis=1)
    eps = float(np.finfo(np.float32 if T == "float" else np.float64).eps)
    rank_tol = 1e-9 if T == "double" else 1e-5
    d = float(pc.damping)
    z0 = lit(0.0, T)
    secondary = ""
    if arm.n_joints > arm.nc:
        secondary = f"""
static const {T} {name}_QHOME[NJ] = {arr(arm.q_home, T)};
static const {T} {name}_GN[NK] = {arr(norms, T)};

/* rhnc.arms.resolved_rate.secondary_velocity: towards the home posture, away from the constraints within 15 deg */
static void {name}_secondary(const {T} q[NJ], {T} out[NJ])
{{
    {T} g[NK];
    int i, j;
    for (j = 0; j < NJ; ++j) {{
        out[j] = {lit(pc.posture_gain, T)} * ({name}_QHOME[j] - q[j]);
    }}
    {name}_gmul(q, g);
    for (i = 0; i < NK; ++i) {{
        {T} lo, hi, w;
        lo = {lit(1.0, T)} - (g[i] - {name}_GLO[i]) / ({name}_GN[i] * {lit(math.radians(15.0), T)});
        hi = {lit(1.0, T)} - ({name}_GHI[i] - g[i]) / ({name}_GN[i] * {lit(math.radians(15.0), T)});
        lo = lo < {z0} ? {z0} : (lo > {lit(1.0, T)} ? {lit(1.0, T)} : lo);
        hi = hi < {z0} ? {z0} : (hi > {lit(1.0, T)} ? {lit(1.0, T)} : hi);
        w = (lo - hi) / {name}_GN[i];
        for (j = 0; j < NJ; ++j) {{
            out[j] += {lit(pc.limit_gain, T)} * (w * {name}_G[i][j]);
        }}
    }}
}}
"""
    return f"""{secondary}
/* Jacobi SVD of M (NC x m) through its transpose A = M' (m x NC, NC columns): A U = W with orthogonal columns,
 * |W_k| the singular values (sorted down in order), U the left and W_k / |W_k| the right singular vectors */
static void {name}_svd_t(int m, {T} A[NJ][NC], {T} U[NC][NC], {T} sv[NC], int order[NC])
{{
{jacobi_svd_body(T, "A", "U", "m", "NC", per_column=chr(10) + "        order[c] = c;")}
    for (p = 0; p < NC; ++p) {{ /* selection sort of the order, largest first */
        int best = p;
        for (c = p + 1; c < NC; ++c) {{
            if (sv[order[c]] > sv[order[best]]) {{
                best = c;
            }}
        }}
        c = order[p];
        order[p] = order[best];
        order[best] = c;
    }}
}}

/* rhnc.arms.resolved_rate._task_solution: the held rows met, then J qd = x by damped least squares in their null
 * space Z, then the secondary velocity in what remains */
static void {name}_task_j({T} J[NC][NJ], const {T} x[NC], const int held[NK], const {T} b[NK],
                          const {T} *qnull, {T} qd[NJ])
{{
    {T} W[NK][NJ], V[NJ][NJ], sv[NJ], bh[NK], q0[NJ], Z[NJ][NJ], A[NJ][NC], U[NC][NC], s2[NC], rhs[NC], w[NJ];
    {T} smax = {z0}, smin, lam2 = {z0};
    int i, j, c, k, h = 0, m = 0, r, rank = 0, order[NC];
    for (i = 0; i < NK; ++i) {{
        if (held[i]) {{
            for (j = 0; j < NJ; ++j) {{
                W[h][j] = {name}_G[i][j];
            }}
            bh[h] = b[i];
            ++h;
        }}
    }}
    for (j = 0; j < NJ; ++j) {{
        q0[j] = {z0};
    }}
    if (h == 0) {{ /* Z = I: not formed, its products taken as the identity's */
        m = NJ;
    }} else {{
        {name}_svd(h, W, V, sv);
        for (c = 0; c < NJ; ++c) {{
            smax = sv[c] > smax ? sv[c] : smax;
        }}
        for (c = 0; c < NJ; ++c) {{
            if (sv[c] > {lit(eps, T)} * ({T})(h > NJ ? h : NJ) * smax) {{
                {T} wb = {z0};
                for (i = 0; i < h; ++i) {{
                    wb += W[i][c] * bh[i];
                }}
                wb = wb / (sv[c] * sv[c]);
                for (j = 0; j < NJ; ++j) {{
                    q0[j] += V[j][c] * wb;
                }}
            }}
            if (!(sv[c] > {lit(rank_tol, T)} * (smax > {lit(1.0, T)} ? smax : {lit(1.0, T)}))) {{
                for (j = 0; j < NJ; ++j) {{
                    Z[j][m] = V[j][c];
                }}
                ++m;
            }}
        }}
    }}
    if (m == 0) {{
        for (j = 0; j < NJ; ++j) {{
            qd[j] = q0[j];
        }}
        return;
    }}
    for (i = 0; i < NC; ++i) {{ /* A = (J Z)', rhs = x - J q0 */
        {T} acc = {z0};
        for (c = 0; c < m; ++c) {{
            {T} s = {z0};
            if (h == 0) {{
                s = J[i][c];
            }} else {{
                for (j = 0; j < NJ; ++j) {{
                    s += J[i][j] * Z[j][c];
                }}
            }}
            A[c][i] = s;
        }}
        for (j = 0; j < NJ; ++j) {{
            acc += J[i][j] * q0[j];
        }}
        rhs[i] = x[i] - acc;
    }}
    {name}_svd_t(m, A, U, s2, order);
    r = m < NC ? m : NC;
    smin = s2[order[r - 1]];
    if (smin < {lit(2.0 * d, T)}) {{
        lam2 = {lit(d * d, T)} * ({lit(1.0, T)} - (smin / {lit(2.0 * d, T)}) * (smin / {lit(2.0 * d, T)}));
    }}
    for (c = 0; c < m; ++c) {{
        w[c] = {z0};
    }}
    for (k = 0; k < NC; ++k) {{
        rank += s2[k] > {lit(1e-9 if T == "double" else 1e-5, T)} * (s2[order[0]] > {lit(1.0, T)} ? s2[order[0]] : {lit(1.0, T)});
    }}
    for (k = 0; k < r; ++k) {{ /* w = V diag(s / (s^2 + lam2)) U' rhs, V_k = A_k / s_k */
        const int o = order[k];
        {T} ur = {z0};
        if (s2[o] == {z0}) {{
            continue;
        }}
        for (i = 0; i < NC; ++i) {{
            ur += U[i][o] * rhs[i];
        }}
        ur = ur / (s2[o] * s2[o] + lam2);
        for (c = 0; c < m; ++c) {{
            w[c] += A[c][o] * ur;
        }}
    }}
    if (qnull && rank < m) {{ /* + N N' Z' qnull = (I - V_r V_r') Z' qnull, N the null space of J Z */
        {T} zq[NJ];
        for (c = 0; c < m; ++c) {{
            zq[c] = {z0};
            if (h == 0) {{
                zq[c] = qnull[c];
            }} else {{
                for (j = 0; j < NJ; ++j) {{
                    zq[c] += Z[j][c] * qnull[j];
                }}
            }}
        }}
        for (c = 0; c < m; ++c) {{
            w[c] += zq[c];
        }}
        for (k = 0; k < rank; ++k) {{
            const int o = order[k];
            {T} vz = {z0};
            for (c = 0; c < m; ++c) {{
                vz += A[c][o] * zq[c];
            }}
            vz = vz / (s2[o] * s2[o]);
            for (c = 0; c < m; ++c) {{
                w[c] -= A[c][o] * vz;
            }}
        }}
    }}
    for (j = 0; j < NJ; ++j) {{
        {T} acc = {z0};
        if (h == 0) {{
            acc = w[j];
        }} else {{
            for (c = 0; c < m; ++c) {{
                acc += Z[j][c] * w[c];
            }}
        }}
        qd[j] = q0[j] + acc;
    }}
}}

/* rhnc.arms.resolved_rate.resolved_rate(J, x, lo, hi, G=G, damping, speed_max, qd_null) */
static void {name}_resolved_rate({T} J[NC][NJ], const {T} xd[NC], const {T} lo[NK], const {T} hi[NK],
                                 const {T} *qnull, {T} out[NJ])
{{
    {T} x[NC], qd[NJ], g[NK], b[NK], peak = {z0}, s = {lit(1.0, T)};
    int held[NK], over[NK], it, i, j, any;
    for (i = 0; i < NC; ++i) {{
        x[i] = isfinite(xd[i]) ? xd[i] : {z0};
        peak = fabs{f}(x[i]) > peak ? fabs{f}(x[i]) : peak;
    }}
    if (peak > {lit(1.0e3, T)}) {{
        for (i = 0; i < NC; ++i) {{
            x[i] = x[i] * ({lit(1.0e3, T)} / peak);
        }}
    }}
{held_rows_body(name, T, f"{name}_task_j(J, x, held, b, qnull, qd);", pc.joint_speed_max)}
}}"""
