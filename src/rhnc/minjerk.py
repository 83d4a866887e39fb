"""Minimum-jerk reaching: the finite-horizon neural solution against the closed form and the exact optimum.

A reaching movement starts at rest at ``start`` and must arrive at rest at
``goal`` after ``D = T * dt`` seconds. With the goal at rest the error state is
``x = (goal - p, -v, -a)`` (order-3 chain, :mod:`rhnc.problem`), so a movement
starts from ``x_0 = (goal - start, 0, 0)``. All ``T`` stage networks are used in
turn, ``u_t = mu_t(x_t)`` (the finite-horizon solution the paper compares in its
Figure 2), and the resulting end-effector trajectory is compared with

- the Flash-Hogan closed form (:mod:`rhnc.baselines.minjerk`): the shape;
- the exact optimum of the same discrete problem (Riccati,
  :mod:`rhnc.baselines.lq`): the cost and the trajectory.

Deviations are RMS over the ``T + 1`` instants ``t_k = k dt`` of the
Euclidean distance between positions, also given as a fraction of the
amplitude ``|goal - start|``. The joint trajectories come from the planar
arm's damped-least-squares pseudo-inverse (:func:`rhnc.resolved_rate.resolved_rate`),
integrated with a position correction so that the joints stay on the
Cartesian path (closed-loop inverse kinematics).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .baselines.lq import lq_from_problem
from .baselines.minjerk import PEAK_SPEED_FACTOR, minimum_jerk, minimum_jerk_cost
from .errors import InputError
from .problem import Problem, build_problem
from .resolved_rate import joint_velocity_bounds, resolved_rate
from .rollout import rollout

__all__ = ["Reach", "check_minjerk_controller", "compare", "joint_trajectory", "reach", "plot_reach"]


def check_minjerk_controller(controller) -> Problem:
    """The problem of a minimum-jerk controller; :class:`InputError` if it is not one."""
    cfg = controller.config
    if cfg.cost.kind != "minjerk":
        raise InputError(f"the controller was trained for cost.kind = {cfg.cost.kind!r}; minimum-jerk reaching "
                         "needs one trained with cost.kind = 'minjerk' (e.g. configs/planar_minjerk.toml)")
    if controller.stages != cfg.dynamics.horizon:
        raise InputError(f"the controller has {controller.stages} stage networks, its task {cfg.dynamics.horizon} stages")
    return build_problem(cfg)


def _rms_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """RMS over the instants of the Euclidean distance between two position sequences ``(..., K, nc)``."""
    return np.sqrt(np.mean(np.sum((a - b) ** 2, axis=-1), axis=-1))


def compare(controller, problem: Problem, x0: np.ndarray) -> dict[str, np.ndarray]:
    """Neural finite-horizon movements from ``x0`` ``(N, n)`` against the closed form and the Riccati optimum.

    Positions are taken relative to the goal (``-e_p``), which leaves every
    deviation unchanged, so only ``x0 = (goal - start, 0, 0)`` is needed.

    Returns
    -------
    dict
        Arrays ``(N,)``: ``amplitude_m``, ``cost``, ``optimal_cost``,
        ``closed_form_cost`` (the continuous ``720 A^2 / D^5``),
        ``suboptimality`` (``cost / optimal_cost - 1``), ``rms_dev_closed_form_m``,
        ``rms_dev_optimum_m``, ``optimum_rms_dev_closed_form_m`` (the optimum's own
        distance to the closed form: discretisation and terminal penalty),
        ``peak_speed_m_s``, ``peak_speed_closed_form_m_s``, ``peak_speed_error``
        (relative), ``final_error_m`` and ``final_speed_m_s``.
    """
    x0 = np.atleast_2d(np.asarray(x0, dtype=float))
    nc, T, dt = problem.nc, problem.horizon, problem.dt
    duration = T * dt
    xs, us = rollout(problem.step, controller.policy, x0, T)
    lq = lq_from_problem(problem)
    xo = lq.rollout(x0)[0]
    d = x0[:, :nc]
    amp = np.linalg.norm(d, axis=1)
    # The closed form from -d (start, relative to the goal) to 0, at the T+1 instants.
    shape = minimum_jerk(dt * np.arange(T + 1), np.zeros(1), np.ones(1), duration).p[:, 0]
    p_ref = -d[:, None, :] * (1.0 - shape)[None, :, None]
    p_nn, p_opt = -xs[..., :nc], -xo[..., :nc]
    speed = np.linalg.norm(xs[..., nc:2 * nc], axis=-1)
    cost, optimal = problem.rollout_cost(xs, us), lq.cost(x0)
    peak_ref = PEAK_SPEED_FACTOR * amp / duration
    return {
        "amplitude_m": amp,
        "cost": cost,
        "optimal_cost": optimal,
        "closed_form_cost": minimum_jerk_cost(amp, duration),
        "suboptimality": cost / optimal - 1.0,
        "rms_dev_closed_form_m": _rms_distance(p_nn, p_ref),
        "rms_dev_optimum_m": _rms_distance(p_nn, p_opt),
        "optimum_rms_dev_closed_form_m": _rms_distance(p_opt, p_ref),
        "peak_speed_m_s": speed.max(axis=-1),
        "peak_speed_closed_form_m_s": peak_ref,
        "peak_speed_error": speed.max(axis=-1) / peak_ref - 1.0,
        "final_error_m": np.linalg.norm(p_nn[:, -1], axis=-1),
        "final_speed_m_s": speed[:, -1],
    }


def joint_trajectory(arm, p: np.ndarray, v: np.ndarray, dt: float, damping: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """Joint angles and velocities ``(K+1, n_joints)`` realising an end-effector trajectory ``p``, ``v`` ``(K+1, nc)``.

    ``q_0`` is the inverse kinematics of ``p_0``; then each step moves the
    joints by the damped-least-squares pseudo-inverse of the Jacobian applied
    to the Cartesian step still to make, ``q <- q + dt J#(q) (p_{k+1} - f(q)) / dt``,
    twice per step (Gauss-Newton: the joints stay on the path to fourth order
    in the step, any residual is corrected at the next step), within the joint
    limits. The joint velocities are ``qd_k = J#(q_k) v_k``.
    """
    start = arm.ik(p[0])
    if not start.success:
        raise InputError(f"the start point ({', '.join(f'{c:g}' for c in p[0])}) is outside the arm's reachable workspace")
    q = start.q
    nq, free = len(q), np.full(len(q), np.inf)
    qs, qds = np.empty((len(p), nq)), np.empty((len(p), nq))
    for k in range(len(p)):
        J = arm.jacob0(q)
        qs[k], qds[k] = q, resolved_rate(J, v[k], -free, free, damping=damping)
        for _ in range(2 if k + 1 < len(p) else 0):
            lo, hi = joint_velocity_bounds(q, np.zeros(nq), np.zeros(nq), arm.q_min, arm.q_max, dt, 0.0, 0.0, np.inf)
            q = q + dt * resolved_rate(arm.jacob0(q), (p[k + 1] - arm.position(q)) / dt, lo, hi, damping=damping)
    return qs, qds


@dataclass(frozen=True, eq=False)
class Reach:
    """One reaching movement: neural, closed form and Riccati optimum, Cartesian and joint trajectories.

    Arrays have ``T+1`` rows, one per instant ``t_k = k dt`` (``u`` has ``T``).
    ``ee_*`` is the neural movement, ``ref_*`` the closed form, ``opt_*`` the
    Riccati optimum; ``q_*``/``qd_*`` the joint angles and velocities of each.
    """

    t: np.ndarray
    start: np.ndarray
    goal: np.ndarray
    ee_p: np.ndarray
    ee_v: np.ndarray
    u: np.ndarray
    ref_p: np.ndarray
    ref_v: np.ndarray
    opt_p: np.ndarray
    opt_v: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    ref_q: np.ndarray
    ref_qd: np.ndarray
    opt_q: np.ndarray
    opt_qd: np.ndarray
    metrics: dict


def reach(controller, start, goal, arm=None) -> Reach:
    """The finite-horizon neural movement from ``start`` to ``goal`` (``(nc,)`` [m]) and its references.

    Parameters
    ----------
    controller
        A :class:`rhnc.runtime.Controller` trained on a minimum-jerk task.
    start, goal
        End points in the arm's reachable workspace.
    arm
        The arm (default: the controller's task arm).

    Returns
    -------
    Reach
        With ``metrics``: those of :func:`compare` for this pair (plain floats),
        the amplitude-relative deviations ``rms_dev_closed_form_rel`` and
        ``rms_dev_optimum_rel``, and ``joint_path_error_max_m`` (largest
        distance between the forward kinematics of the joints and the neural
        path) and ``joint_speed_max_rad_s``.

    Raises
    ------
    InputError
        Not a minimum-jerk controller, a point outside the workspace, or ``start == goal``.
    """
    from .arms import arm_for

    problem = check_minjerk_controller(controller)
    cfg = controller.config
    arm = arm_for(cfg) if arm is None else arm
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    for name, point in (("start", start), ("goal", goal)):
        if point.shape != (problem.nc,) or not np.all(np.isfinite(point)):
            raise InputError(f"{name} must be {problem.nc} finite coordinates, got {point.tolist()}")
        if not arm.ik(point).success:
            raise InputError(f"{name} point ({', '.join(f'{c:g}' for c in point)}) is outside the arm's reachable workspace")
    if np.linalg.norm(goal - start) == 0.0:
        raise InputError("start and goal coincide: there is no movement to make")
    nc, dt, T = problem.nc, problem.dt, problem.horizon
    x0 = np.concatenate([goal - start, np.zeros((problem.order - 1) * nc)])
    xs, us = rollout(problem.step, controller.policy, x0, T)
    xo = lq_from_problem(problem).rollout(x0)[0]
    t = dt * np.arange(T + 1)
    ref = minimum_jerk(t, start, goal, T * dt)
    ee_p, ee_v, opt_p, opt_v = goal - xs[:, :nc], -xs[:, nc:2 * nc], goal - xo[:, :nc], -xo[:, nc:2 * nc]
    damping = cfg.plant.damping
    q, qd = joint_trajectory(arm, ee_p, ee_v, dt, damping)
    ref_q, ref_qd = joint_trajectory(arm, ref.p, ref.v, dt, damping)
    opt_q, opt_qd = joint_trajectory(arm, opt_p, opt_v, dt, damping)
    metrics = {k: float(v[0]) for k, v in compare(controller, problem, x0).items()}
    amp = metrics["amplitude_m"]
    metrics.update({
        "rms_dev_closed_form_rel": metrics["rms_dev_closed_form_m"] / amp,
        "rms_dev_optimum_rel": metrics["rms_dev_optimum_m"] / amp,
        "joint_path_error_max_m": float(np.max(np.linalg.norm(np.array([arm.position(qk) for qk in q]) - ee_p, axis=1))),
        "joint_speed_max_rad_s": float(np.abs(qd).max()),
        "duration_s": T * dt, "steps": T, "dt": dt, "discretisation": problem.discretisation,
        "start": start.tolist(), "goal": goal.tolist(),
    })
    return Reach(t=t, start=start, goal=goal, ee_p=ee_p, ee_v=ee_v, u=us, ref_p=ref.p, ref_v=ref.v, opt_p=opt_p,
                 opt_v=opt_v, q=q, qd=qd, ref_q=ref_q, ref_qd=ref_qd, opt_q=opt_q, opt_qd=opt_qd, metrics=metrics)


def plot_reach(r: Reach, arm, path, title: str = ""):
    """A figure like the paper's Figure 2: Cartesian and joint positions and velocities over time
    (neural against closed form and optimum), and the path in the plane with the arm drawn."""
    from .plots import _plt, workspace_outline

    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(14, 7.5))
    styles = (("neural", "k", "-", 1.6), ("closed form", "tab:orange", "--", 1.4), ("Riccati optimum", "tab:blue", ":", 1.8))

    def lines(ax, series, ylabel, names):
        for (label, color, ls, lw), data in zip(styles, series):
            for j, name in enumerate(names):
                ax.plot(r.t, data[:, j], color=color, ls=ls, lw=lw, alpha=1.0 if j == 0 else 0.55,
                        label=f"{name} {label}")
        ax.set_ylabel(ylabel)
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6.5, ncol=2)

    ax = axes[0, 0]
    outline = workspace_outline(arm)
    ax.fill(outline[:, 0], outline[:, 1], color="0.93", zorder=0, label="reachable workspace")
    for i, k in enumerate(np.linspace(0, len(r.t) - 1, 5).astype(int)):
        pts = arm.link_points(r.q[k])
        ax.plot(pts[:, 0], pts[:, 1], "-o", color=str(0.75 - 0.12 * i), lw=2.2, ms=3.5, zorder=1)
    for (label, color, ls, lw), p in zip(styles, (r.ee_p, r.ref_p, r.opt_p)):
        ax.plot(p[:, 0], p[:, 1], color=color, ls=ls, lw=lw, label=label, zorder=2)
    ax.plot(*r.start, "ko", ms=5)
    ax.plot(*r.goal, "*", color="tab:green", ms=11, label="goal")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title(title or "minimum-jerk reaching", fontsize=10)
    lines(axes[0, 1], (r.ee_p, r.ref_p, r.opt_p), "end-effector position [m]", ("x", "y"))
    lines(axes[0, 2], (r.ee_v, r.ref_v, r.opt_v), "end-effector velocity [m/s]", ("vx", "vy"))
    lines(axes[1, 0], (r.q, r.ref_q, r.opt_q), "joint angle [rad]", ("q1", "q2"))
    lines(axes[1, 1], (r.qd, r.ref_qd, r.opt_qd), "joint velocity [rad/s]", ("qd1", "qd2"))
    ax = axes[1, 2]
    m = r.metrics
    ax.plot(r.t, 1e3 * np.linalg.norm(r.ee_p - r.ref_p, axis=1), color="tab:orange", label="neural - closed form")
    ax.plot(r.t, 1e3 * np.linalg.norm(r.ee_p - r.opt_p, axis=1), color="tab:blue", label="neural - optimum")
    ax.plot(r.t, 1e3 * np.linalg.norm(r.opt_p - r.ref_p, axis=1), color="0.5", ls="--", label="optimum - closed form")
    ax.set_ylabel("position deviation [mm]")
    ax.set_xlabel("t [s]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(f"amplitude {1e3 * m['amplitude_m']:.0f} mm: RMS dev. {100 * m['rms_dev_optimum_rel']:.3f}% (optimum), "
                 f"{100 * m['rms_dev_closed_form_rel']:.3f}% (closed form)\ncost {100 * m['suboptimality']:+.3f}% "
                 f"against the optimum, peak speed {100 * m['peak_speed_error']:+.2f}%", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
