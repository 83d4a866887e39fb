"""One NMPC transcription for any problem whose ``step`` and ``rollout_cost`` run on CasADi symbols.

A problem (:class:`rhnc.interfaces.Problem`: ``n``, ``m``, ``horizon``, ``u_max``, ``step``,
``rollout_cost`` and, for Gauss-Newton, ``rollout_residuals``) is evaluated on object arrays of CasADi
symbols (:mod:`rhnc._xp`), so the NLP is the problem's own model and cost, not a copy of them::

    min_{u_0..u_{T-1}}  J(x_0, .., x_T, u_0, .., u_{T-1})
    s.t.  x_{t+1} = step(x_t, u_t),  x_0 = the measured state (the parameter ``p``),  |u_t| <= U

Two forms:

- ``single`` shooting: the ``T m`` commands are the only unknowns (bounds only), the states their rollout;
- ``multiple`` shooting: unknowns ``(z_0, u_0, z_1, u_1, ..., z_T)`` stage by stage, the dynamics as
  equality constraints ``[gap_0, z_0 - p_z, gap_1, ..., gap_{T-1}]`` (the order fatrop's structure detection
  wants), the sparse stage structure fatrop and hpipm exploit. ``z`` is the whole state, or, for a problem
  that has ``shooting_size`` and ``stage_state(x0, z, t)`` (the joint-space one: ``z = (q, qd)``, the error
  and the target's velocity following from them and ``x0``), its leading ``shooting_size`` entries.

Hessians: ``exact``, or ``gauss-newton`` (``2 J_r^T J_r`` of the residuals ``r``, ``J = ||r||^2``, positive
semidefinite; the constraints' curvature left out). A :class:`SolverConfig` names the plugin, its QP
solver, the form, the Hessian and the options; :func:`solver_options` turns it into ``nlpsol`` options.
Every solve can be warm-started from the previous solution shifted by one stage (``shift_w``,
``shift_g``: primal and dual values, the last stage repeated).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from rhnc._xp import symbols
from rhnc.errors import InputError
from rhnc.problems.rollout import rollout

__all__ = [
    "IPOPT_WARM",
    "SolverConfig",
    "Transcription",
    "cost_function",
    "parse_solver",
    "solver_options",
    "transcribe",
]

# IPOPT warm-started near the shifted solution, with a small barrier, instead of its default pushes off the bounds.
IPOPT_WARM = {
    "ipopt.warm_start_init_point": "yes",
    "ipopt.warm_start_bound_push": 1e-9,
    "ipopt.warm_start_mult_bound_push": 1e-9,
    "ipopt.mu_init": 1e-4,
}

# Quiet options of each QP solver of the SQP method; ``qp_tol`` scales the tolerances named in _QP_TOLERANCES.
_QP_QUIET: dict[str, dict[str, Any]] = {
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False},
    "qpoases": {"printLevel": "none"},
    "osqp": {"osqp": {"verbose": False, "polish": True}},
    "hpipm": {"hpipm": {}},
    "daqp": {},
}
_QP_TOLERANCES = {"osqp": ("eps_abs", "eps_rel"), "hpipm": ("res_g_max", "res_b_max", "res_d_max", "res_m_max")}


@dataclass(frozen=True)
class SolverConfig:
    """One NMPC configuration.

    Attributes
    ----------
    plugin, qp
        CasADi ``nlpsol`` plugin (``ipopt``, ``fatrop``, ``sqpmethod``) and, for ``sqpmethod``, its QP solver.
    form, hessian
        ``single`` or ``multiple`` shooting; ``exact`` or ``gauss-newton``.
    max_iter
        Iteration cap of the SQP method (``None``: 100, i.e. converge); 1 is the real-time iteration.
    qp_options, qp_tol
        Options of the QP solver (beside the quiet ones), and the factor of the SQP tolerance its own
        tolerances get (``None``: its defaults).
    stages
        Tell the QP solver (hpipm) the stage structure instead of letting it guess; the dynamics gaps then
        take the sign ``A x + B u - x'`` it wants.
    options
        Further ``nlpsol`` options (e.g. an iteration cap of IPOPT).
    accept
        Return statuses besides ``success`` taken as a solved problem (e.g. sqpmethod's
        ``Search_Direction_Becomes_Too_Small`` at a converged point whose step underflows).
    """

    plugin: str
    qp: str | None
    form: str
    hessian: str = "exact"
    max_iter: int | None = None
    qp_options: Mapping[str, Any] = field(default_factory=dict)
    qp_tol: float | None = None
    stages: bool = False
    options: Mapping[str, Any] = field(default_factory=dict)
    accept: tuple[str, ...] = ()

    @property
    def real_time(self) -> bool:
        """A real-time iteration: stops after ``max_iter`` SQP iterations by design."""
        return self.max_iter is not None


def parse_solver(solver: str, table: Mapping[str, SolverConfig], what: str = "NMPC") -> tuple[str, bool]:
    """``"name"`` or ``"name+jit"`` -> (key of ``table``, jit)."""
    key, jit = (solver[:-4], True) if solver.endswith("+jit") else (solver, False)
    if key not in table:
        raise InputError(f"unknown {what} solver {solver!r}; allowed: {', '.join(table)} (each also with '+jit')")
    return key, jit


@dataclass(frozen=True, eq=False)
class Transcription:
    """The NLP (``x``, ``p``, ``f``, ``g``), its residuals (``None`` without Gauss-Newton), bounds, and the maps
    between its unknowns and the commands: ``shift_w``/``shift_g`` (warm start), ``u_index`` ``(T, m)``."""

    nlp: dict
    residuals: Any
    lbx: np.ndarray
    ubx: np.ndarray
    ng: int
    shift_w: np.ndarray
    shift_g: np.ndarray
    u_index: np.ndarray
    form: str
    nz: int  # unknowns per stage state (multiple shooting)

    def unknowns(self, problem, x0: np.ndarray, us: np.ndarray) -> np.ndarray:
        """The unknowns of the commands ``us`` ``(T, m)`` from ``x0`` (with their rollout for multiple shooting)."""
        if self.form == "single":
            return us.ravel()
        xs, _ = rollout(problem.step, lambda t, x: us[t], x0, len(us))
        w = np.empty(len(self.lbx))
        nz, T = self.nz, len(us)
        stage = np.arange(T * (nz + problem.m)).reshape(T, nz + problem.m)
        w[stage[:, :nz].ravel()], w[self.u_index.ravel()], w[-nz:] = xs[:-1, :nz].ravel(), us.ravel(), xs[-1, :nz]
        return w


def _residuals(problem, xs, us, hessian: str):
    import casadi as ca

    if hessian != "gauss-newton":
        return None
    r = problem.rollout_residuals(xs, us)
    if r is None:
        raise InputError("a Gauss-Newton Hessian needs a sum-of-squares cost (the problem gave no residuals)")
    return ca.vertcat(*r)


def transcribe(problem, cfg: SolverConfig) -> Transcription:
    """The NLP of ``problem`` in ``cfg``'s form, its cost the problem's ``rollout_cost`` on CasADi symbols."""
    import casadi as ca

    T, n, m = problem.horizon, problem.n, problem.m
    U = np.broadcast_to(np.asarray(problem.u_max, dtype=float), (m,))  # one bound per command component
    p, x0 = symbols("x0", n)
    if cfg.form == "single":
        w, u = symbols("u", T * m)
        us = u.reshape(T, m)
        xs, _ = rollout(problem.step, lambda t, x: us[t], x0, T)
        blocks = np.arange(T * m).reshape(T, m)
        nlp = {"x": w, "p": p, "f": problem.rollout_cost(xs, us), "g": ca.SX(0, 1)}
        shift_w = np.concatenate([blocks[1:], blocks[-1:]]).ravel()
        res = _residuals(problem, xs, us, cfg.hessian)
        return Transcription(nlp, res, np.tile(-U, T), np.tile(U, T), 0, shift_w, np.zeros(0, int), blocks, "single", 0)
    nz = getattr(problem, "shooting_size", n)
    lift = getattr(problem, "stage_state", None)
    zsym, ez = symbols("z", (T + 1) * nz)
    usym, eu = symbols("u", T * m)
    zs, us = ez.reshape(T + 1, nz), eu.reshape(T, m)
    xs = zs if lift is None else np.stack([lift(x0, zs[t], t) for t in range(T + 1)])
    sign = -1.0 if cfg.stages else 1.0
    parts: list = []
    gaps: list = []
    for t in range(T):
        parts += [zsym[t * nz : (t + 1) * nz], usym[t * m : (t + 1) * m]]
        gaps.append(ca.vertcat(*(sign * (zs[t + 1] - problem.step(xs[t], us[t])[:nz]))))
        if t == 0:
            gaps.append(
                ca.vertcat(*(zs[0] - x0[:nz]))
            )  # stage 0: the initial state, as fatrop's structure detection wants
    parts.append(zsym[T * nz :])
    lbx = np.concatenate([np.tile(np.concatenate([np.full(nz, -np.inf), -U]), T), np.full(nz, -np.inf)])
    stage = nz + m
    vblocks = np.arange(T * stage).reshape(T, stage)
    shift_w = np.concatenate([vblocks[1:].ravel(), vblocks[-1], T * stage + np.arange(nz)])
    gap_rows = [np.arange(nz)] + [2 * nz + t * nz + np.arange(nz) for t in range(T - 1)]  # [gap_0, init, gap_1, ..]
    shifted = gap_rows[1:] + gap_rows[-1:]
    shift_g = np.concatenate([shifted[0], nz + np.arange(nz), *shifted[1:]])
    g = ca.vertcat(*gaps)
    nlp = {"x": ca.vertcat(*parts), "p": p, "f": problem.rollout_cost(xs, us), "g": g}
    res = _residuals(problem, xs, us, cfg.hessian)
    return Transcription(nlp, res, lbx, -lbx, g.shape[0], shift_w, shift_g, vblocks[:, nz:], "multiple", nz)


def cost_function(problem):
    """``J(x0, U)`` as a CasADi ``Function``: state ``x0`` ``(n,)``, commands ``U`` ``(m, T)`` (column ``t`` is
    ``u_t``), the problem's own ``rollout_cost`` of the rollout of ``U`` from ``x0``."""
    import casadi as ca

    T, n, m = problem.horizon, problem.n, problem.m
    p, x0 = symbols("x0", n)
    u, eu = symbols("U", T * m)  # column-major (m, T): u_t is entries t m .. (t + 1) m
    us = eu.reshape(T, m)
    xs, _ = rollout(problem.step, lambda t, x: us[t], x0, T)
    return ca.Function("rollout_cost", [p, ca.reshape(u, m, T)], [problem.rollout_cost(xs, us)], ["x0", "U"], ["J"])


