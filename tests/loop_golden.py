"""Golden traces of the closed loop: fixed controllers (no training) on the shipped tasks, with faults.

``tests/data/loop_golden.npz`` holds the traces :func:`run_case` gives for every case of :data:`CASES`. They
were recorded on the loop as it was before the Cartesian and joint-space loops were made one (commit
04a694f, ``Loop`` and ``JointLoop``); ``tests/test_loop.py`` holds the loop to them. Regenerate them only
for an intended change of the loop's behaviour, and say so in the commit::

    PYTHONPATH=src python tests/loop_golden.py
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rhnc.baselines.lq import lq_from_problem
from rhnc.config import load_config, with_overrides
from rhnc.factory import arm_for
from rhnc.online.loop import simulate
from rhnc.online.targets import target_trajectory
from rhnc.problems.factory import problem_for

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "data" / "loop_golden.npz"
FIELDS = ("t", "target", "target_measured", "target_estimate", "ee", "q", "qd", "u")
_CV = {"dynamics.predictor": "constant_velocity", "estimator.kind": "kalman", "estimator.accel_std": 3.0}
# name: (task file, overrides); every predictor, both discretisations, a redundant arm with cable constraints,
# delays modelled and not, dropouts, jitter, gain error, the joint-limit guard at work
CASES = {
    "planar_track": ("planar_track.toml", {}),
    "planar_track_faults": (
        "planar_track.toml",
        {
            "faults.dropout": 0.2,
            "faults.jitter": 0.1,
            "faults.gain_error": 0.1,
            "plant.delay_steps": 1,
            "dynamics.delay_steps": 2,
        },
    ),  # fmt: skip
    "planar_cv_euler": ("planar_track.toml", {**_CV, "dynamics.discretisation": "euler"}),
    "planar_hold": ("planar_track.toml", {**_CV, "dynamics.predictor": "hold"}),
    "icub_track": ("icub_track.toml", {"plant.guard_steps": 1}),
    "planar_joint": ("planar_joint.toml", {}),
    "planar_joint_tau0": ("planar_joint.toml", {"plant.servo_tau": 0.0, "faults.dropout": 0.1, "plant.delay_steps": 1}),
    "icub_joint": ("icub_joint.toml", {"faults.jitter": 0.1}),
}


class Riccati:
    """``u = clip(-K_0 x)``: the first Riccati gain of a Cartesian problem."""

    def __init__(self, problem):
        self.K, self.u_max = lq_from_problem(problem).K[0], problem.u_max

    def control(self, x):
        return np.clip(-self.K @ x, -self.u_max, self.u_max)


class FastPinv:
    """Three times the pseudo-inverse law of a joint-space problem: fast enough for the guard to act."""

    def __init__(self, problem):
        self.problem = problem

    def control(self, x):
        return 3.0 * self.problem.pinv_command(x, 10.0)


def run_case(name: str) -> dict[str, np.ndarray]:
    """The traces of one case, 3 s of tracking: ``FIELDS``, ``u_cartesian`` (joint tasks), counts."""
    path, overrides = CASES[name]
    cfg = with_overrides(load_config(ROOT / "configs" / path), {"track.duration": 3.0, **overrides})
    arm = arm_for(cfg)
    problem = problem_for(cfg, arm)
    controller = FastPinv(problem) if cfg.task.space == "joint" else Riccati(problem)
    run = simulate(controller, arm, cfg, target_trajectory(cfg, arm)[1])
    out = {f: getattr(run, f) for f in FIELDS}
    if run.u_cartesian is not None:
        out["u_cartesian"] = run.u_cartesian
    out["violations"] = np.array(run.joint_limit_violations)
    out["guard"] = np.array(-1 if run.guard_activations is None else run.guard_activations)
    return out


if __name__ == "__main__":
    GOLDEN.parent.mkdir(exist_ok=True)
    np.savez_compressed(GOLDEN, **{f"{n}/{k}": v for n in CASES for k, v in run_case(n).items()})
    print(f"wrote {GOLDEN}")
