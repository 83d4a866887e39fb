"""Online joint-space NMPC and the exact per-sample optimum of the joint-space problem, with CasADi.

The problem is the one the joint-space networks are trained on
(:class:`rhnc.problems.joint.JointProblem`): ``nq`` joint velocity commands
``|u_j| <= U_j`` to velocity servos with lag ``tau`` (integrated exactly over
a step), the target predicted at constant velocity (``p_t = p + t dt w``), and
the cost, a sum of squares::

    J = sum_{t<T} [ q_e ||e_{t+1}||^2 + r sum_j (u_tj / U_j)^2 + q_post ||q_{t+1} - q_home||^2
                    + q_lim B(q_{t+1}) ] + terminal_e ||e_T||^2,     e_t = p_t - f(q_t),

with ``B`` the squared ramp barrier on the joint limits and the arm's coupled
rows (iCub's shoulder cables) and ``f`` the forward kinematics of
:func:`rhnc.arms.chain.chain_of` evaluated on CasADi symbols. The state
``x = (q, qd, e, w)`` is the parameter of every solve.

The online controller solves exactly this problem, the limits entering through
the barrier as for the networks (no hard joint constraints: the costs then
compare, and the closed loop's joint-limit guard stays the last line of
defence); only the command bound is a hard constraint. The dynamics are linear
in ``(q, qd, u)``, the forward kinematics make the cost non-convex.

Transcriptions: ``single`` shooting (the ``T nq`` commands are the unknowns,
bounds only) and ``multiple`` shooting (unknowns ``(z_0, u_0, z_1, ..., z_T)``,
``z = (q, qd)``, ordered stage by stage with the dynamics as equality
constraints, the structure fatrop and hpipm exploit). Hessians: ``exact`` or
``gauss-newton`` (``2 J_r^T J_r`` of the residuals ``r``, ``J = ||r||^2``,
positive semidefinite and free of the kinematics' second derivatives).
:data:`SOLVERS` lists the configurations surveyed; ``rti-*`` stop after one
SQP iteration per control step (the real-time iteration: the solution is
refined along the closed loop instead of converged at every step).

Every solve is warm-started from the previous solution shifted by one stage
(primal and dual values), the last stage repeated.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from rhnc.baselines.nmpc.warm import IPOPT_WARM, WarmStarts
from rhnc.errors import InputError
from rhnc.problems.servo import servo_lag

__all__ = ["SOLVERS", "JointNMPC", "JointOptimum", "SolverConfig", "casadi_cost", "casadi_position", "joint_optimum"]


@dataclass(frozen=True)
class SolverConfig:
    """One NMPC configuration: CasADi ``nlpsol`` plugin, QP solver of the SQP method, transcription, Hessian,
    iteration cap (``None``: converge)."""

    plugin: str
    qp: str | None
    form: str
    hessian: str
    max_iter: int | None = None


SOLVERS: dict[str, SolverConfig] = {
    "ipopt": SolverConfig("ipopt", None, "single", "exact"),
    "ipopt-ms": SolverConfig("ipopt", None, "multiple", "exact"),
    "ipopt-gn-ms": SolverConfig("ipopt", None, "multiple", "gauss-newton"),
    "fatrop": SolverConfig("fatrop", None, "multiple", "exact"),
    "sqp-qrqp": SolverConfig("sqpmethod", "qrqp", "multiple", "gauss-newton"),
    "sqp-osqp": SolverConfig("sqpmethod", "osqp", "multiple", "gauss-newton"),
    "sqp-hpipm": SolverConfig("sqpmethod", "hpipm", "multiple", "gauss-newton"),
    # qpOASES is a dense active-set solver: the condensed problem (T nq commands, bounds only) suits it; on the
    # stage-wise one a single step of the iCub arm took about a minute here
    "sqp-qpoases": SolverConfig("sqpmethod", "qpoases", "single", "exact"),
    "rti-qrqp": SolverConfig("sqpmethod", "qrqp", "multiple", "gauss-newton", 1),
    "rti-hpipm": SolverConfig("sqpmethod", "hpipm", "multiple", "gauss-newton", 1),
}


def casadi_position(problem, q):
    """Forward kinematics ``f(q)`` ``(nc, 1)`` of the problem's arm on a CasADi symbol ``q`` ``(nq, 1)``."""
    from rhnc.arms.chain import chain_of

    return chain_of(problem.arm).position(q)[: problem.nc]


