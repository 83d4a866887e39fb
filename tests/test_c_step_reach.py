"""The C step's projection onto the reachable set beyond the workspace ball (the iCub), against the NumPy loop's.

Inside the workspace ball both use the estimate as it is. Beyond it rhnc.arms.reach.nearest_reachable runs a
numerical inverse-kinematics search (from its last solution and the three nearest of 8000 stored
configurations) and returns the estimate itself whenever the search reaches it; the C step uses the estimate
there too, without searching. So the two agree on every reachable target, in the ball or not (the closed loop
below, whose targets leave the ball on most steps, equals the NumPy loop to 1e-12), and differ on an unreachable
one: there the NumPy loop aims at the point its local search found, the C step at the estimate itself.
"""

import subprocess

import numpy as np

from conftest import require_program
from rhnc.arms.resolved_rate import JointConstraints
from rhnc.export.c_harness import CFLAGS
from rhnc.export.cstep import export_c_step
from rhnc.factory import arm_for
from rhnc.online.loop import simulate
from test_c_step import random_joint_controller, run_c_step

PROJECT_MAIN = r"""
#include <stdio.h>
#include "ctl_step.c"
int main(void)
{
    double p[NC], out[NC];
    int i;
    while (scanf("%lf %lf %lf", &p[0], &p[1], &p[2]) == 3) {
        ctl_project(p, out);
        for (i = 0; i < NC; ++i) printf("%.17g%s", out[i], i + 1 < NC ? " " : "\n");
    }
    return 0;
}
"""


def _reachable_path(arm, steps: int = 501, dt: float = 0.02) -> np.ndarray:
    """End-effector positions along a smooth joint motion inside the limits (so every one is reachable), which
    takes the hand well out of the workspace ball."""
    t = dt * np.arange(steps)
    mid, half = 0.5 * (arm.q_min + arm.q_max), 0.5 * (arm.q_max - arm.q_min)
    phase = np.arange(arm.n_joints)
    q = mid + 0.4 * half * np.sin(0.6 * t[:, None] + phase)
    q = np.clip(q, arm.q_min + 0.1, arm.q_max - 0.1)
    return np.asarray(arm.position(q))[:, : arm.nc]


def test_c_step_equals_the_numpy_loop_on_reachable_targets_beyond_the_ball(tmp_path):
    """An iCub joint-space closed loop of 10 s on a reachable path mostly outside the workspace ball (where the
    NumPy loop searches): joint trajectory and commands equal to 1e-12."""
    ctrl = random_joint_controller("icub_joint.toml", {}, [32, 32], 1.0)
    cfg = ctrl.config
    arm = arm_for(cfg)
    target = _reachable_path(arm)
    outside = np.linalg.norm(target - arm.workspace_center, axis=1) > arm.workspace_radius
    assert outside.mean() > 0.8
    run = simulate(ctrl, arm, cfg, target, seed=11)
    q, qd, u, _, _ = run_c_step(ctrl, arm, run.target_measured.copy(), tmp_path)
    print("beyond the ball: largest differences: q", np.abs(q - run.q).max(), "u", np.abs(u[:-1] - run.u[:-1]).max())
    np.testing.assert_allclose(q, run.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(u[:-1], run.u[:-1], rtol=0, atol=1e-12)


def test_c_step_projection_beyond_reach_is_the_estimate(tmp_path):
    """The C projection of points beyond the ball: reachable ones (forward kinematics of configurations within
    the joint limits and the cable constraints) come back as they are, as the NumPy search returns them;
    unreachable ones (1 m from the shoulder) too, where the NumPy search returns a reachable point at least
    0.5 m nearer (the hand stays within about 0.45 m of the shoulder). (A configuration within the joint limits
    but breaking a cable constraint can put the hand where the constrained arm cannot reach: there the NumPy
    search returns a point up to 9 cm away.)"""
    require_program("gcc", "gcc")
    ctrl = random_joint_controller("icub_joint.toml", {}, [8], 1.0)
    arm = arm_for(ctrl.config)
    export_c_step(ctrl, tmp_path, name="ctl", arm=arm)
    (tmp_path / "project.c").write_text(PROJECT_MAIN)
    exe = tmp_path / "project"
    subprocess.run(
        ["gcc", *CFLAGS, "-Wno-unused-function", f"-I{tmp_path}", "-o", str(exe), str(tmp_path / "project.c"),
         str(tmp_path / "ctl.c"), "-lm"],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    rng = np.random.default_rng(3)
    q = rng.uniform(arm.q_min + 0.2, arm.q_max - 0.2, (40, arm.n_joints))
    q = q[JointConstraints.of_arm(arm).contains(q)]  # the shoulder's cable constraints too: reachable
    reachable = np.asarray(arm.position(q))[:, : arm.nc]
    reachable = reachable[np.linalg.norm(reachable - arm.workspace_center, axis=1) > arm.workspace_radius]
    shoulder = np.asarray(arm.link_points(arm.q_home))[1]
    away = rng.normal(size=(3, 3))
    unreachable = shoulder + away / np.linalg.norm(away, axis=1, keepdims=True)
    points = np.vstack([reachable, unreachable])
    out = subprocess.run(
        [str(exe)], input="\n".join(" ".join(repr(float(v)) for v in p) for p in points) + "\n",
        check=True, capture_output=True, text=True,
    ).stdout  # fmt: skip
    c_proj = np.array([[float(v) for v in line.split()] for line in out.splitlines()])
    np.testing.assert_array_equal(c_proj, points)
    for p in reachable:
        np.testing.assert_array_equal(arm.project_reachable(p), p)  # the search reached it: the same goal
    for p in unreachable:
        assert np.linalg.norm(arm.project_reachable(p) - p) > 0.5  # the NumPy goal is on the reachable set
