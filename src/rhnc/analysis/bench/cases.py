"""The joint-space benchmark's test cases beyond the generated motions: a circle, a start near a singular
configuration, a target beyond reach; every controller runs each on the kinematic plant."""

from __future__ import annotations

import numpy as np

from rhnc.analysis.bench.loops import run_any
from rhnc.analysis.bench.metrics import loop_metrics
from rhnc.analysis.bench.suboptimality import Log
from rhnc.arms.reach import feasible_draw
from rhnc.online.targets import circle_target

__all__ = ["hard_cases", "run_cases"]


def hard_cases(arm, duration: float, dt: float, seed: int = 0) -> dict:
    """Targets (and start configurations) of the hard cases: near a singular configuration, beyond reach.

    - ``near_singular``: the start is the feasible configuration (of 4000 drawn) with the smallest Jacobian
      singular value; the target circles (2 cm, 0.25 Hz) about its end effector;
    - ``beyond_reach``: the target moves at 0.1 m/s from the workspace centre straight away from the base to
      0.1 m beyond the farthest end effector of the drawn configurations in that direction, stays there a
      second and comes back.
    """
    rng = np.random.default_rng(seed)
    q = feasible_draw(arm, rng, 4000)
    smin = np.array([np.linalg.svd(arm.jacob0(qi), compute_uv=False)[-1] for qi in q])
    q_sing = q[int(np.argmin(smin))]
    t = dt * np.arange(int(round(duration / dt)) + 1)
    c, s = np.cos(2 * np.pi * 0.25 * t), np.sin(2 * np.pi * 0.25 * t)
    plane = np.stack([c - 1, s], 1) if arm.nc == 2 else np.stack([0 * c, c - 1, s], 1)
    center = np.asarray(arm.workspace_center, float)
    d = center / np.linalg.norm(center)  # away from the base
    far = float(np.max((arm.position(q) - center) @ d)) + 0.1  # the farthest end effector along d, and beyond
    s_path = np.minimum(0.1 * t, far)
    back = t > far / 0.1 + 1.0
    s_path = np.where(back, np.maximum(far - 0.1 * (t - far / 0.1 - 1.0), 0.0), s_path)
    return {
        "near_singular": {
            "target": arm.position(q_sing) + 0.02 * plane,
            "q0": q_sing,
            "smallest_singular_value": float(smin.min()),
        },
        "beyond_reach": {"target": center + s_path[:, None] * d, "q0": None, "beyond_m": 0.1},
    }


def run_cases(controllers: dict, problem, cfgs: dict, duration: float, *, log: Log = print) -> dict:
    """Every controller (name -> controller; ``"cartesian"`` runs through resolved rate, ``cfgs`` as for
    :func:`~rhnc.analysis.bench.loops.run_any`) on the circle and the hard cases, kinematic plant, seed 0.

    Returns
    -------
    dict
        Per case its facts (``smallest_singular_value``, ``beyond_m``) and per controller the metrics of
        :func:`~rhnc.analysis.bench.metrics.loop_metrics`; beyond reach also the RMS distance to the nearest
        reachable point.
    """
    arm, dt = problem.arm, problem.dt
    specs = {
        "circle": {"target": circle_target(arm, duration, dt), "q0": None},
        **hard_cases(arm, duration, dt),
    }
    cases: dict = {}
    nearest: dict = {}  # the nearest reachable points of a true target (every controller's run has the same one)
    for case, spec in specs.items():
        cases[case] = {k: v for k, v in spec.items() if k not in ("target", "q0")}
        for name, ctrl in controllers.items():
            if hasattr(ctrl, "reset"):
                ctrl.reset()
            run, commands = run_any(name, ctrl, cfgs, arm, spec["target"], plant="kinematic", seed=0, q0=spec["q0"])
            m = loop_metrics(run, commands, problem)
            if case == "beyond_reach":
                key = run.target.tobytes()
                if key not in nearest:  # an IK per point (minutes a run on a 7-joint arm): once per target
                    nearest[key] = np.array([arm.project_reachable(p) for p in run.target])
                reach = nearest[key]
                m["rms_error_to_reachable_m"] = float(np.sqrt(np.mean(np.sum((reach - run.ee) ** 2, axis=1))))
            cases[case][name] = m
        log(
            f"  {case:14s} RMS after 1 s [mm]: "
            + "  ".join(
                f"{n} {1e3 * v['rms_error_after_1s_m']:.2f}" for n, v in cases[case].items() if isinstance(v, dict)
            )
        )
    return cases
