"""The benchmark's figures of merit: quantiles, suboptimality summaries, accumulated closed-loop costs.

Tracking figures (RMS and maximum error, violations, guard activations) come from
:func:`rhnc.online.metrics.tracking_metrics`; this module adds what only the comparison needs.
"""

from __future__ import annotations

import numpy as np

from rhnc.online.metrics import ClosedLoop, tracking_metrics

__all__ = [
    "quantiles",
    "suboptimality_summary",
    "by_decile",
    "closed_loop_cost",
    "joint_closed_loop_cost",
    "loop_metrics",
    "pooled",
]


def quantiles(v: np.ndarray, prefix: str = "", top: str = "max") -> dict:
    """Median, p95, p99 and maximum of ``v`` (keys ``prefix`` + name; the maximum named ``top``)."""
    return {
        f"{prefix}median": float(np.median(v)),
        f"{prefix}p95": float(np.percentile(v, 95)),
        f"{prefix}p99": float(np.percentile(v, 99)),
        f"{prefix}{top}": float(np.max(v)),
    }


def suboptimality_summary(j_nn: np.ndarray, j_opt: np.ndarray, success: np.ndarray, floor: float = 0.0) -> dict:
    """The distribution of the per-sample excess ``(J_nn - J_opt) / max(J_opt, floor)`` and ``E[J_nn] / E[J_opt] - 1``."""
    s = (j_nn - j_opt) / np.maximum(j_opt, floor)
    return {
        "samples": int(len(j_nn)),
        **quantiles(s, top="worst"),
        "min": float(s.min()),
        "mean_ratio": float(np.mean(j_nn) / np.mean(j_opt) - 1.0),
        "optimum_failures": int(np.sum(~success)),
        "j_nn_mean": float(np.mean(j_nn)),
        "j_opt_mean": float(np.mean(j_opt)),
        "per_sample": s.tolist(),
    }


def by_decile(j_opt: np.ndarray, j_nn: np.ndarray) -> list[dict]:
    """The suboptimality per decile of ``J_opt``: where the large ratios live, and what they weigh."""
    edges = np.quantile(j_opt, np.linspace(0, 1, 11))
    rows = []
    for i in range(10):
        sel = (j_opt >= edges[i]) & ((j_opt <= edges[i + 1]) if i == 9 else (j_opt < edges[i + 1]))
        if not sel.any():
            continue
        s = j_nn[sel] / j_opt[sel] - 1.0
        rows.append(
            {
                "j_opt_min": float(edges[i]),
                "j_opt_max": float(edges[i + 1]),
                "samples": int(sel.sum()),
                "median": float(np.median(s)),
                "p95": float(np.percentile(s, 95)),
                "worst": float(s.max()),
                "mean_excess": float(np.mean(j_nn[sel] - j_opt[sel])),
                "mean_ratio": float(np.mean(j_nn[sel]) / np.mean(j_opt[sel]) - 1.0),
            }
        )
    return rows


def closed_loop_cost(run: ClosedLoop, problem, arm) -> float:
    """Accumulated cost of a Cartesian closed-loop run on its true error states.

    ``J_cl = sum_{k<K} c(u_k) + ||x_{k+1}||^2_Q`` with ``x_k = (p_target - p_ee, v_target - v_ee)`` (target
    velocity by central differences of the true positions, ``v_ee = J(q) qdot``), the task's ``c`` and the
    position and velocity entries of its stage weight ``Q``.
    """
    v_target = np.gradient(run.target, run.dt, axis=0)
    v_ee = np.einsum("kij,kj->ki", np.stack([arm.jacob0(q) for q in run.q]), run.qd)
    x = np.concatenate([run.target - run.ee, v_target - v_ee], axis=1)
    q = problem.q[: problem.layout.slice("e_v").stop]  # position and velocity weights (a_T, w weigh nothing)
    return float(np.sum(problem.control_cost(run.u[:-1])) + np.sum(x[1:] ** 2 * q))


def joint_closed_loop_cost(
    problem, q: np.ndarray, qd: np.ndarray, target: np.ndarray, commands: np.ndarray, dt: float
) -> float:
    """Accumulated stage cost of a run, ``sum_k l(x_{k+1}, u_k)``, on its true states (a joint problem's cost).

    ``q``, ``qd`` ``(K+1, nq)`` the measured joints, ``target`` ``(K+1, nc)`` the true target (its velocity
    by central differences), ``commands`` ``(K, nq)`` the joint velocity commands sent. The same for every
    controller, whatever its own model or state.
    """
    q, qd, target = (np.asarray(a, float) for a in (q, qd, target))
    w = np.gradient(target, dt, axis=0)
    e = target - problem.arm.position(q)
    x = problem.state(q, qd, e, w)
    return float(np.sum(problem.stage_cost(x[1:], np.asarray(commands, float))))


def loop_metrics(run: ClosedLoop, commands: np.ndarray, problem) -> dict:
    """A joint-space comparison's figures of a run: its tracking metrics, the effort and cost of the joint
    ``commands`` ``(K, nq)`` it sent, the peak joint speed and the controller time's quantiles."""
    m = tracking_metrics(run)
    return {
        "rms_error_m": m["rms_error_m"],
        "rms_error_after_1s_m": m["rms_error_after_1s_m"],
        "max_error_m": m["max_error_m"],
        "jump_settle_error_m": m.get("jump_settle_error_m"),  # None: the target never jumps
        "effort": float(run.dt * np.sum(commands**2)),  # joint commands: the same measure for every controller
        "peak_joint_speed": float(np.abs(run.qd).max()),
        "cost": joint_closed_loop_cost(problem, run.q, run.qd, run.target, commands, run.dt),
        "joint_limit_violations": m["joint_limit_violations"],
        "guard_activations": m.get("guard_activations"),
        **quantiles(1e6 * run.step_time_s, "step_time_us_"),
    }


def pooled(rows: list[dict]) -> dict:
    """The runs of one controller pooled: mean errors and effort, summed cost and counts, worst error and speed."""

    def agg(key, fn):
        vals = [r[key] for r in rows if r.get(key) is not None]
        return float(fn(vals)) if vals else None

    return {
        "rms_error_m": agg("rms_error_m", np.mean),
        "rms_error_after_1s_m": agg("rms_error_after_1s_m", np.mean),
        "max_error_m": agg("max_error_m", np.max),
        "jump_settle_error_m": agg("jump_settle_error_m", np.max),
        "effort": agg("effort", np.mean),
        "cost_total": agg("cost", np.sum),
        "joint_limit_violations": int(sum(r["joint_limit_violations"] for r in rows)),
        "guard_activations": agg("guard_activations", np.sum),
        "peak_joint_speed": agg("peak_joint_speed", np.max),
        "solver_failures": int(sum(r["solver_failures"] for r in rows)),
    }
