"""The residual output of a joint-space C step (``policy.residual = "dls"``, :mod:`rhnc.policy.residual`).

``u = clip(u_law + rho g(e) u_net, -U, U)``: the network's command ``u_net`` corrects the damped-least-squares law
``u_law`` of :meth:`rhnc.problems.joint.JointProblem.pinv_command` (``J' (J J' + d^2 I)^-1 (k e + w)``, clipped so
that the next joint angles stay inside the barrier's margin, then to ``+-U``), gated by
``g(e) = |e| / sqrt(|e|^2 + e0^2)``. The ``3 x 3`` solve is a Cholesky factorisation (the matrix is symmetric
positive definite: ``d^2 I`` is added), where NumPy uses LU; the two agree to rounding (its condition number is
below ``(|J|^2 + d^2) / d^2``).
"""

from __future__ import annotations

import numpy as np

from rhnc.export.cstep.literals import arr, lit
from rhnc.problems.factory import problem_for
from rhnc.problems.joint import REFERENCE_GAIN, JointProblem
from rhnc.problems.servo import servo_lag

__all__ = ["LAW_DAMPING", "residual_source"]

LAW_DAMPING = 0.01  # the damping of JointProblem.pinv_command's default, which the residual law uses


def residual_source(cfg, name: str, T: str) -> str:
    """``static void <name>_residual(q, qd, e, w, u)``: ``u`` (the network's command) becomes the residual
    controller's command (see the module)."""
    f = "f" if T == "float" else ""
    z0, one = lit(0.0, T), lit(1.0, T)
    problem = problem_for(cfg)
    assert isinstance(problem, JointProblem)  # the config's rules allow a residual on joint-space tasks only
    nq = len(problem.arm.q_min)
    margin = np.asarray(problem.d_lim[:nq], dtype=np.float64)
    # z = q + lag * qd, where the servo's lag carries the joints on its own; q' = z + gain_u u
    lag = float(servo_lag(0.0, 1.0, 0.0, problem.dt, problem.tau)[0]) if problem.tau > 0 else 0.0
    gain_u = float(servo_lag(0.0, 0.0, 1.0, problem.dt, problem.tau)[0])
    rho, e0 = float(cfg.policy.residual_scale), float(cfg.policy.residual_gate)
    gate = ""
    if e0 > 0:
        gate = f"""
    {{ /* the gate |e| / sqrt(|e|^2 + e0^2) */
        {T} e2 = {z0};
        for (i = 0; i < NC; ++i) {{
            e2 += e[i] * e[i];
        }}
        sh = sqrt{f}(e2 / (e2 + {lit(e0 * e0, T)}));
    }}"""
    return f"""static const {T} {name}_LAW_HI[NJ] = {arr(np.asarray(problem.arm.q_max, float) - margin, T)};
static const {T} {name}_LAW_LO[NJ] = {arr(np.asarray(problem.arm.q_min, float) + margin, T)};
static const {T} {name}_LAW_U[NJ] = {arr(np.asarray(problem.u_max, float), T)};

/* rhnc.policy.residual.ResidualOutput: u = clip(u_law + rho g(e) u, -U, U), u_law the damped-least-squares law
 * rhnc.problems.joint.JointProblem.pinv_command(x, REFERENCE_GAIN) */
static void {name}_residual(const {T} q[NJ], const {T} qd[NJ], const {T} e[NC], const {T} w[NC], {T} u[NJ])
{{
    {T} J[NC][NJ], p[NC], A[NC][NC], y[NC], sh = {one};
    int i, j, k;
    (void)qd;
    {name}_jac(q, J, p);
    for (i = 0; i < NC; ++i) {{ /* A = J J' + d^2 I, y = k e + w */
        for (k = 0; k < NC; ++k) {{
            {T} acc = {z0};
            for (j = 0; j < NJ; ++j) {{
                acc += J[i][j] * J[k][j];
            }}
            A[i][k] = acc + (i == k ? {lit(LAW_DAMPING**2, T)} : {z0});
        }}
        y[i] = {lit(REFERENCE_GAIN, T)} * e[i] + w[i];
    }}
    for (k = 0; k < NC; ++k) {{ /* Cholesky A = L L' in place (lower triangle), then L L' y = k e + w */
        for (j = 0; j < k; ++j) {{
            A[k][k] -= A[k][j] * A[k][j];
        }}
        A[k][k] = sqrt{f}(A[k][k]);
        for (i = k + 1; i < NC; ++i) {{
            for (j = 0; j < k; ++j) {{
                A[i][k] -= A[i][j] * A[k][j];
            }}
            A[i][k] = A[i][k] / A[k][k];
        }}
    }}
    for (i = 0; i < NC; ++i) {{
        for (j = 0; j < i; ++j) {{
            y[i] -= A[i][j] * y[j];
        }}
        y[i] = y[i] / A[i][i];
    }}
    for (i = NC - 1; i >= 0; --i) {{
        for (j = i + 1; j < NC; ++j) {{
            y[i] -= A[j][i] * y[j];
        }}
        y[i] = y[i] / A[i][i];
    }}{gate}
    for (j = 0; j < NJ; ++j) {{
        const {T} z = q[j]{f" + {lit(lag, T)} * qd[j]" if lag else ""};
        const {T} hi = ({name}_LAW_HI[j] - z) / {lit(gain_u, T)};
        {T} lo = ({name}_LAW_LO[j] - z) / {lit(gain_u, T)}, law = {z0}, v;
        lo = lo < hi ? lo : hi;
        for (i = 0; i < NC; ++i) {{
            law += J[i][j] * y[i];
        }}
        law = law < lo ? lo : (law > hi ? hi : law); /* within the margin, then +-U */
        law = law < -{name}_LAW_U[j] ? -{name}_LAW_U[j] : (law > {name}_LAW_U[j] ? {name}_LAW_U[j] : law);
        v = law + {lit(rho, T)} * sh * u[j];
        u[j] = v < -{name}_LAW_U[j] ? -{name}_LAW_U[j] : (v > {name}_LAW_U[j] ? {name}_LAW_U[j] : v);
    }}
}}"""
