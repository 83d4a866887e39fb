"""C99 source of the whole on-line step of a tracking controller: estimator, projection, state, network, guard.

Beside the network ``<name>_control`` of :mod:`rhnc.export.c`, :func:`step_sources` generates
``<name>_step.h`` / ``<name>_step.c`` with

.. code-block:: c

    void <name>_step_init(<name>_step_state *st);
    int  <name>_step(<name>_step_state *st, const T target[NC], const T q[NJ], const T qd[NJ], T u[NJ]);
    void <name>_step_position(const T q[NJ], T p[NC]);

one control step of the loop ``rhnc track`` runs, from the measured target position (``NULL``, or a non-finite or
implausible one, counts as lost) and the measured joint angles and velocities to the joint velocity command to send.

Joint-space controllers (:class:`rhnc.online.loop.Loop` with :class:`rhnc.online.actuation.GuardedDirect`):

1. the target estimator of the config (``kalman``, ``kalman_ca`` or ``alpha_beta``, :mod:`rhnc.online.estimate`); before
   the first good measurement the arm holds still (the goal is the end effector, at rest);
2. the nearest reachable point of the estimate: for the planar arm the closed form of
   :meth:`rhnc.arms.planar.PlanarArm.project_reachable`; for a DH arm (the iCub) the estimate itself inside the
   workspace ball, as in :func:`rhnc.arms.reach.nearest_reachable`, *and outside it too*: there the NumPy loop runs
   a numerical inverse-kinematics search, which returns the estimate whenever it is reachable; the C step does
   not search (the two differ only for an unreachable estimate outside the ball);
3. the state ``(q, qd, goal - f(q), w)`` with the forward kinematics ``f`` and the network ``<name>_control``
   (its angle features, scaling, clip and non-finite check);
4. the joint-limit guard of :meth:`rhnc.online.actuation.GuardedDirect.command`: the bounds of
   :func:`rhnc.arms.resolved_rate.constraint_velocity_bounds` (joint limits, coupled constraints, the last
   ``guard_steps`` commands sent, the speed limits), and, when the command breaks one, the nearest command that
   does not, by the identity-task :func:`rhnc.arms.resolved_rate.resolved_rate` (a one-sided Jacobi SVD stands for
   LAPACK's).

Cartesian controllers (:class:`rhnc.online.loop.Loop` with :class:`rhnc.online.actuation.ResolvedRate`): the same estimator and projection, the error state (with
the clipped target acceleration of the ``constant_acceleration`` predictor and the commands in flight of a
delay-aware controller), the network's acceleration integrated into a velocity command (the step's midpoint for
the exact discretisation), and :func:`rhnc.arms.resolved_rate.resolved_rate` with the position Jacobian, damped least
squares, the joint-limit-safe bounds and, for a redundant arm, :func:`rhnc.arms.resolved_rate.secondary_velocity` in
the null space; the network's command is left in ``st.u``.

Everything the step remembers (the estimator, the commands sent, the guard count, the velocity command) lives in
the caller's ``<name>_step_state``: no allocation, no global or static mutable data, so it is reentrant (one state
per arm). Return value: a bit set, 0 when all went normally; 1 the network saw a non-finite state (its command
was zero); 2 the guard changed the command (joint space); 4 no target seen yet.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from rhnc.arms.dh import DHChain
from rhnc.arms.resolved_rate import JointConstraints
from rhnc.errors import InputError
from rhnc.export._layout import check_name
from rhnc.export.c import PRECISIONS, _literal, c_sources
from rhnc.factory import arm_for
from rhnc.online.estimate import MAX_POSITION, make_estimator
from rhnc.online.loop import LIMIT_MARGIN

__all__ = ["export_c_step", "step_sources", "step_supported"]


def step_supported(arm) -> bool:
    """Whether the C step covers ``arm``'s kinematics: the planar arm, or an arm with a DH table (the iCub)."""
    return arm.kind == "planar" or isinstance(getattr(arm, "dh", None), DHChain)


def _lit(v: float, T: str) -> str:
    if math.isinf(v):
        return ("" if v > 0 else "-") + ("HUGE_VALF" if T == "float" else "HUGE_VAL")
    return _literal(float(v), T)


def _arr(a, T: str) -> str:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 1:
        return "{" + ", ".join(_lit(v, T) for v in a) + "}"
    return "{" + ", ".join(_arr(r, T) for r in a) + "}"


def _fk_source(arm, name: str, T: str) -> str:
    """``static void <name>_fk(const T q[NJ], T p[NC])``: the end-effector position."""
    f = "f" if T == "float" else ""
    if arm.kind == "planar":
        return f"""static void {name}_fk(const {T} q[NJ], {T} p[NC])
{{
    const {T} a = q[0], b = q[0] + q[1];
    p[0] = {_lit(arm.l1, T)} * cos{f}(a) + {_lit(arm.l2, T)} * cos{f}(b);
    p[1] = {_lit(arm.l1, T)} * sin{f}(a) + {_lit(arm.l2, T)} * sin{f}(b);
}}"""
    if not step_supported(arm):
        raise InputError(
            f"the C step supports the planar arm and DH arms (the iCub); arm {getattr(arm, 'name', arm.kind)!r} is "
            "neither"
        )
    chain = arm.dh
    links = arm.ee_links
    base = np.asarray(chain.base, dtype=np.float64)
    tab = np.array(
        [
            [math.cos(chain.alpha[i]), math.sin(chain.alpha[i]), chain.a[i], chain.d[i], chain.offset[i]]
            for i in range(links)
        ]
    )
    return f"""/* DH links (cos alpha, sin alpha, a, d, offset), as rhnc.arms.dh.DHChain.position */
static const {T} {name}_DH[{links}][5] = {_arr(tab, T)};
static const {T} {name}_BASE_R[3][3] = {_arr(base[:3, :3], T)};
static const {T} {name}_BASE_P[3] = {_arr(base[:3, 3], T)};

static void {name}_fk(const {T} q[NJ], {T} p[NC])
{{
    {T} R[3][3], M[3][3], S[3][3];
    int i, r, j;
    for (r = 0; r < 3; ++r) {{
        p[r] = {name}_BASE_P[r];
        for (j = 0; j < 3; ++j) {{
            R[r][j] = {name}_BASE_R[r][j];
        }}
    }}
    for (i = 0; i < {links}; ++i) {{
        const {T} th = q[i] + {name}_DH[i][4], c = cos{f}(th), s = sin{f}(th);
        const {T} ca = {name}_DH[i][0], sa = {name}_DH[i][1], a = {name}_DH[i][2], d = {name}_DH[i][3];
        for (r = 0; r < 3; ++r) {{
            p[r] = p[r] + a * (R[r][0] * c + R[r][1] * s) + d * R[r][2];
        }}
        M[0][0] = c;
        M[0][1] = -s * ca;
        M[0][2] = s * sa;
        M[1][0] = s;
        M[1][1] = c * ca;
        M[1][2] = -c * sa;
        M[2][0] = {_lit(0.0, T)};
        M[2][1] = sa;
        M[2][2] = ca;
        for (r = 0; r < 3; ++r) {{
            for (j = 0; j < 3; ++j) {{
                S[r][j] = R[r][0] * M[0][j] + R[r][1] * M[1][j] + R[r][2] * M[2][j];
            }}
        }}
        for (r = 0; r < 3; ++r) {{
            for (j = 0; j < 3; ++j) {{
                R[r][j] = S[r][j];
            }}
        }}
    }}
}}"""