def _residuals(problem, x0, q1, u, t: int):
    """Stage ``t``'s residuals (a CasADi column, :meth:`rhnc.problems.joint.JointProblem.stage_residuals` and, at the last
    stage, the terminal ones) whose squares sum to its cost; ``q1`` the joints after ``u``."""
    import casadi as ca

    nq, layout = problem.nq, problem.layout
    p = x0[layout.slice("e")] + casadi_position(problem, x0[:nq])  # the target now
    e = p + (t + 1) * problem.dt * x0[layout.slice("w")] - casadi_position(problem, q1)
    rows = [np.sqrt(problem.q_e) * e, np.sqrt(problem.r) * u / problem.u_max]
    if problem.redundant:
        rows.append(np.sqrt(problem.q_post) * (q1 - problem.arm.q_home))
    g = ca.mtimes(ca.DM(problem.A_lim), q1) - (problem.b_lim - problem.d_lim)
    rows.append(np.sqrt(problem.q_lim) * ca.fmax(g, 0.0) / problem.d_lim)
    if t == problem.horizon - 1:
        rows.append(np.sqrt(problem.terminal_e) * e)
    return ca.vertcat(*rows)


def _step(problem, q, qd, u):
    """The servo model of :meth:`rhnc.problems.joint.JointProblem.step` on the joints (``qd`` is ``None`` when ``tau = 0``)."""
    q1, qd1 = servo_lag(q, qd, u, problem.dt, problem.tau)
    return q1, (qd1 if problem.tau > 0 else None)


def _nz(problem) -> int:
    """Length of the servo state ``z = (q, qd)`` (``q`` alone when ``tau = 0``)."""
    return problem.layout.slice("e").start


def _split_z(problem, z):
    nq = problem.nq
    return z[:nq], (z[nq:] if problem.tau > 0 else None)


def _join_z(q, qd):
    import casadi as ca

    return q if qd is None else ca.vertcat(q, qd)


def casadi_cost(problem):
    """``J(x0, U)`` as a CasADi ``Function``: state ``x0`` ``(n,)``, commands ``U`` ``(nq, T)`` (column ``t`` is
    ``u_t``)."""
    import casadi as ca

    nq, T = problem.nq, problem.horizon
    x0, U = ca.SX.sym("x0", problem.n), ca.SX.sym("U", nq, T)
    (q, qd), res = _split_z(problem, x0[: _nz(problem)]), []
    for t in range(T):
        q, qd = _step(problem, q, qd, U[:, t])
        res.append(_residuals(problem, x0, q, U[:, t], t))
    return ca.Function("joint_cost", [x0, U], [ca.sumsqr(ca.vertcat(*res))], ["x0", "U"], ["J"])


@dataclass(frozen=True, eq=False)
class _NLP:
    """A transcription: the NLP, bounds, and the maps between its unknowns and the commands."""

    nlp: dict
    residuals: Any
    lbx: np.ndarray
    ubx: np.ndarray
    ng: int
    shift_w: np.ndarray
    shift_g: np.ndarray
    u_index: np.ndarray  # (T, nq) positions of the commands in the unknowns