def _gauss_newton(tr: Transcription, upper: bool):
    """The Gauss-Newton Hessian of the Lagrangian, ``lam_f 2 J_r^T J_r``, as the ``hess_lag`` function
    ``nlpsol`` takes (upper triangle for IPOPT)."""
    import casadi as ca

    w, p = tr.nlp["x"], tr.nlp["p"]
    lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", tr.ng)
    Jr = ca.jacobian(tr.residuals, w)
    H = lam_f * 2.0 * ca.mtimes(Jr.T, Jr)
    return ca.Function(
        "nlp_hess_l",
        [w, p, lam_f, lam_g],
        [ca.triu(H) if upper else H],
        ["x", "p", "lam_f", "lam_g"],
        ["triu_hess_gamma_x_x" if upper else "hess_gamma_x_x"],
    )


def _qp_options(cfg: SolverConfig, tol: float, problem, nz: int) -> dict:
    qp = cfg.qp or ""
    opts = {k: dict(v) if isinstance(v, dict) else v for k, v in _QP_QUIET[qp].items()}
    inner = opts.get(qp, opts)  # osqp and hpipm take their own options in a dictionary of their name
    inner.update(cfg.qp_options)
    if cfg.qp_tol is not None:
        inner.update({k: cfg.qp_tol * tol for k in _QP_TOLERANCES[qp]})
    if cfg.stages:  # (x_t, u_t) per stage, the initial state as stage 0's constraint rows: told, not guessed
        T, m = problem.horizon, problem.m
        opts.update({"N": T, "nx": [nz] * (T + 1), "nu": [m] * T + [0], "ng": [nz] + [0] * T})
    return {**opts, "error_on_fail": False}


def solver_options(cfg: SolverConfig, tol: float, tr: Transcription, warm: bool, problem, jit: bool = False) -> dict:
    """Quiet, tolerance-``tol`` ``nlpsol`` options of a configuration (``jit``: compile the NLP's functions)."""
    if cfg.plugin == "ipopt":
        opts: dict[str, Any] = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": tol}
        if warm:
            opts.update(IPOPT_WARM)
    elif cfg.plugin == "fatrop":
        opts = {
            "print_time": False,
            "structure_detection": "auto",
            "equality": [True] * tr.ng,
            "fatrop.print_level": 0,
            "fatrop.tol": tol,
        }
    else:
        opts = {
            "print_time": False,
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "qpsol": cfg.qp,
            "qpsol_options": _qp_options(cfg, tol, problem, tr.nz),
            "tol_pr": tol,
            "tol_du": tol,
            "max_iter": cfg.max_iter or 100,
        }
    opts.update(cfg.options)
    if cfg.hessian == "gauss-newton":
        opts["hess_lag"] = _gauss_newton(tr, upper=cfg.plugin == "ipopt")
    if jit:
        opts.update({"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O2"], "verbose": False}})
    return opts