def _project_source(arm, name: str, T: str) -> str:
    """``static void <name>_project(const T p[NC], T out[NC])``: the nearest reachable point (see the module)."""
    f = "f" if T == "float" else ""
    pi, two_pi = _lit(math.pi, T), _lit(2 * math.pi, T)
    if arm.kind != "planar":
        return f"""/* DH arm: the estimate itself (inside the workspace ball the NumPy loop returns it too; outside it searches,
 * returning it whenever it is reachable: see {name}_step.h). */
static void {name}_project(const {T} p[NC], {T} out[NC])
{{
    int i;
    for (i = 0; i < NC; ++i) {{
        out[i] = p[i];
    }}
}}"""
    l1, l2 = float(arm.l1), float(arm.l2)
    (a_lo, e_lo), (a_hi, e_hi) = np.asarray(arm.q_min, float), np.asarray(arm.q_max, float)
    beta = [float(arm._beta(e)) for e in (e_lo, e_hi)]
    reach = [float(arm._reach(e)) for e in (e_lo, e_hi)]
    return f"""/* Python's float modulo (the result has the divisor's sign) */
static {T} {name}_pymod({T} x, {T} y)
{{
    {T} r = fmod{f}(x, y);
    if (r != {_lit(0.0, T)}) {{
        if ((y < {_lit(0.0, T)}) != (r < {_lit(0.0, T)})) {{
            r += y;
        }}
    }} else {{
        r = copysign{f}({_lit(0.0, T)}, y);
    }}
    return r;
}}

/* nearest point to p on the arc of angles [lo, hi] of the circle (c, radius); its squared distance to p */
static {T} {name}_arc(const {T} p[2], {T} c0, {T} c1, {T} radius, {T} lo, {T} hi, {T} out[2])
{{
    const {T} mid = {_lit(0.5, T)} * (lo + hi);
    {T} ang = atan2{f}(p[1] - c1, p[0] - c0);
    ang = mid + {name}_pymod(ang - mid + {pi}, {two_pi}) - {pi};
    if (ang < lo || ang > hi) {{
        const {T} e0 = c0 + radius * cos{f}(lo), e1 = c1 + radius * sin{f}(lo);
        const {T} f0 = c0 + radius * cos{f}(hi), f1 = c1 + radius * sin{f}(hi);
        const {T} de = (e0 - p[0]) * (e0 - p[0]) + (e1 - p[1]) * (e1 - p[1]);
        const {T} df = (f0 - p[0]) * (f0 - p[0]) + (f1 - p[1]) * (f1 - p[1]);
        if (df < de) {{
            out[0] = f0;
            out[1] = f1;
            return df;
        }}
        out[0] = e0;
        out[1] = e1;
        return de;
    }}
    out[0] = c0 + radius * cos{f}(ang);
    out[1] = c1 + radius * sin{f}(ang);
    return (out[0] - p[0]) * (out[0] - p[0]) + (out[1] - p[1]) * (out[1] - p[1]);
}}

/* rhnc.arms.planar.PlanarArm.project_reachable: p when the elbow-up solution is within the limits, else the
 * nearest of the four boundary arcs (images of the joint box's edges) */
static void {name}_project(const {T} p[NC], {T} out[NC])
{{
    const {T} r2 = p[0] * p[0] + p[1] * p[1];
    const {T} c2 = (r2 - {_lit(l1 * l1, T)} - {_lit(l2 * l2, T)}) / {_lit(2 * l1 * l2, T)};
    {T} best = {_lit(0.0, T)}, cand[2], d;
    int k;
    out[0] = p[0];
    out[1] = p[1];
    if (c2 >= {_lit(-1.0, T)} && c2 <= {_lit(1.0, T)}) {{
        const {T} q2 = acos{f}(c2);
        {T} q1 = atan2{f}(p[1], p[0]) - atan2{f}({_lit(l2, T)} * sin{f}(q2), {_lit(l1, T)} + {_lit(l2, T)} * cos{f}(q2));
        q1 = {name}_pymod(q1 + {pi}, {two_pi}) - {pi};
        if (q1 >= {_lit(a_lo - 1e-12, T)} && q1 <= {_lit(a_hi + 1e-12, T)} && q2 >= {_lit(e_lo - 1e-12, T)}
            && q2 <= {_lit(e_hi + 1e-12, T)}) {{
            out[0] = p[0];
            out[1] = p[1];
            return;
        }}
    }}
    for (k = 0; k < 4; ++k) {{
        switch (k) {{
        case 0: /* shoulder at its lower limit: the hand circles the elbow */
            d = {name}_arc(p, {_lit(l1 * math.cos(a_lo), T)}, {_lit(l1 * math.sin(a_lo), T)}, {_lit(l2, T)},
                           {_lit(a_lo + e_lo, T)}, {_lit(a_lo + e_hi, T)}, cand);
            break;
        case 1:
            d = {name}_arc(p, {_lit(l1 * math.cos(a_hi), T)}, {_lit(l1 * math.sin(a_hi), T)}, {_lit(l2, T)},
                           {_lit(a_hi + e_lo, T)}, {_lit(a_hi + e_hi, T)}, cand);
            break;
        case 2: /* elbow at its lower limit: the hand circles the base */
            d = {name}_arc(p, {_lit(0.0, T)}, {_lit(0.0, T)}, {_lit(reach[0], T)}, {_lit(a_lo + beta[0], T)},
                           {_lit(a_hi + beta[0], T)}, cand);
            break;
        default:
            d = {name}_arc(p, {_lit(0.0, T)}, {_lit(0.0, T)}, {_lit(reach[1], T)}, {_lit(a_lo + beta[1], T)},
                           {_lit(a_hi + beta[1], T)}, cand);
            break;
        }}
        if (k == 0 || d < best) {{
            best = d;
            out[0] = cand[0];
            out[1] = cand[1];
        }}
    }}
}}"""


def _estimator_source(cfg, name: str, T: str, nc: int) -> tuple[str, int]:
    """``static int <name>_estimate(<name>_step_state *st, const T *z, T pg[NC], T vg[NC])`` (1: an estimate) and
    the number of estimator rows (2 or 3)."""
    dt = cfg.dynamics.dt
    est = make_estimator(cfg.estimator, dt)
    f = "f" if T == "float" else ""
    usable = f"""    int good = z != 0, i, a, b, c;
    if (good) {{
        for (i = 0; i < NC; ++i) {{
            if (!isfinite(z[i]) || fabs{f}(z[i]) > {_lit(MAX_POSITION, T)}) {{
                good = 0;
            }}
        }}
    }}"""
    if cfg.estimator.kind == "alpha_beta":
        return (
            f"""/* rhnc.online.estimate.AlphaBetaFilter: rows s[0] position, s[1] velocity */
static int {name}_estimate({name}_step_state *st, const {T} *z, {T} pg[NC], {T} vg[NC])
{{
{usable}
    (void)a;
    (void)b;
    (void)c;
    if (!st->started) {{
        if (!good) {{
            return 0;
        }}
        st->started = 1;
        for (i = 0; i < NC; ++i) {{
            st->s[0][i] = z[i];
            st->s[1][i] = {_lit(0.0, T)};
        }}
    }} else {{
        for (i = 0; i < NC; ++i) {{
            st->s[0][i] = st->s[0][i] + {_lit(dt, T)} * st->s[1][i];
            if (good) {{
                const {T} res = z[i] - st->s[0][i];
                st->s[0][i] = st->s[0][i] + {_lit(est.alpha, T)} * res;
                st->s[1][i] = st->s[1][i] + {_lit(est.beta / dt, T)} * res;
            }}
        }}
    }}
    for (i = 0; i < NC; ++i) {{
        pg[i] = st->s[0][i];
        vg[i] = st->s[1][i];
    }}
    return 1;
}}""",
            2,
        )
    k = len(est.F)
    return (
        f"""/* rhnc.online.estimate.{type(est).__name__}: rows s[0..{k - 1}] (position, velocity{", acceleration" if k == 3 else ""})
 * per axis, one covariance P shared by the axes */
static const {T} {name}_F[{k}][{k}] = {_arr(est.F, T)};
static const {T} {name}_Q[{k}][{k}] = {_arr(est.Q, T)};
static const {T} {name}_P0[{k}][{k}] = {_arr(est.P0, T)};

static int {name}_estimate({name}_step_state *st, const {T} *z, {T} pg[NC], {T} vg[NC])
{{
{usable}
    {T} s[{k}][NC], FP[{k}][{k}], P[{k}][{k}], g[{k}], row0[{k}];
    if (!st->started) {{
        if (!good) {{
            return 0;
        }}
        st->started = 1;
        for (i = 0; i < NC; ++i) {{
            st->s[0][i] = z[i];
            for (a = 1; a < {k}; ++a) {{
                st->s[a][i] = {_lit(0.0, T)};
            }}
        }}
        for (a = 0; a < {k}; ++a) {{
            for (b = 0; b < {k}; ++b) {{
                st->P[a][b] = {name}_P0[a][b];
            }}
        }}
    }} else {{
        for (a = 0; a < {k}; ++a) {{ /* s = F s */
            for (i = 0; i < NC; ++i) {{
                {T} acc = {_lit(0.0, T)};
                for (b = 0; b < {k}; ++b) {{
                    acc += {name}_F[a][b] * st->s[b][i];
                }}
                s[a][i] = acc;
            }}
        }}
        for (a = 0; a < {k}; ++a) {{ /* P = (F P) F' + Q */
            for (b = 0; b < {k}; ++b) {{
                {T} acc = {_lit(0.0, T)};
                for (c = 0; c < {k}; ++c) {{
                    acc += {name}_F[a][c] * st->P[c][b];
                }}
                FP[a][b] = acc;
            }}
        }}
        for (a = 0; a < {k}; ++a) {{
            for (b = 0; b < {k}; ++b) {{
                {T} acc = {_lit(0.0, T)};
                for (c = 0; c < {k}; ++c) {{
                    acc += FP[a][c] * {name}_F[b][c];
                }}
                P[a][b] = acc + {name}_Q[a][b];
            }}
        }}
        if (good) {{ /* gain g = P[:, 0] / (P[0][0] + r); s += g (z - s[0]); P -= g P[0] */
            const {T} den = P[0][0] + {_lit(est.r, T)};
            for (a = 0; a < {k}; ++a) {{
                g[a] = P[a][0] / den;
                row0[a] = P[0][a];
            }}
            for (i = 0; i < NC; ++i) {{
                const {T} res = z[i] - s[0][i];
                for (a = 0; a < {k}; ++a) {{
                    s[a][i] = s[a][i] + g[a] * res;
                }}
            }}
            for (a = 0; a < {k}; ++a) {{
                for (b = 0; b < {k}; ++b) {{
                    P[a][b] = P[a][b] - g[a] * row0[b];
                }}
            }}
        }}
        for (a = 0; a < {k}; ++a) {{
            for (i = 0; i < NC; ++i) {{
                st->s[a][i] = s[a][i];
            }}
            for (b = 0; b < {k}; ++b) {{
                st->P[a][b] = P[a][b];
            }}
        }}
    }}
    for (i = 0; i < NC; ++i) {{
        pg[i] = st->s[0][i];
        vg[i] = st->s[1][i];
    }}
    return 1;
}}""",
        k,
    )


