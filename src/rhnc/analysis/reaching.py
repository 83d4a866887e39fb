"""Minimum-jerk reaching: the finite-horizon neural solution against the closed form and the exact optimum.

A reaching movement starts at rest at ``start`` and must arrive at rest at
``goal`` after ``D = T * dt`` seconds. With the goal at rest the error state is
``x = (goal - p, -v, -a)`` (order-3 chain, :mod:`rhnc.problems.cartesian`), so a movement
starts from ``x_0 = (goal - start, 0, 0)``. All ``T`` stage networks are used in
turn, ``u_t = mu_t(x_t)`` (the finite-horizon solution the paper compares in its
Figure 2), and the resulting end-effector trajectory is compared with

- the Flash-Hogan closed form (:mod:`rhnc.baselines.minjerk`): the shape;
- the exact optimum of the same discrete problem (Riccati,
  :mod:`rhnc.baselines.lq`): the cost and the trajectory.

Deviations are RMS over the ``T + 1`` instants ``t_k = k dt`` of the
Euclidean distance between positions, also given as a fraction of the
amplitude ``|goal - start|``. The joint trajectories come from the planar
arm's damped-least-squares pseudo-inverse (:func:`rhnc.arms.resolved_rate.resolved_rate`),
integrated with a position correction so that the joints stay on the
Cartesian path (closed-loop inverse kinematics).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from rhnc.arms.resolved_rate import joint_velocity_bounds, resolved_rate
from rhnc.baselines.lq import lq_from_problem
from rhnc.baselines.minjerk import PEAK_SPEED_FACTOR, minimum_jerk, minimum_jerk_cost
from rhnc.errors import InputError
from rhnc.factory import arm_for
from rhnc.problems.cartesian import CartesianProblem, build_problem
from rhnc.problems.rollout import rollout

__all__ = ["Comparison", "Reach", "check_minjerk_controller", "compare", "joint_trajectory", "reach"]


def check_minjerk_controller(controller, *, planar: bool = False) -> CartesianProblem:
    """The problem of a minimum-jerk controller; :class:`InputError` if it is not one (or, with ``planar``,
    not one for the planar arm: the CSV columns and the figure of ``rhnc minjerk`` are planar)."""
    cfg = controller.config
    if cfg.cost.kind != "minjerk":
        raise InputError(
            f"the controller was trained for cost.kind = {cfg.cost.kind!r}; minimum-jerk reaching "
            "needs one trained with cost.kind = 'minjerk' (e.g. configs/planar_minjerk.toml)"
        )
    if controller.stages != cfg.dynamics.horizon:
        raise InputError(
            f"the controller has {controller.stages} stage networks, its task {cfg.dynamics.horizon} stages"
        )
    if planar and cfg.task.arm != "planar":
        raise InputError(f"rhnc minjerk drives the planar arm; this controller is for the {cfg.task.arm!r} arm")
    return build_problem(cfg)


def _rms_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """RMS over the instants of the Euclidean distance between two position sequences ``(..., K, nc)``."""
    return np.sqrt(np.mean(np.sum((a - b) ** 2, axis=-1), axis=-1))


@dataclass(frozen=True)
class Comparison:
    """Neural movements against the references, one entry per movement (arrays ``(N,)``).

    Attributes
    ----------
    amplitude_m
        ``|goal - start|``.
    cost, optimal_cost, closed_form_cost
        The networks' cost, the Riccati optimum's, and the continuous closed form's ``720 A^2 / D^5``.
    suboptimality
        ``cost / optimal_cost - 1``.
    rms_dev_closed_form_m, rms_dev_optimum_m
        RMS distance of the neural path from the closed form and from the optimum.
    optimum_rms_dev_closed_form_m
        The optimum's own distance to the closed form (discretisation and terminal penalty).
    peak_speed_m_s, peak_speed_closed_form_m_s, peak_speed_error
        Peak speeds and their relative error.
    final_error_m, final_speed_m_s
        Distance to the goal and speed at ``t = D``.
    """

    amplitude_m: np.ndarray
    cost: np.ndarray
    optimal_cost: np.ndarray
    closed_form_cost: np.ndarray
    suboptimality: np.ndarray
    rms_dev_closed_form_m: np.ndarray
    rms_dev_optimum_m: np.ndarray
    optimum_rms_dev_closed_form_m: np.ndarray
    peak_speed_m_s: np.ndarray
    peak_speed_closed_form_m_s: np.ndarray
    peak_speed_error: np.ndarray
    final_error_m: np.ndarray
    final_speed_m_s: np.ndarray


def compare(controller, problem: CartesianProblem, x0: np.ndarray) -> Comparison:
    """Neural finite-horizon movements from ``x0`` ``(N, n)`` against the closed form and the Riccati optimum.

    Positions are taken relative to the goal (``-e_p``), which leaves every
    deviation unchanged, so only ``x0 = (goal - start, 0, 0)`` is needed.

    Returns
    -------
    Comparison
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
    speed = np.linalg.norm(xs[..., nc : 2 * nc], axis=-1)
    cost, optimal = problem.rollout_cost(xs, us), lq.cost(x0)
    peak_ref = PEAK_SPEED_FACTOR * amp / duration
    return Comparison(
        amplitude_m=amp,
        cost=cost,
        optimal_cost=optimal,
        closed_form_cost=minimum_jerk_cost(amp, duration),
        suboptimality=cost / optimal - 1.0,
        rms_dev_closed_form_m=_rms_distance(p_nn, p_ref),
        rms_dev_optimum_m=_rms_distance(p_nn, p_opt),
        optimum_rms_dev_closed_form_m=_rms_distance(p_opt, p_ref),
        peak_speed_m_s=speed.max(axis=-1),
        peak_speed_closed_form_m_s=peak_ref,
        peak_speed_error=speed.max(axis=-1) / peak_ref - 1.0,
        final_error_m=np.linalg.norm(p_nn[:, -1], axis=-1),
        final_speed_m_s=speed[:, -1],
    )