def _transcribe(problem, form: str, sign: float = 1.0) -> _NLP:
    """``sign`` of the dynamics gaps: fatrop's structure detection wants ``z_{t+1} - A z_t - B u_t``, hpipm's
    the opposite."""
    import casadi as ca

    nq, T, U = problem.nq, problem.horizon, problem.u_max
    x0 = ca.SX.sym("x0", problem.n)
    if form == "single":
        w = ca.SX.sym("u", nq * T)
        (q, qd), res = _split_z(problem, x0[: _nz(problem)]), []
        for t in range(T):
            u = w[t * nq : (t + 1) * nq]
            q, qd = _step(problem, q, qd, u)
            res.append(_residuals(problem, x0, q, u, t))
        r = ca.vertcat(*res)
        blocks = np.arange(T * nq).reshape(T, nq)
        return _NLP(
            {"x": w, "p": x0, "f": ca.sumsqr(r), "g": ca.SX(0, 1)},
            r,
            np.tile(-U, T),
            np.tile(U, T),
            0,
            np.concatenate([blocks[1:], blocks[-1:]]).ravel(),
            np.zeros(0, int),
            blocks,
        )
    nz = _nz(problem)
    zs = [ca.SX.sym(f"z{t}", nz) for t in range(T + 1)]
    us = [ca.SX.sym(f"u{t}", nq) for t in range(T)]
    parts, gaps, res, lbx, ubx = [], [], [], [], []
    for t in range(T):
        parts += [zs[t], us[t]]
        q_t, qd_t = _split_z(problem, zs[t])
        gaps.append(sign * (zs[t + 1] - _join_z(*_step(problem, q_t, qd_t, us[t]))))
        if t == 0:
            gaps.append(zs[0] - x0[:nz])  # stage 0: the initial state, as fatrop's structure detection wants
        res.append(_residuals(problem, x0, zs[t + 1][:nq], us[t], t))
        lbx += [-np.inf] * nz + list(-U)
        ubx += [np.inf] * nz + list(U)
    parts.append(zs[T])
    lbx += [-np.inf] * nz
    ubx += [np.inf] * nz
    r = ca.vertcat(*res)
    stage = nz + nq
    vblocks = np.arange(T * stage).reshape(T, stage)
    shift_w = np.concatenate([vblocks[1:].ravel(), vblocks[-1], T * stage + np.arange(nz)])
    gap_rows = [np.arange(nz)] + [2 * nz + t * nz + np.arange(nz) for t in range(T - 1)]  # [gap_0, init, gap_1..]
    shifted = gap_rows[1:] + gap_rows[-1:]
    shift_g = np.concatenate([shifted[0], nz + np.arange(nz), *shifted[1:]])
    g = ca.vertcat(*gaps)
    return _NLP(
        {"x": ca.vertcat(*parts), "p": x0, "f": ca.sumsqr(r), "g": g},
        r,
        np.array(lbx),
        np.array(ubx),
        g.shape[0],
        shift_w,
        shift_g,
        vblocks[:, nz:],
    )


def _gauss_newton(nlp: _NLP, upper: bool):
    """The Gauss-Newton Hessian of the Lagrangian, ``lam_f 2 J_r^T J_r`` (the constraints are linear), as the
    ``hess_lag`` function ``nlpsol`` takes (upper triangle for IPOPT)."""
    import casadi as ca

    w, p = nlp.nlp["x"], nlp.nlp["p"]
    lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", nlp.ng)
    Jr = ca.jacobian(nlp.residuals, w)
    H = lam_f * 2.0 * ca.mtimes(Jr.T, Jr)
    return ca.Function(
        "nlp_hess_l",
        [w, p, lam_f, lam_g],
        [ca.triu(H) if upper else H],
        ["x", "p", "lam_f", "lam_g"],
        ["triu_hess_gamma_x_x" if upper else "hess_gamma_x_x"],
    )


def _options(cfg: SolverConfig, tol: float, ng: int, warm: bool, problem) -> dict:
    """Quiet, tolerance-``tol`` options of a configuration."""
    T, nq, nz = problem.horizon, problem.nq, _nz(problem)
    if cfg.plugin == "ipopt":
        opts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": tol, "ipopt.max_iter": 500}
        if warm:
            opts.update(IPOPT_WARM)
        return opts
    if cfg.plugin == "fatrop":
        return {
            "print_time": False,
            "structure_detection": "auto",
            "equality": [True] * ng,
            "fatrop.print_level": 0,
            "fatrop.tol": tol,
            "fatrop.max_iter": 500,
        }
    by_qp: dict[str, dict[str, Any]] = {
        "qrqp": {"print_iter": False, "print_header": False, "print_info": False},
        "qpoases": {"printLevel": "none"},
        "osqp": {"osqp": {"verbose": False, "eps_abs": tol, "eps_rel": tol, "polish": True, "max_iter": 4000}},
        "hpipm": {
            "hpipm": {"mode": "robust", "warm_start": 0, "iter_max": 50},  # hpipm's warm start and tight
            # residual targets each made a step 10-20x slower here; the SQP's own tolerance decides
            # the stage structure (z_t, u_t; the initial state as stage 0's constraint rows), told not guessed
            "N": T,
            "nx": [nz] * (T + 1),
            "nu": [nq] * T + [0],
            "ng": [nz] + [0] * T,
        },
    }
    qp_opts = by_qp[cfg.qp or ""]
    return {
        "print_time": False,
        "print_header": False,
        "print_iteration": False,
        "print_status": False,
        "qpsol": cfg.qp,
        "qpsol_options": {**qp_opts, "error_on_fail": False},
        "tol_pr": tol,
        "tol_du": tol,
        "max_iter": cfg.max_iter or 100,
        "error_on_fail": False,
    }