def _guard_source(cfg, arm, name: str, T: str, identity_solve: bool = True) -> str:
    """The bounds and (``identity_solve``) the identity-task resolved-rate solve of
    :class:`rhnc.online.actuation.GuardedDirect`'s guard."""
    f = "f" if T == "float" else ""
    cons = JointConstraints.of_arm(arm)
    G, lo, hi = cons.G, cons.lo, cons.hi
    pc = cfg.plant
    margins = LIMIT_MARGIN * np.linalg.norm(G, axis=1)
    qd_max = np.asarray(arm.qd_max, dtype=np.float64)
    eps = float(np.finfo(np.float32 if T == "float" else np.float64).eps)
    rank_tol = 1e-9 if T == "double" else 1e-5  # rhnc.arms.resolved_rate._RANK_TOL; float cannot resolve 1e-9
    speed_rows = ""
    if np.isfinite(qd_max).any():
        speed_rows = "".join(
            f"""
    hi[{j}] = hi[{j}] < {_lit(v, T)} ? hi[{j}] : {_lit(v, T)};
    lo[{j}] = lo[{j}] > {_lit(-v, T)} ? lo[{j}] : {_lit(-v, T)};
    lo[{j}] = lo[{j}] < hi[{j}] ? lo[{j}] : hi[{j}];"""
            for j, v in enumerate(qd_max)
            if np.isfinite(v)
        )
    L, gs, delay = pc.delay_steps + pc.guard_steps, pc.guard_steps, pc.delay_steps
    text = f"""static const {T} {name}_G[NK][NJ] = {_arr(G, T)};
static const {T} {name}_GLO[NK] = {_arr(lo, T)};
static const {T} {name}_GHI[NK] = {_arr(hi, T)};
static const {T} {name}_GM[NK] = {_arr(margins, T)}; /* LIMIT_MARGIN * |G row| */

/* rhnc.online.loop.Loop._safe_bounds: bounds lo <= G u <= hi on the next command (constraint_velocity_bounds with the
 * {delay} command(s) in flight and the {gs} sent before them as possibly in flight, then the speed limits) */
static void {name}_bounds(const {name}_step_state *st, const {T} q[NJ], const {T} qd[NJ], {T} lo[NK], {T} hi[NK])
{{
    {T} y[NJ], up[NK], down[NK];
    int i, j, h;
    for (j = 0; j < NJ; ++j) {{
        {T} flight = {_lit(0.0, T)};
        for (h = {gs}; h < {L}; ++h) {{ /* the newest delay_steps commands sent */
            flight += st->sent[(st->head + h) % {max(L, 1)}][j];
        }}
        y[j] = q[j] + {_lit(pc.servo_tau, T)} * qd[j] + {_lit(cfg.dynamics.dt, T)} * flight;
    }}
    for (i = 0; i < NK; ++i) {{
        {T} z = {_lit(0.0, T)};
        for (j = 0; j < NJ; ++j) {{
            z += {name}_G[i][j] * y[j];
        }}
        up[i] = {_lit(0.0, T)};
        down[i] = {_lit(0.0, T)};
        for (h = 0; h < {gs}; ++h) {{ /* the older guard_steps commands: each only towards its bound */
            const {T} *c = st->sent[(st->head + h) % {max(L, 1)}];
            {T} g = {_lit(0.0, T)};
            for (j = 0; j < NJ; ++j) {{
                g += c[j] * {name}_G[i][j];
            }}
            if (g > {_lit(0.0, T)}) {{
                up[i] += g;
            }} else {{
                down[i] += g;
            }}
        }}
        up[i] = {_lit(cfg.dynamics.dt, T)} * up[i];
        down[i] = {_lit(cfg.dynamics.dt, T)} * down[i];
        lo[i] = ({name}_GLO[i] + {name}_GM[i] - z - down[i]) / {_lit(cfg.dynamics.dt, T)};
        hi[i] = ({name}_GHI[i] - {name}_GM[i] - z - up[i]) / {_lit(cfg.dynamics.dt, T)};
        lo[i] = lo[i] < hi[i] ? lo[i] : hi[i];
    }}{speed_rows}
}}

/* One-sided Jacobi SVD of the held rows A (h x NJ): A V = W with orthogonal columns; |W_j| the singular values. */
static void {name}_svd(int h, {T} W[NK][NJ], {T} V[NJ][NJ], {T} sv[NJ])
{{
    {T} fro = {_lit(0.0, T)};
    int sweep, p, r, c;
    for (r = 0; r < NJ; ++r) {{
        for (c = 0; c < NJ; ++c) {{
            V[r][c] = r == c ? {_lit(1.0, T)} : {_lit(0.0, T)};
        }}
    }}
    for (r = 0; r < h; ++r) {{
        for (c = 0; c < NJ; ++c) {{
            fro += W[r][c] * W[r][c];
        }}
    }}
    for (sweep = 0; sweep < 60; ++sweep) {{
        int rotated = 0;
        for (p = 0; p < NJ - 1; ++p) {{
            for (c = p + 1; c < NJ; ++c) {{
                {T} al = {_lit(0.0, T)}, be = {_lit(0.0, T)}, ga = {_lit(0.0, T)}, zeta, t, cs, sn;
                for (r = 0; r < h; ++r) {{
                    al += W[r][p] * W[r][p];
                    be += W[r][c] * W[r][c];
                    ga += W[r][p] * W[r][c];
                }}
                /* converged pair, or a column that is zero to rounding (rotating noise would never converge) */
                if (ga == {_lit(0.0, T)} || fabs{f}(ga) <= {_lit(eps, T)} * sqrt{f}(al * be) || al <= {_lit((64 * eps) ** 2, T)} * fro
                    || be <= {_lit((64 * eps) ** 2, T)} * fro) {{
                    continue;
                }}
                rotated = 1;
                zeta = (be - al) / ({_lit(2.0, T)} * ga);
                t = fabs{f}(zeta) > {_lit(1e15 if T == "double" else 1e7, T)}
                        ? {_lit(0.5, T)} / zeta
                        : copysign{f}({_lit(1.0, T)}, zeta) / (fabs{f}(zeta) + sqrt{f}({_lit(1.0, T)} + zeta * zeta));
                cs = {_lit(1.0, T)} / sqrt{f}({_lit(1.0, T)} + t * t);
                sn = cs * t;
                for (r = 0; r < h; ++r) {{
                    const {T} wp = W[r][p], wc = W[r][c];
                    W[r][p] = cs * wp - sn * wc;
                    W[r][c] = sn * wp + cs * wc;
                }}
                for (r = 0; r < NJ; ++r) {{
                    const {T} vp = V[r][p], vc = V[r][c];
                    V[r][p] = cs * vp - sn * vc;
                    V[r][c] = sn * vp + cs * vc;
                }}
            }}
        }}
        if (!rotated) {{
            break;
        }}
    }}
    for (c = 0; c < NJ; ++c) {{
        {T} acc = {_lit(0.0, T)};
        for (r = 0; r < h; ++r) {{
            acc += W[r][c] * W[r][c];
        }}
        sv[c] = sqrt{f}(acc);
    }}
}}

/* rhnc.arms.resolved_rate._task_solution on the identity task: the held rows met (least squares, minimum norm), then
 * x in their null space: qd = A^+ b + Z Z' (x - A^+ b) */
static void {name}_task(const {T} x[NJ], const int held[NK], const {T} b[NK], {T} qd[NJ])
{{
    {T} W[NK][NJ], V[NJ][NJ], sv[NJ], bh[NK], q0[NJ], d[NJ], smax = {_lit(0.0, T)};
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
        q0[j] = {_lit(0.0, T)};
    }}
    for (c = 0; c < NJ; ++c) {{ /* numpy.linalg.lstsq: singular values above eps * max(h, NJ) * smax */
        if (sv[c] > {_lit(eps, T)} * ({T})(h > NJ ? h : NJ) * smax) {{
            {T} wb = {_lit(0.0, T)};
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
        qd[j] = {_lit(0.0, T)};
    }}
    for (c = 0; c < NJ; ++c) {{ /* Z Z' (x - q0), Z the null space of the held rows (rank by _RANK_TOL): the held
                                 * coordinates of Z are exact zeros when the rows are joint limits, so those of qd
                                 * are their bounds exactly, as with LAPACK */
        if (!(sv[c] > {_lit(rank_tol, T)} * (smax > {_lit(1.0, T)} ? smax : {_lit(1.0, T)}))) {{
            {T} vd = {_lit(0.0, T)};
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
    {T} x[NJ], qd[NJ], g[NK], b[NK], peak = {_lit(0.0, T)}, s = {_lit(1.0, T)};
    int held[NK], over[NK], it, i, j, any;
    for (j = 0; j < NJ; ++j) {{
        x[j] = isfinite(u[j]) ? u[j] : {_lit(0.0, T)};
        peak = fabs{f}(x[j]) > peak ? fabs{f}(x[j]) : peak;
    }}
    if (peak > {_lit(1.0e3, T)}) {{ /* XDOT_MAX */
        for (j = 0; j < NJ; ++j) {{
            x[j] = x[j] * ({_lit(1.0e3, T)} / peak);
        }}
    }}
    for (i = 0; i < NK; ++i) {{
        held[i] = 0;
        b[i] = {_lit(0.0, T)};
    }}
    for (it = 0; it < NJ; ++it) {{
        {name}_task(x, held, b, qd);
        any = 0;
        for (i = 0; i < NK; ++i) {{
            g[i] = {_lit(0.0, T)};
            for (j = 0; j < NJ; ++j) {{
                g[i] += {name}_G[i][j] * qd[j];
            }}
            over[i] = !held[i] && (g[i] < lo[i] - {_lit(1e-12, T)} || g[i] > hi[i] + {_lit(1e-12, T)});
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
    peak = {_lit(0.0, T)};
    for (j = 0; j < NJ; ++j) {{
        peak = fabs{f}(qd[j]) > peak ? fabs{f}(qd[j]) : peak;
    }}
    if (peak > {_lit(pc.joint_speed_max, T)}) {{
        s = {_lit(pc.joint_speed_max, T)} / peak;
    }}
    for (i = 0; i < NK; ++i) {{
        const {T} lo0 = lo[i] < {_lit(0.0, T)} ? lo[i] : {_lit(0.0, T)};
        const {T} hi0 = hi[i] > {_lit(0.0, T)} ? hi[i] : {_lit(0.0, T)};
        {T} gi = {_lit(0.0, T)}, ratio = {_lit(1.0, T)};
        for (j = 0; j < NJ; ++j) {{
            gi += {name}_G[i][j] * qd[j];
        }}
        if (gi > hi0) {{
            ratio = hi0 / gi;
        }} else if (gi < lo0) {{
            ratio = lo0 / gi;
        }}
        s = ratio < s ? ratio : s;
    }}
    for (j = 0; j < NJ; ++j) {{
        out[j] = s * qd[j];
    }}
}}"""
    if not identity_solve:
        text = text[: text.index("/* rhnc.arms.resolved_rate._task_solution on the identity task")].rstrip() + "\n"
    return text