def joint_trajectory(
    arm, p: np.ndarray, v: np.ndarray, dt: float, damping: float = 0.02
) -> tuple[np.ndarray, np.ndarray]:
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
        raise InputError(
            f"the start point ({', '.join(f'{c:g}' for c in p[0])}) is outside the arm's reachable workspace"
        )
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
        A :class:`rhnc.policy.runtime.Controller` trained on a minimum-jerk task.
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
    problem = check_minjerk_controller(controller)
    cfg = controller.config
    arm = arm_for(cfg) if arm is None else arm
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    for name, point in (("start", start), ("goal", goal)):
        if point.shape != (problem.nc,) or not np.all(np.isfinite(point)):
            raise InputError(f"{name} must be {problem.nc} finite coordinates, got {point.tolist()}")
        if not arm.ik(point).success:
            raise InputError(
                f"{name} point ({', '.join(f'{c:g}' for c in point)}) is outside the arm's reachable workspace"
            )
    if np.linalg.norm(goal - start) == 0.0:
        raise InputError("start and goal coincide: there is no movement to make")
    nc, dt, T = problem.nc, problem.dt, problem.horizon
    x0 = np.concatenate([goal - start, np.zeros((problem.order - 1) * nc)])
    xs, us = rollout(problem.step, controller.policy, x0, T)
    xo = lq_from_problem(problem).rollout(x0)[0]
    t = dt * np.arange(T + 1)
    ref = minimum_jerk(t, start, goal, T * dt)
    ee_p, ee_v, opt_p, opt_v = goal - xs[:, :nc], -xs[:, nc : 2 * nc], goal - xo[:, :nc], -xo[:, nc : 2 * nc]
    damping = cfg.plant.damping
    q, qd = joint_trajectory(arm, ee_p, ee_v, dt, damping)
    ref_q, ref_qd = joint_trajectory(arm, ref.p, ref.v, dt, damping)
    opt_q, opt_qd = joint_trajectory(arm, opt_p, opt_v, dt, damping)
    metrics: dict[str, Any] = {k: float(v[0]) for k, v in asdict(compare(controller, problem, x0)).items()}
    amp = metrics["amplitude_m"]
    metrics.update(
        {
            "rms_dev_closed_form_rel": metrics["rms_dev_closed_form_m"] / amp,
            "rms_dev_optimum_rel": metrics["rms_dev_optimum_m"] / amp,
            "joint_path_error_max_m": float(
                np.max(np.linalg.norm(np.array([arm.position(qk) for qk in q]) - ee_p, axis=1))
            ),
            "joint_speed_max_rad_s": float(np.abs(qd).max()),
            "duration_s": T * dt,
            "steps": T,
            "dt": dt,
            "discretisation": problem.discretisation,
            "start": start.tolist(),
            "goal": goal.tolist(),
        }
    )
    return Reach(
        t=t,
        start=start,
        goal=goal,
        ee_p=ee_p,
        ee_v=ee_v,
        u=us,
        ref_p=ref.p,
        ref_v=ref.v,
        opt_p=opt_p,
        opt_v=opt_v,
        q=q,
        qd=qd,
        ref_q=ref_q,
        ref_qd=ref_qd,
        opt_q=opt_q,
        opt_qd=opt_qd,
        metrics=metrics,
    )