def _parse(solver: str) -> tuple[str, bool]:
    """``"name"`` or ``"name+jit"`` -> (:data:`SOLVERS` key, jit)."""
    key, jit = (solver[:-4], True) if solver.endswith("+jit") else (solver, False)
    if key not in SOLVERS:
        raise InputError(f"unknown joint NMPC solver {solver!r}; allowed: {', '.join(SOLVERS)} (each also with '+jit')")
    return key, jit


@dataclass(frozen=True)
class JointSolution:
    """One finite-horizon solve: commands ``(T, nq)``, its cost (recomputed by :func:`casadi_cost`), solver record."""

    us: np.ndarray
    cost: float
    success: bool
    iterations: int


class JointNMPC(WarmStarts):
    """Receding-horizon controller solving the joint-space finite-horizon problem on line at every step.

    Parameters
    ----------
    problem
        The task's joint-space problem (:func:`rhnc.problems.joint.build_joint_problem`).
    solver
        A key of :data:`SOLVERS`; with the suffix ``+jit`` the NLP's functions are compiled to C at
        construction (needs a C compiler; a minute or so for the 7-DOF arm).
    tol
        Solver tolerance (IPOPT/fatrop ``tol``; SQP primal and dual tolerances).
    warm_start
        Start each solve from the previous solution shifted by one stage.

    Attributes
    ----------
    failures, solves
        Solves the solver did not report as successful (their command is still applied), and all solves,
        since the last :meth:`reset`. A real-time iteration (``rti-*``) stops after one iteration by design
        and is not counted as failed for that.

    Examples
    --------
    >>> ctrl = JointNMPC(build_joint_problem(cfg), "fatrop")        # doctest: +SKIP
    >>> u = ctrl.control(x)                                         # doctest: +SKIP
    """

    def __init__(self, problem, solver: str = "fatrop", *, tol: float = 1e-8, warm_start: bool = True):
        import casadi as ca

        key, jit = _parse(solver)
        cfg = SOLVERS[key]
        self.problem, self.solver, self.tol, self.warm_start, self.config = problem, solver, tol, warm_start, cfg
        self.n, self.m, self.stages = problem.n, problem.nq, problem.horizon
        self.u_max = np.asarray(problem.u_max, float)
        self._t = _transcribe(problem, cfg.form, -1.0 if cfg.qp == "hpipm" else 1.0)
        opts = _options(cfg, tol, self._t.ng, warm_start, problem)
        if cfg.hessian == "gauss-newton":
            opts["hess_lag"] = _gauss_newton(self._t, upper=cfg.plugin == "ipopt")
        if jit:
            opts.update({"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O2"], "verbose": False}})
        self._nlp = ca.nlpsol(f"jnmpc_{key}".replace("-", "_"), cfg.plugin, self._t.nlp, opts)
        self._cost = casadi_cost(problem)
        # sqpmethod stops with "search direction too small" when the step underflows at a converged point (the
        # Gauss-Newton steps near a solution with nonzero residuals); a real-time iteration stops by design
        self._also_success = {"Search_Direction_Becomes_Too_Small"} | (
            {"Maximum_Iterations_Exceeded"} if cfg.max_iter is not None else set()
        )
        # Constant arguments converted to CasADi matrices once (a NumPy conversion per call costs tens of us).
        ng = self._t.ng
        self._const = {
            "lbx": ca.DM(self._t.lbx),
            "ubx": ca.DM(self._t.ubx),
            **({"lbg": ca.DM.zeros(ng), "ubg": ca.DM.zeros(ng)} if ng else {}),
        }
        self.reset()

    def initial_guess(self, x0: np.ndarray, us: np.ndarray) -> dict:
        """The unknowns of the commands ``us`` ``(T, nq)`` from ``x0`` (their rollout for multiple shooting)."""
        us = np.clip(np.asarray(us, float), -self.u_max, self.u_max)
        if self.config.form == "single":
            return {"x0": us.ravel()}
        (q, qd), parts = _split_z(self.problem, x0[: _nz(self.problem)]), []
        for t in range(self.stages):
            parts += [q, qd, us[t]] if qd is not None else [q, us[t]]
            q, qd = _step(self.problem, q, qd, us[t])
        return {"x0": np.concatenate(parts + ([q, qd] if qd is not None else [q]))}

    def _solve(self, x0: np.ndarray, guess: dict) -> np.ndarray:
        sol = self._nlp(p=x0, **self._const, **guess)
        stats = self._nlp.stats()
        w = sol["x"].full().ravel()
        t = self._t
        self._guess = {"x0": w[t.shift_w], "lam_x0": sol["lam_x"].full().ravel()[t.shift_w]}
        if t.ng:
            self._guess["lam_g0"] = sol["lam_g"].full().ravel()[t.shift_g]
        success = bool(stats["success"]) or stats.get("return_status") in self._also_success
        self.solves += 1
        self.failures += not success
        us = np.clip(w[t.u_index], -self.u_max, self.u_max)
        self._last = (x0, us, success, int(stats.get("iter_count", -1)))
        return us

    def solve(self, x0, *, us_guess: np.ndarray | None = None, warm: bool | None = None) -> JointSolution:
        """Solve from ``x0`` ``(n,)``: from the commands ``us_guess`` ``(T, nq)`` if given, else warm-started
        (if ``warm``, default ``warm_start``) or from zero commands."""
        x0 = self._check(x0)
        if us_guess is not None:
            guess = self.initial_guess(x0, us_guess)
        else:
            guess = (
                self._guess
                if (self.warm_start if warm is None else warm)
                else self.initial_guess(x0, np.zeros((self.stages, self.m)))
            )
        self._solve(x0, guess)
        return self.last_solution()

    def last_solution(self) -> JointSolution:
        """The latest solve, its cost recomputed from its commands."""
        if self._last is None:
            raise InputError("no solve yet: call solve() or control() first")
        x0, us, success, iterations = self._last
        return JointSolution(us=us, cost=float(self._cost(x0, us.T)), success=success, iterations=iterations)

    def _check(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n,):
            raise InputError(f"state must have shape ({self.n},), got {x.shape}")
        return x

    def control(self, x, stage: int = 0) -> np.ndarray:
        """The receding-horizon command: ``u_0`` of the problem solved from ``x`` ``(n,)`` (zero for a state with
        a non-finite component)."""
        x = self._check(x)
        if not np.all(np.isfinite(x)):
            return np.zeros(self.m)
        if not self._guess:
            self._guess = self.initial_guess(x, np.zeros((self.stages, self.m)))
        return self._solve(
            x, self._guess if self.warm_start else self.initial_guess(x, np.zeros((self.stages, self.m)))
        )[stage]

    __call__ = control