def step_sources(ctrl, arm, name: str = "rhnc_policy", precision: str = "double", source: str = "") -> dict[str, str]:
    """``{file name: text}`` of the network (:func:`rhnc.export.c.c_sources`) and its step,
    ``<name>_step.h`` / ``<name>_step.c``, for a joint-space controller ``ctrl`` on ``arm``."""
    name = check_name(name)
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    cfg = ctrl.config
    T, up, f = precision, name.upper(), "f" if precision == "float" else ""
    files = c_sources(ctrl, name, precision, source)
    if cfg.task.space != "joint":
        if cfg.task.order != 2:
            raise InputError("the C step is generated for tracking controllers (chain order 2), not minimum-jerk ones")
        files[f"{name}_step.h"], files[f"{name}_step.c"] = _cartesian_step(ctrl, arm, name, T, source)
        return _with_example(files, cfg, arm, name, T)
    nj, nc = arm.n_joints, arm.nc
    nk = len(JointConstraints.of_arm(arm).G)
    pc = cfg.plant
    L = pc.delay_steps + pc.guard_steps
    estimate, rows = _estimator_source(cfg, name, T, nc)
    velocity = cfg.dynamics.predictor != "hold"
    qd_part = (
        """
    for (j = 0; j < NJ; ++j) {
        x[NJ + j] = qd[j];
    }"""
        if pc.servo_tau > 0
        else ""
    )
    e0 = "2 * NJ" if pc.servo_tau > 0 else "NJ"
    header = f"""/* {name}_step.h: the whole on-line step of the joint-space controller {name} (generated by rhnc from
 * {source or "a controller file"}): target estimator ({cfg.estimator.kind}), nearest reachable point, state, network
 * {name}_control, joint-limit guard; one call per control period dt = {ctrl.dt:g} s, as rhnc.online.loop.Loop.
 *
 *   {name}_step_state st;
 *   {name}_step_init(&st);                      once, before the first step (and to restart)
 *   rc = {name}_step(&st, target, q, qd, u);    every period: measured target position [m] (NULL when lost),
 *                                               measured joint angles [rad] and velocities [rad/s]; u receives
 *                                               the joint velocity command to send [rad/s]
 *
 * rc: 0 normal; bit 1 the network saw a non-finite state (command zero before the guard); bit 2 the guard changed
 * the command; bit 4 no target seen yet (holding still). The state is the caller's: no heap, no global or static
 * mutable data, reentrant. Link with {name}.c and -lm.
 *
 * Projection onto the reachable set: {
        "closed form, as rhnc.arms.planar"
        if arm.kind == "planar"
        else "the estimate is used as it is (the NumPy loop searches numerically outside the workspace ball; it returns the "
        "estimate whenever that is reachable)"
    }.
 */
#ifndef {up}_STEP_H
#define {up}_STEP_H

#include "{name}.h"

#ifdef __cplusplus
extern "C" {{
#endif

#define {up}_NJ {nj}
#define {up}_NC {nc}
#define {up}_NK {nk}
#define {up}_SENT {max(L, 1)}

typedef struct {{
    int started;                             /* the estimator has had a good measurement */
    {T} s[{rows}][{up}_NC];                      /* estimator: position, velocity{
        ", acceleration" if rows == 3 else ""
    } */
    {T} P[{rows}][{rows}];                        /* estimator covariance (Kalman filters) */
    {T} sent[{up}_SENT][{up}_NJ];                 /* the last {L} commands sent (a ring, oldest at head) */
    int head;
    long guard_activations;                  /* steps on which the guard changed the command */
}} {name}_step_state;

void {name}_step_init({name}_step_state *st);
void {name}_step_position(const {T} q[{up}_NJ], {T} p[{up}_NC]); /* the end effector f(q) [m] */
int {name}_step({name}_step_state *st, const {T} target[{up}_NC], const {T} q[{up}_NJ], const {T} qd[{up}_NJ],
{" " * (len(name) + 10)}{T} u[{up}_NJ]);

#ifdef __cplusplus
}}
#endif

#endif /* {up}_STEP_H */
"""
    body = f"""/* {name}_step.c: generated by rhnc; see {name}_step.h. */
#include <math.h>

#include "{name}_step.h"

#define NJ {up}_NJ
#define NC {up}_NC
#define NK {up}_NK

{_fk_source(arm, name, T)}

{_project_source(arm, name, T)}

{estimate}

{_guard_source(cfg, arm, name, T)}

void {name}_step_position(const {T} q[NJ], {T} p[NC])
{{
    {name}_fk(q, p);
}}

void {name}_step_init({name}_step_state *st)
{{
    int a, b;
    st->started = 0;
    st->head = 0;
    st->guard_activations = 0;
    for (a = 0; a < {rows}; ++a) {{
        for (b = 0; b < NC; ++b) {{
            st->s[a][b] = {_lit(0.0, T)};
        }}
        for (b = 0; b < {rows}; ++b) {{
            st->P[a][b] = {_lit(0.0, T)};
        }}
    }}
    for (a = 0; a < {up}_SENT; ++a) {{
        for (b = 0; b < NJ; ++b) {{
            st->sent[a][b] = {_lit(0.0, T)};
        }}
    }}
}}

int {name}_step({name}_step_state *st, const {T} target[NC], const {T} q[NJ], const {T} qd[NJ], {T} u[NJ])
{{
    {T} p[NC], pg[NC], vg[NC], goal[NC], x[{up}_N], lo[NK], hi[NK], g, peak = {_lit(0.0, T)};
    int rc = 0, i, j, out = 0;
    {name}_fk(q, p);
    if (!{name}_estimate(st, target, pg, vg)) {{ /* no target seen yet: hold still */
        rc |= 4;
        for (i = 0; i < NC; ++i) {{
            pg[i] = p[i];
            vg[i] = {_lit(0.0, T)};
        }}
    }}
    {name}_project(pg, goal);
    for (j = 0; j < NJ; ++j) {{
        x[j] = q[j];
    }}{qd_part}
    for (i = 0; i < NC; ++i) {{
        x[{e0} + i] = goal[i] - p[i];
        x[{e0} + NC + i] = {"vg[i]" if velocity else _lit(0.0, T)};
    }}
    if ({name}_control(x, u)) {{
        rc |= 1;
    }}
    {name}_bounds(st, q, qd, lo, hi);
    for (i = 0; i < NK; ++i) {{
        g = {_lit(0.0, T)};
        for (j = 0; j < NJ; ++j) {{
            g += {name}_G[i][j] * u[j];
        }}
        out |= g < lo[i] - {_lit(1e-12, T)} || g > hi[i] + {_lit(1e-12, T)};
    }}
    for (j = 0; j < NJ; ++j) {{
        peak = fabs{f}(u[j]) > peak ? fabs{f}(u[j]) : peak;
    }}
    if (out || peak > {_lit(pc.joint_speed_max, T)}) {{
        {T} v[NJ];
        for (j = 0; j < NJ; ++j) {{
            v[j] = u[j];
        }}
        {name}_guard_solve(v, lo, hi, u);
        st->guard_activations += 1;
        rc |= 2;
    }}
{
        ""
        if not L
        else f'''    for (j = 0; j < NJ; ++j) {{ /* the command joins the ring, replacing the oldest */
        st->sent[st->head][j] = u[j];
    }}
    st->head = (st->head + 1) % {L};
'''
    }    return rc;
}}
"""
    files[f"{name}_step.h"] = header
    files[f"{name}_step.c"] = body
    return _with_example(files, cfg, arm, name, T)


def _with_example(files: dict, cfg, arm, name: str, T: str) -> dict:
    """``files`` with the closed-loop example ``step_main.c`` and its Makefile target ``step_example``."""
    files["step_main.c"] = _example_source(cfg, arm, name, T)
    files["Makefile"] = (
        files["Makefile"]
        .replace(
            "example: main.o",
            f"all: example step_example\n\nstep_example: step_main.o {name}_step.o {name}.o\n"
            f"\t$(CC) $(CFLAGS) -o $@ step_main.o {name}_step.o {name}.o -lm\n\n"
            f"step_main.o: step_main.c {name}_step.h {name}.h\n\t$(CC) $(CFLAGS) -c step_main.c\n\n"
            f"{name}_step.o: {name}_step.c {name}_step.h {name}.h\n\t$(CC) $(CFLAGS) -c {name}_step.c\n\n"
            "example: main.o",
        )
        .replace("rm -f example main.o", f"rm -f example step_example step_main.o {name}_step.o main.o")
        .replace(".PHONY: clean", ".PHONY: all clean")
    )
    return files


def _example_source(cfg, arm, name: str, T: str) -> str:
    """``step_main.c``: a closed loop of the step against a target CSV file, on a simulated kinematic plant."""
    up = name.upper()
    axes = "xyz"[: arm.nc]
    header = "t," + ",".join(axes)
    home = ", ".join(_lit(v, "double") for v in arm.q_home)
    qmin = ", ".join(_lit(v, "double") for v in arm.q_min)
    qmax = ", ".join(_lit(v, "double") for v in arm.q_max)
    return f"""/* Closed loop of {name}_step against a target CSV file (header {header}, times increasing), as rhnc track:
 * the target is sampled every DT by linear interpolation, the arm is a kinematic plant (velocity servos with
 * lag TAU, hard joint stops), starting at rest at the home posture. Build and run:
 *     make step_example && ./step_example target.csv > run.csv
 * Output: one line per control step: t, the joint angles, the command sent, the tracking error |target - f(q)|. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "{name}_step.h"

#define DT {_lit(cfg.dynamics.dt, "double")}
#define TAU {_lit(cfg.plant.servo_tau, "double")}
#define MAXROWS 100000

static double rows[MAXROWS][{up}_NC + 1];

int main(int argc, char **argv)
{{
    static const double home[{up}_NJ] = {{{home}}}, qmin[{up}_NJ] = {{{qmin}}}, qmax[{up}_NJ] = {{{qmax}}};
    {name}_step_state st;
    double q[{up}_NJ], qd[{up}_NJ], t;
    const double a = TAU > 0 ? 1.0 - exp(-DT / TAU) : 1.0;
    long n = 0, seg = 0;
    char line[512];
    int j;
    FILE *in = argc > 1 ? fopen(argv[1], "r") : NULL;
    if (!in) {{
        fprintf(stderr, "usage: %s target.csv   (header {header})\\n", argv[0]);
        return 2;
    }}
    if (!fgets(line, sizeof line, in)) return 3; /* the header */
    while (n < MAXROWS && fgets(line, sizeof line, in)) {{
        char *p = line, *end;
        for (j = 0; j <= {up}_NC; ++j) {{
            rows[n][j] = strtod(p, &end);
            if (end == p) break;
            p = end + (*end == ',');
        }}
        if (j > {up}_NC) ++n;
    }}
    fclose(in);
    if (n < 2) {{
        fprintf(stderr, "%s: fewer than two samples\\n", argv[1]);
        return 3;
    }}
    {name}_step_init(&st);
    for (j = 0; j < {up}_NJ; ++j) {{
        q[j] = home[j];
        qd[j] = 0.0;
    }}
    for (t = rows[0][0]; t <= rows[n - 1][0] + 1e-9; t += DT) {{
        {T} tq[{up}_NJ], tqd[{up}_NJ], target[{up}_NC], u[{up}_NJ], p[{up}_NC];
        double w, err = 0.0;
        int rc;
        while (seg < n - 2 && rows[seg + 1][0] < t) ++seg;
        w = (t - rows[seg][0]) / (rows[seg + 1][0] - rows[seg][0]);
        w = w < 0.0 ? 0.0 : (w > 1.0 ? 1.0 : w);
        for (j = 0; j < {up}_NC; ++j) target[j] = ({T})((1.0 - w) * rows[seg][j + 1] + w * rows[seg + 1][j + 1]);
        for (j = 0; j < {up}_NJ; ++j) {{
            tq[j] = ({T})q[j];
            tqd[j] = ({T})qd[j];
        }}
        rc = {name}_step(&st, target, tq, tqd, u);
        printf("%.4f", t);
        for (j = 0; j < {up}_NJ; ++j) printf(",%.6f", q[j]);
        for (j = 0; j < {up}_NJ; ++j) printf(",%.6f", (double)u[j]);
        {name}_step_position(tq, p);
        for (j = 0; j < {up}_NC; ++j) err += ((double)target[j] - (double)p[j]) * ((double)target[j] - (double)p[j]);
        printf(",%.6f,%d\\n", sqrt(err), rc);
        for (j = 0; j < {up}_NJ; ++j) {{ /* the plant: one period of the command */
            const double c = (double)u[j];
            double qn = q[j] + DT * c + (qd[j] - c) * TAU * a;
            qd[j] = qd[j] + a * (c - qd[j]);
            if (qn < qmin[j] || qn > qmax[j]) {{
                qn = qn < qmin[j] ? qmin[j] : qmax[j];
                qd[j] = 0.0;
            }}
            q[j] = qn;
        }}
    }}
    return 0;
}}
"""