@dataclass(frozen=True)
class JointOptimum:
    """Per-sample optima from ``N`` states: costs ``(N,)``, commands ``(N, T, nq)``, success ``(N,)`` and which
    start gave the best (``(N,)``, an index into the starts; success: some solve from that state converged)."""

    cost: np.ndarray
    us: np.ndarray
    success: np.ndarray
    best_start: np.ndarray


def joint_optimum(
    problem,
    x0: np.ndarray,
    starts: dict[str, np.ndarray] | None = None,
    *,
    tol: float = 1e-10,
    solver: str = "ipopt-ms",
) -> JointOptimum:
    """The per-sample optimum of the joint-space problem from each ``x0`` ``(N, n)``, best of several starts.

    IPOPT over the whole command sequence (multiple shooting, exact Hessian) to tolerance ``tol``, from
    zero commands and from each entry of ``starts`` (name -> commands ``(N, T, nq)``, for example the
    networks' own rollout: the optimum is then never worse than it). Each start's solution is scored by
    :func:`casadi_cost`; the start commands themselves are candidates too, so a start the solver could
    only make worse is kept as it is.
    """
    x0 = np.atleast_2d(np.asarray(x0, dtype=float))
    N, T, nq = len(x0), problem.horizon, problem.nq
    guesses = {"zero": np.zeros((N, T, nq)), **(starts or {})}
    ctrl = JointNMPC(problem, solver, tol=tol, warm_start=False)
    cost = ctrl._cost
    best_j, best_u = np.full(N, np.inf), np.zeros((N, T, nq))
    ok, which = np.zeros(N, bool), np.zeros(N, int)
    for k, us_all in enumerate(guesses.values()):
        for i in range(N):
            cands = [(float(cost(x0[i], np.clip(us_all[i], -ctrl.u_max, ctrl.u_max).T)), us_all[i])]
            sol = ctrl.solve(x0[i], us_guess=us_all[i])
            cands.append((sol.cost, sol.us))
            ok[i] |= sol.success
            for j, us in cands:
                if j < best_j[i]:
                    best_j[i], best_u[i], which[i] = j, us, k
    return JointOptimum(cost=best_j, us=best_u, success=ok, best_start=which)