def export_c_step(ctrl, out_dir, name: str = "rhnc_policy", precision: str = "double", source: str = "", arm=None):
    """Write the network and its step (:func:`step_sources`) into ``out_dir``; returns the paths written.

    ``arm`` defaults to the config's (:func:`rhnc.factory.arm_for`)."""
    files = step_sources(ctrl, arm_for(ctrl.config) if arm is None else arm, name, precision, source)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for fname, text in files.items():
        (out / fname).write_text(text)
        paths.append(out / fname)
    return paths


def _jacobian_source(arm, name: str, T: str) -> str:
    """``static void <name>_jac(const T q[NJ], T J[NC][NJ])``: the position Jacobian (``arm.jacob0``)."""
    f = "f" if T == "float" else ""
    if arm.kind == "planar":
        l1, l2 = _lit(arm.l1, T), _lit(arm.l2, T)
        return f"""static void {name}_jac(const {T} q[NJ], {T} J[NC][NJ])
{{
    const {T} a = q[0], b = q[0] + q[1];
    const {T} s1 = sin{f}(a), c1 = cos{f}(a), s12 = sin{f}(b), c12 = cos{f}(b);
    J[0][0] = -{l1} * s1 - {l2} * s12;
    J[0][1] = -{l2} * s12;
    J[1][0] = {l1} * c1 + {l2} * c12;
    J[1][1] = {l2} * c12;
}}"""
    links = arm.ee_links
    return f"""/* z_i x (p - o_i) over the frames 0..links-1 (rhnc.arms.dh.DHChain.jacob0), zero beyond */
static void {name}_jac(const {T} q[NJ], {T} J[NC][NJ])
{{
    {T} R[3][3], M[3][3], S[3][3], o[{links}][3], z[{links}][3], p[3];
    int i, r, j;
    for (r = 0; r < 3; ++r) {{
        p[r] = {name}_BASE_P[r];
        for (j = 0; j < 3; ++j) {{
            R[r][j] = {name}_BASE_R[r][j];
        }}
    }}
    for (i = 0; i < {links}; ++i) {{
        const {T} th = q[i] + {name}_DH[i][4], c = cos{f}(th), s = sin{f}(th);
        const {T} ca = {name}_DH[i][0], sa = {name}_DH[i][1], a = {name}_DH[i][2], d = {name}_DH[i][3];
        for (r = 0; r < 3; ++r) {{
            o[i][r] = p[r];
            z[i][r] = R[r][2];
            p[r] = p[r] + a * (R[r][0] * c + R[r][1] * s) + d * R[r][2];
        }}
        M[0][0] = c;
        M[0][1] = -s * ca;
        M[0][2] = s * sa;
        M[1][0] = s;
        M[1][1] = c * ca;
        M[1][2] = -c * sa;
        M[2][0] = {_lit(0.0, T)};
        M[2][1] = sa;
        M[2][2] = ca;
        for (r = 0; r < 3; ++r) {{
            for (j = 0; j < 3; ++j) {{
                S[r][j] = R[r][0] * M[0][j] + R[r][1] * M[1][j] + R[r][2] * M[2][j];
            }}
        }}
        for (r = 0; r < 3; ++r) {{
            for (j = 0; j < 3; ++j) {{
                R[r][j] = S[r][j];
            }}
        }}
    }}
    for (j = 0; j < NJ; ++j) {{
        for (r = 0; r < 3; ++r) {{
            J[r][j] = {_lit(0.0, T)};
        }}
    }}
    for (i = 0; i < {links}; ++i) {{
        const {T} e0 = p[0] - o[i][0], e1 = p[1] - o[i][1], e2 = p[2] - o[i][2];
        J[0][i] = z[i][1] * e2 - z[i][2] * e1;
        J[1][i] = z[i][2] * e0 - z[i][0] * e2;
        J[2][i] = z[i][0] * e1 - z[i][1] * e0;
    }}
}}"""


def _cartesian_source(cfg, arm, name: str, T: str) -> str:
    """The general resolved-rate step (:func:`rhnc.arms.resolved_rate.resolved_rate` with ``J``, damping and the
    secondary velocity) and :func:`rhnc.arms.resolved_rate.secondary_velocity`."""
    f = "f" if T == "float" else ""
    pc = cfg.plant
    cons = JointConstraints.of_arm(arm)
    norms = np.linalg.norm(cons.G, axis=1)
    eps = float(np.finfo(np.float32 if T == "float" else np.float64).eps)
    rank_tol = 1e-9 if T == "double" else 1e-5
    d = float(pc.damping)
    z0 = _lit(0.0, T)
    secondary = ""
    if arm.n_joints > arm.nc:
        secondary = f"""
static const {T} {name}_QHOME[NJ] = {_arr(arm.q_home, T)};
static const {T} {name}_GN[NK] = {_arr(norms, T)};

/* rhnc.arms.resolved_rate.secondary_velocity: towards the home posture, away from the constraints within 15 deg */
static void {name}_secondary(const {T} q[NJ], {T} out[NJ])
{{
    int i, j;
    for (j = 0; j < NJ; ++j) {{
        out[j] = {_lit(pc.posture_gain, T)} * ({name}_QHOME[j] - q[j]);
    }}
    for (i = 0; i < NK; ++i) {{
        {T} g = {z0}, lo, hi, w;
        for (j = 0; j < NJ; ++j) {{
            g += {name}_G[i][j] * q[j];
        }}
        lo = {_lit(1.0, T)} - (g - {name}_GLO[i]) / ({name}_GN[i] * {_lit(math.radians(15.0), T)});
        hi = {_lit(1.0, T)} - ({name}_GHI[i] - g) / ({name}_GN[i] * {_lit(math.radians(15.0), T)});
        lo = lo < {z0} ? {z0} : (lo > {_lit(1.0, T)} ? {_lit(1.0, T)} : lo);
        hi = hi < {z0} ? {z0} : (hi > {_lit(1.0, T)} ? {_lit(1.0, T)} : hi);
        w = (lo - hi) / {name}_GN[i];
        for (j = 0; j < NJ; ++j) {{
            out[j] += {_lit(pc.limit_gain, T)} * (w * {name}_G[i][j]);
        }}
    }}
}}
"""
    return f"""{secondary}
/* Jacobi SVD of M (NC x m) through its transpose A = M' (m x NC, NC columns): A U = W with orthogonal columns,
 * |W_k| the singular values (sorted down in order), U the left and W_k / |W_k| the right singular vectors */
static void {name}_svd_t(int m, {T} A[NJ][NC], {T} U[NC][NC], {T} sv[NC], int order[NC])
{{
    {T} fro = {z0};
    int sweep, p, r, c;
    for (r = 0; r < NC; ++r) {{
        for (c = 0; c < NC; ++c) {{
            U[r][c] = r == c ? {_lit(1.0, T)} : {z0};
        }}
    }}
    for (r = 0; r < m; ++r) {{
        for (c = 0; c < NC; ++c) {{
            fro += A[r][c] * A[r][c];
        }}
    }}
    for (sweep = 0; sweep < 60; ++sweep) {{
        int rotated = 0;
        for (p = 0; p < NC - 1; ++p) {{
            for (c = p + 1; c < NC; ++c) {{
                {T} al = {z0}, be = {z0}, ga = {z0}, zeta, t, cs, sn;
                for (r = 0; r < m; ++r) {{
                    al += A[r][p] * A[r][p];
                    be += A[r][c] * A[r][c];
                    ga += A[r][p] * A[r][c];
                }}
                /* converged pair, or a column that is zero to rounding (rotating noise would never converge) */
                if (ga == {z0} || fabs{f}(ga) <= {_lit(eps, T)} * sqrt{f}(al * be) || al <= {_lit((64 * eps) ** 2, T)} * fro
                    || be <= {_lit((64 * eps) ** 2, T)} * fro) {{
                    continue;
                }}
                rotated = 1;
                zeta = (be - al) / ({_lit(2.0, T)} * ga);
                t = fabs{f}(zeta) > {_lit(1e15 if T == "double" else 1e7, T)}
                        ? {_lit(0.5, T)} / zeta
                        : copysign{f}({_lit(1.0, T)}, zeta) / (fabs{f}(zeta) + sqrt{f}({_lit(1.0, T)} + zeta * zeta));
                cs = {_lit(1.0, T)} / sqrt{f}({_lit(1.0, T)} + t * t);
                sn = cs * t;
                for (r = 0; r < m; ++r) {{
                    const {T} wp = A[r][p], wc = A[r][c];
                    A[r][p] = cs * wp - sn * wc;
                    A[r][c] = sn * wp + cs * wc;
                }}
                for (r = 0; r < NC; ++r) {{
                    const {T} vp = U[r][p], vc = U[r][c];
                    U[r][p] = cs * vp - sn * vc;
                    U[r][c] = sn * vp + cs * vc;
                }}
            }}
        }}
        if (!rotated) {{
            break;
        }}
    }}
    for (c = 0; c < NC; ++c) {{
        {T} acc = {z0};
        for (r = 0; r < m; ++r) {{
            acc += A[r][c] * A[r][c];
        }}
        sv[c] = sqrt{f}(acc);
        order[c] = c;
    }}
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
    {T} W[NK][NJ], V[NJ][NJ], sv[NJ], bh[NK], q0[NJ], Z[NJ][NJ], M[NC][NJ], A[NJ][NC], U[NC][NC], s2[NC], rhs[NC], w[NJ];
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
    if (h == 0) {{
        m = NJ;
        for (j = 0; j < NJ; ++j) {{
            for (c = 0; c < NJ; ++c) {{
                Z[j][c] = j == c ? {_lit(1.0, T)} : {z0};
            }}
        }}
    }} else {{
        {name}_svd(h, W, V, sv);
        for (c = 0; c < NJ; ++c) {{
            smax = sv[c] > smax ? sv[c] : smax;
        }}
        for (c = 0; c < NJ; ++c) {{
            if (sv[c] > {_lit(eps, T)} * ({T})(h > NJ ? h : NJ) * smax) {{
                {T} wb = {z0};
                for (i = 0; i < h; ++i) {{
                    wb += W[i][c] * bh[i];
                }}
                wb = wb / (sv[c] * sv[c]);
                for (j = 0; j < NJ; ++j) {{
                    q0[j] += V[j][c] * wb;
                }}
            }}
            if (!(sv[c] > {_lit(rank_tol, T)} * (smax > {_lit(1.0, T)} ? smax : {_lit(1.0, T)}))) {{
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
    for (i = 0; i < NC; ++i) {{ /* M = J Z, rhs = x - J q0 */
        {T} acc = {z0};
        for (c = 0; c < m; ++c) {{
            {T} s = {z0};
            for (j = 0; j < NJ; ++j) {{
                s += J[i][j] * Z[j][c];
            }}
            M[i][c] = s;
        }}
        for (j = 0; j < NJ; ++j) {{
            acc += J[i][j] * q0[j];
        }}
        rhs[i] = x[i] - acc;
    }}
    for (i = 0; i < NC; ++i) {{
        for (c = 0; c < m; ++c) {{
            A[c][i] = M[i][c];
        }}
    }}
    {name}_svd_t(m, A, U, s2, order);
    r = m < NC ? m : NC;
    smin = s2[order[r - 1]];
    if (smin < {_lit(2.0 * d, T)}) {{
        lam2 = {_lit(d * d, T)} * ({_lit(1.0, T)} - (smin / {_lit(2.0 * d, T)}) * (smin / {_lit(2.0 * d, T)}));
    }}
    for (c = 0; c < m; ++c) {{
        w[c] = {z0};
    }}
    for (k = 0; k < NC; ++k) {{
        rank += s2[k] > {_lit(1e-9 if T == "double" else 1e-5, T)} * (s2[order[0]] > {_lit(1.0, T)} ? s2[order[0]] : {_lit(1.0, T)});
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
            for (j = 0; j < NJ; ++j) {{
                zq[c] += Z[j][c] * qnull[j];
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
        for (c = 0; c < m; ++c) {{
            acc += Z[j][c] * w[c];
        }}
        qd[j] = q0[j] + acc;
    }}
}}

/* rhnc.arms.resolved_rate.resolved_rate(J, x, lo, hi, G=G, damping, speed_max, qd_null) */
static void {name}_resolved_rate({T} J[NC][NJ], const {T} xd[NC], const {T} lo[NK], const {T} hi[NK],
                                 const {T} *qnull, {T} out[NJ])
{{
    {T} x[NC], qd[NJ], g[NK], b[NK], peak = {z0}, s = {_lit(1.0, T)};
    int held[NK], over[NK], it, i, j, any;
    for (i = 0; i < NC; ++i) {{
        x[i] = isfinite(xd[i]) ? xd[i] : {z0};
        peak = fabs{f}(x[i]) > peak ? fabs{f}(x[i]) : peak;
    }}
    if (peak > {_lit(1.0e3, T)}) {{
        for (i = 0; i < NC; ++i) {{
            x[i] = x[i] * ({_lit(1.0e3, T)} / peak);
        }}
    }}
    for (i = 0; i < NK; ++i) {{
        held[i] = 0;
        b[i] = {z0};
    }}
    for (it = 0; it < NJ; ++it) {{
        {name}_task_j(J, x, held, b, qnull, qd);
        any = 0;
        for (i = 0; i < NK; ++i) {{
            g[i] = {z0};
            for (j = 0; j < NJ; ++j) {{
                g[i] += {name}_G[i][j] * qd[j];
            }}
            over[i] = !held[i] && (g[i] < lo[i] - {_lit(1e-12, T)} || g[i] > hi[i] + {_lit(1e-12, T)});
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
    if (peak > {_lit(pc.joint_speed_max, T)}) {{
        s = {_lit(pc.joint_speed_max, T)} / peak;
    }}
    for (i = 0; i < NK; ++i) {{
        const {T} lo0 = lo[i] < {z0} ? lo[i] : {z0};
        const {T} hi0 = hi[i] > {z0} ? hi[i] : {z0};
        {T} gi = {z0}, ratio = {_lit(1.0, T)};
        for (j = 0; j < NJ; ++j) {{
            gi += {name}_G[i][j] * qd[j];
        }}
        if (gi > hi0) {{
            ratio = hi0 / gi;
        }} else if (gi < lo0) {{
            ratio = lo0 / gi;
        }}
        s = ratio < s ? ratio : s;
    }}
    for (j = 0; j < NJ; ++j) {{
        out[j] = s * qd[j];
    }}
}}"""


def _cartesian_step(ctrl, arm, name: str, T: str, source: str) -> tuple[str, str]:
    """``<name>_step.h`` and ``<name>_step.c`` of a Cartesian controller: one step of :class:`rhnc.online.loop.Loop`."""
    cfg, pc = ctrl.config, ctrl.config.plant
    up, f, z0 = name.upper(), "f" if T == "float" else "", _lit(0.0, T)
    nj, nc = arm.n_joints, arm.nc
    nk = len(JointConstraints.of_arm(arm).G)
    L = pc.delay_steps + pc.guard_steps
    dd = cfg.dynamics.delay_steps
    dt = cfg.dynamics.dt
    gamma = 0.5 if cfg.dynamics.discretisation == "exact" else 0.0
    estimate, rows = _estimator_source(cfg, name, T, nc)
    velocity = cfg.dynamics.predictor != "hold"
    accel = cfg.dynamics.predictor == "constant_acceleration"
    if accel and rows != 3:
        raise InputError("the constant_acceleration predictor needs the kalman_ca estimator")
    redundant = nj > nc
    header = f"""/* {name}_step.h: the whole on-line step of the Cartesian controller {name} (generated by rhnc from
 * {source or "a controller file"}): target estimator ({cfg.estimator.kind}), nearest reachable point, error state,
 * network {name}_control (a Cartesian acceleration), its integration into a velocity command and the resolved-rate
 * step to joint velocities within the joint-limit-safe bounds; one call per period dt = {ctrl.dt:g} s, as
 * rhnc.online.loop.Loop.
 *
 *   {name}_step_state st;
 *   {name}_step_init(&st);
 *   rc = {name}_step(&st, target, q, qd, qd_cmd);   target [m] (NULL when lost), q [rad], qd [rad/s] measured;
 *                                                 qd_cmd: the joint velocity command to send [rad/s];
 *                                                 st.u: the network's command [m/s^2]
 *
 * rc: 0 normal; bit 1 the network saw a non-finite state (command zero); bit 4 no target seen yet. No heap, no
 * global or static mutable data, reentrant. Link with {name}.c and -lm.
 */
#ifndef {up}_STEP_H
#define {up}_STEP_H

#include "{name}.h"

#ifdef __cplusplus
extern "C" {{
#endif

#define {up}_NJ {nj}
#define {up}_NC {nc}
#define {up}_NK {nk}
#define {up}_SENT {max(L, 1)}
#define {up}_FLIGHT {max(dd, 1)}

typedef struct {{
    int started;                             /* the estimator has had a good measurement */
    {T} s[{rows}][{up}_NC];                      /* estimator rows: position, velocity{", acceleration" if rows == 3 else ""} */
    {T} P[{rows}][{rows}];                        /* estimator covariance (Kalman filters) */
    {T} sent[{up}_SENT][{up}_NJ];                 /* the last {L} joint commands sent (a ring, oldest at head) */
    int head;
    {T} xdot[{up}_NC];                           /* the Cartesian velocity command being integrated */
    {T} u_applied[{up}_NC];                      /* the command acting now */
    {T} flight[{up}_FLIGHT][{up}_NC];             /* the {dd} network commands in flight (a ring, oldest at fhead) */
    int fhead;
    {T} u[{up}_NC];                              /* the network's last command */
}} {name}_step_state;

void {name}_step_init({name}_step_state *st);
void {name}_step_position(const {T} q[{up}_NJ], {T} p[{up}_NC]); /* the end effector f(q) [m] */
int {name}_step({name}_step_state *st, const {T} target[{up}_NC], const {T} q[{up}_NJ], const {T} qd[{up}_NJ],
{" " * (len(name) + 10)}{T} qd_cmd[{up}_NJ]);

#ifdef __cplusplus
}}
#endif

#endif /* {up}_STEP_H */
"""
    accel_part = ""
    if accel:
        accel_part = f"""
    {{ /* the estimated target acceleration, its norm clipped to target_accel_max */
        {T} nrm = {z0}, sc;
        for (i = 0; i < NC; ++i) {{
            a[i] = st->started ? st->s[2][i] : {z0};
            nrm += a[i] * a[i];
        }}
        nrm = sqrt{f}(nrm);
        sc = {_lit(cfg.sampling.target_accel_max, T)} / (nrm > {_lit(1e-300 if T == "double" else 1e-37, T)} ? nrm : {_lit(1e-300 if T == "double" else 1e-37, T)});
        sc = sc < {_lit(1.0, T)} ? sc : {_lit(1.0, T)};
        for (i = 0; i < NC; ++i) {{
            x[2 * NC + i] = a[i] * sc;
        }}
    }}"""
    flight0 = 3 if accel else 2
    flight_part = (
        f"""
    for (k = 0; k < {dd}; ++k) {{ /* the commands in flight, oldest first */
        for (i = 0; i < NC; ++i) {{
            x[({flight0} + k) * NC + i] = st->flight[(st->fhead + k) % {dd}][i];
        }}
    }}"""
        if dd
        else ""
    )
    applied = (
        f"""
    for (i = 0; i < NC; ++i) {{ /* u joins the commands in flight, the oldest acts now */
        st->u_applied[i] = st->flight[st->fhead][i];
        st->flight[st->fhead][i] = u[i];
    }}
    st->fhead = (st->fhead + 1) % {dd};"""
        if dd
        else """
    for (i = 0; i < NC; ++i) {
        st->u_applied[i] = u[i];
    }"""
    )
    body = f"""/* {name}_step.c: generated by rhnc; see {name}_step.h. */
#include <math.h>

#include "{name}_step.h"

#define NJ {up}_NJ
#define NC {up}_NC
#define NK {up}_NK

{_fk_source(arm, name, T)}

{_jacobian_source(arm, name, T)}

{_project_source(arm, name, T)}

{estimate}

{_guard_source(cfg, arm, name, T, identity_solve=False)}
{_cartesian_source(cfg, arm, name, T)}

void {name}_step_position(const {T} q[NJ], {T} p[NC])
{{
    {name}_fk(q, p);
}}

void {name}_step_init({name}_step_state *st)
{{
    int a, b;
    st->started = 0;
    st->head = 0;
    st->fhead = 0;
    for (a = 0; a < {rows}; ++a) {{
        for (b = 0; b < NC; ++b) {{
            st->s[a][b] = {z0};
        }}
        for (b = 0; b < {rows}; ++b) {{
            st->P[a][b] = {z0};
        }}
    }}
    for (a = 0; a < {up}_SENT; ++a) {{
        for (b = 0; b < NJ; ++b) {{
            st->sent[a][b] = {z0};
        }}
    }}
    for (b = 0; b < NC; ++b) {{
        st->xdot[b] = {z0};
        st->u_applied[b] = {z0};
        st->u[b] = {z0};
        for (a = 0; a < {up}_FLIGHT; ++a) {{
            st->flight[a][b] = {z0};
        }}
    }}
}}

int {name}_step({name}_step_state *st, const {T} target[NC], const {T} q[NJ], const {T} qd[NJ], {T} qd_cmd[NJ])
{{
    {T} J[NC][NJ], p[NC], v[NC], pg[NC], vg[NC], goal[NC], x[{up}_N], u[NC], lo[NK], hi[NK], xd[NC]{
        ", a[NC]" if accel else ""
    };
    {T} {"qnull[NJ], " if redundant else ""}dummy = {z0};
    int rc = 0, i, j{", k" if dd else ""};
    (void)dummy;
    {name}_jac(q, J);
    {name}_fk(q, p);
    for (i = 0; i < NC; ++i) {{ /* v = J qd + (1 - gamma) dt u_applied */
        {T} acc = {z0};
        for (j = 0; j < NJ; ++j) {{
            acc += J[i][j] * qd[j];
        }}
        v[i] = acc + {_lit((1.0 - gamma) * dt, T)} * st->u_applied[i];
    }}
    if (!{name}_estimate(st, target, pg, vg)) {{ /* no target seen yet: hold still */
        rc |= 4;
        for (i = 0; i < NC; ++i) {{
            pg[i] = p[i];
            vg[i] = {z0};
        }}
    }}
    {name}_project(pg, goal);
    for (i = 0; i < NC; ++i) {{
        x[i] = goal[i] - p[i];
        x[NC + i] = {"vg[i]" if velocity else z0} - v[i];
    }}{accel_part}{flight_part}
    if ({name}_control(x, u)) {{
        rc |= 1;
    }}
    {name}_bounds(st, q, qd, lo, hi);{
        f'''
    {name}_secondary(q, qnull);'''
        if redundant
        else ""
    }
    for (i = 0; i < NC; ++i) {{
        xd[i] = st->xdot[i] + {_lit(gamma * dt, T)} * u[i];
    }}
    {name}_resolved_rate(J, xd, lo, hi, {"qnull" if redundant else "0"}, qd_cmd);
    for (i = 0; i < NC; ++i) {{ /* xdot = J qd_cmd + (1 - gamma) dt u */
        {T} acc = {z0};
        for (j = 0; j < NJ; ++j) {{
            acc += J[i][j] * qd_cmd[j];
        }}
        st->xdot[i] = acc + {_lit((1.0 - gamma) * dt, T)} * u[i];
        st->u[i] = u[i];
    }}{applied}
{
        ""
        if not L
        else f'''    for (j = 0; j < NJ; ++j) {{ /* the joint command joins the ring, replacing the oldest */
        st->sent[st->head][j] = qd_cmd[j];
    }}
    st->head = (st->head + 1) % {L};
'''
    }    return rc;
}}
"""
    return header, body
