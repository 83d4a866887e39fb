"""The C step of URDF arms (rhnc.export.cstep.chain: the serial chain's kinematics written out in C) against NumPy.

The chain's forward kinematics and Jacobian against rhnc.arms.chain.SerialChain on random configurations (the
shipped URDF arms and a made-up chain with a prismatic joint and oblique axes); then the whole step in closed loop
over 10 s against rhnc.online.loop.Loop, with the harness of test_c_step.py: Cartesian controllers on the Panda,
UR5, SO-101 and iCub URDF arms, and joint-space ones on the Panda and the UR5.
"""

import subprocess

import numpy as np
import pytest

from conftest import ROOT, require_program
from rhnc.arms.chain import SerialChain
from rhnc.config import TaskConfig, load_config, with_overrides
from rhnc.config.task import config_from_dict, config_to_dict
from rhnc.export.c_harness import CFLAGS
from rhnc.export.c_trig import sincos_def
from rhnc.export.cstep import step_sources, step_supported
from rhnc.export.cstep.chain import chain_fk_source, chain_jacobian_source
from rhnc.factory import arm_for
from rhnc.online.loop import simulate
from rhnc.online.targets import target_trajectory
from rhnc.policy import runtime
from rhnc.policy.record import Trained
from rhnc.training.trainer import train
from test_c_step import FLOAT_TOL, random_joint_controller, run_c_step

URDF_TASKS = ["panda_track.toml", "ur5_track.toml", "so101_track.toml", "icub_urdf_track.toml"]

KINEMATICS_MAIN = r"""
#include <stdio.h>
#include <stdlib.h>
int main(int argc, char **argv)
{
    long n, k;
    double q[NJ], p[NC], p2[NC], J[NC][NJ], *all, *out;
    FILE *f;
    int j, r;
    if (argc != 4) return 2;
    n = atol(argv[1]);
    all = malloc((size_t)(n * NJ) * sizeof *all);
    out = malloc((size_t)(n * NC * (NJ + 1)) * sizeof *out);
    f = fopen(argv[2], "rb");
    if (!all || !out || !f || fread(all, sizeof *all, (size_t)(n * NJ), f) != (size_t)(n * NJ)) return 3;
    fclose(f);
    for (k = 0; k < n; ++k) {
        for (j = 0; j < NJ; ++j) q[j] = all[k * NJ + j];
        fk(q, p);
        jac(q, J, p2);
        for (r = 0; r < NC; ++r) if (p2[r] != p[r]) return 5; /* the Jacobian's walk gives the same position */
        for (r = 0; r < NC; ++r) {
            out[k * NC * (NJ + 1) + r] = p[r];
            for (j = 0; j < NJ; ++j) out[k * NC * (NJ + 1) + NC + r * NJ + j] = J[r][j];
        }
    }
    f = fopen(argv[3], "wb");
    if (!f || fwrite(out, sizeof *out, (size_t)(n * NC * (NJ + 1)), f) != (size_t)(n * NC * (NJ + 1))) return 4;
    fclose(f);
    return 0;
}
"""


def _c_kinematics(arm, q: np.ndarray, tmp_path) -> tuple[np.ndarray, np.ndarray]:
    """The generated ``fk`` and ``jac`` of ``arm``'s chain on the configurations ``q`` ``(n, NJ)``."""
    require_program("gcc", "gcc")
    nj = arm.chain.n_joints
    text = (
        f"#include <math.h>\n#define NJ {nj}\n#define NC 3\n"
        + sincos_def("k", "double")
        + "\n"
        + chain_fk_source(arm, "k", "double")
        + "\n"
        + chain_jacobian_source(arm, "k", "double")
        + "\n#define fk k_fk\n#define jac k_jac\n"
        + KINEMATICS_MAIN
    )
    (tmp_path / "kin.c").write_text(text)
    subprocess.run(
        ["gcc", *CFLAGS, "-o", str(tmp_path / "kin"), str(tmp_path / "kin.c"), "-lm"],
        check=True,
        capture_output=True,
        text=True,
    )
    (tmp_path / "q.bin").write_bytes(np.ascontiguousarray(q, np.float64).tobytes())
    subprocess.run([str(tmp_path / "kin"), str(len(q)), str(tmp_path / "q.bin"), str(tmp_path / "out.bin")], check=True)
    out = np.frombuffer((tmp_path / "out.bin").read_bytes(), np.float64).reshape(len(q), 3 * (nj + 1))
    return out[:, :3], out[:, 3:].reshape(len(q), 3, nj)


class _ChainArm:
    """A made-up arm around a chain: the kinematics test needs only ``chain``."""

    def __init__(self, chain):
        self.chain, self.nc, self.kind = chain, 3, "chain"


def _odd_chain() -> SerialChain:
    """Revolute joints about oblique and negative axes, a prismatic one, rotated origins, a joint beyond the tool."""
    rng = np.random.default_rng(5)
    origins = []
    for _ in range(4):
        a = rng.normal(size=3)
        K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
        T = np.eye(4)
        T[:3, :3] = np.linalg.qr(np.eye(3) + K)[0]
        T[:3, 3] = rng.normal(scale=0.2, size=3)
        origins.append(T)
    axes = np.array([[0.0, 0.0, -1.0], [1.0, 2.0, 2.0], [0.0, 1.0, 0.0], [0.6, 0.0, 0.8]])
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    tool = np.eye(4)
    tool[:3, 3] = [0.05, -0.02, 0.1]
    return SerialChain(
        origins=np.stack(origins),
        kinds=("revolute", "revolute", "prismatic", "revolute"),
        axes=axes,
        base=origins[1],
        tool=tool,
        n_q=5,
    )


@pytest.mark.parametrize("config", [*URDF_TASKS, "odd chain"])
def test_chain_kinematics_equal_the_serial_chain(config, tmp_path):
    """Position and Jacobian of the generated C equal SerialChain.position / jacob0 to 1e-14 on 200 random
    configurations over (and beyond) the joint limits."""
    arm = _ChainArm(_odd_chain()) if config == "odd chain" else arm_for(load_config(ROOT / "configs" / config))
    n = arm.chain.n_joints
    q = np.random.default_rng(0).uniform(-3.5, 3.5, (200, n))
    p, J = _c_kinematics(arm, q, tmp_path)
    np.testing.assert_allclose(p, np.asarray(arm.chain.position(q)), rtol=0, atol=1e-14)
    np.testing.assert_allclose(J, np.asarray(arm.chain.jacob0(q)), rtol=0, atol=1e-14)


@pytest.fixture(scope="module")
def tracking_trained():
    """A Cartesian network trained on a small budget for the Panda task: the Cartesian problem does not involve
    the arm (a 3-D point follows the commanded acceleration), so the same network runs every URDF task."""
    cfg = load_config(ROOT / "configs" / "panda_track.toml")
    return train(with_overrides(cfg, {"train.steps": 300, "train.eval_every": 100, "train.validation": 512}))


@pytest.mark.parametrize("config", URDF_TASKS)
def test_c_step_urdf_cartesian_closed_loop_equals_the_numpy_loop(config, tracking_trained, tmp_path):
    """A trained Cartesian controller on each URDF arm, in closed loop for 10 s with the C step's plant: joint
    trajectory and commands equal the NumPy loop's to 1e-12 (double) and within FLOAT_TOL (float: the commands
    within FLOAT_TOL U); the network
    tracks (RMS error under 3 cm), so the loop is not merely at rest."""
    cfg = load_config(ROOT / "configs" / config)
    tr = tracking_trained
    ctrl = runtime.Controller.from_trained(Trained(config=cfg, params=tr.params, scale=tr.scale, u_max=tr.u_max))
    arm = arm_for(cfg)
    assert step_supported(arm)
    _, target = target_trajectory(cfg, arm, duration=10.0, seed=11)
    run = simulate(ctrl, arm, cfg, target, seed=11)
    assert np.sqrt(np.mean(np.sum((run.target - run.ee) ** 2, axis=1))) < 0.03
    q, qd, u, _, _ = run_c_step(ctrl, arm, run.target_measured.copy(), tmp_path)
    print(config, "largest differences: q", np.abs(q - run.q).max(), "u", np.abs(u - run.u).max())
    np.testing.assert_allclose(q, run.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(qd, run.qd, rtol=0, atol=1e-12)
    np.testing.assert_allclose(u, run.u, rtol=0, atol=1e-12)
    q, _, u, _, _ = run_c_step(ctrl, arm, run.target_measured.copy(), tmp_path, precision="float")
    print(config, "float: largest differences: q", np.abs(q - run.q).max(), "u", np.abs(u - run.u).max())
    assert np.max(np.abs(q - run.q)) < FLOAT_TOL
    # the network's command [m/s^2] relative to its bound (float's network alone is within 1e-5 U)
    assert np.max(np.abs(u - run.u)) < FLOAT_TOL * float(np.max(ctrl.u_max))


def urdf_joint_config(track_config: str) -> TaskConfig:
    """A joint-space task for a URDF arm: configs/icub_joint.toml's problem with the ``[arm]`` of ``track_config``."""
    data = config_to_dict(load_config(ROOT / "configs" / "icub_joint.toml"))
    arm = config_to_dict(load_config(ROOT / "configs" / track_config))["arm"]
    data["task"].update(arm="urdf", name=track_config.replace("_track.toml", "_joint"))
    data["task"].pop("end_effector", None)
    data["arm"] = arm
    return config_from_dict(data)


@pytest.mark.parametrize("config", ["panda_joint.toml", "ur5_track.toml"])
@pytest.mark.parametrize("saturated", [False, True], ids=["free", "saturated"])
def test_c_step_urdf_joint_space_equals_the_numpy_loop(config, saturated, tmp_path):
    """A joint-space controller (random networks) on a URDF arm (the shipped Panda task; the UR5 with the iCub's
    joint problem): every command and the joint trajectory equal the
    NumPy loop's to 1e-12 over 10 s; saturated (the guard at work on most steps) on the NumPy run's joint states,
    as in test_c_step.py."""
    gain, u_max = (4.0, (2.5, 3.0)) if saturated else (1.0, (1.0, 2.0))
    joint = config if config.endswith("_joint.toml") else urdf_joint_config(config)  # shipped, or made here
    # the shipped Panda task as it is (a residual on the damped-least-squares law); the UR5 task made here with
    # plain networks, so that a saturated one drives the arm into the guard (the law stays inside its bounds)
    plain = {} if config.endswith("_joint.toml") else {"policy.residual": "none", "policy.deploy_gate": 0.0}
    ctrl = random_joint_controller(joint, plain, [32, 32], gain, u_max=u_max)
    cfg = ctrl.config
    arm = arm_for(cfg)
    _, target = target_trajectory(cfg, arm, duration=10.0, seed=11)
    run = simulate(ctrl, arm, cfg, target, seed=11)
    q, qd, u, rc, guards = run_c_step(
        ctrl, arm, run.target_measured.copy(), tmp_path, replay=(run.q, run.qd) if saturated else None
    )
    print(config, saturated, "largest differences: q", np.abs(q - run.q).max(), "u", np.abs(u[:-1] - run.u[:-1]).max())
    np.testing.assert_allclose(q, run.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(qd, run.qd, rtol=0, atol=1e-12)
    np.testing.assert_allclose(u[:-1], run.u[:-1], rtol=0, atol=1e-12)
    assert guards - (rc[-1] & 2) // 2 == run.guard_activations
    if saturated:  # the guard's solve was exercised (less on the UR5, whose joints turn +-2 pi)
        assert run.guard_activations > 20


def test_c_step_sources_name_the_chain(tmp_path):
    """The Panda's step is generated from its chain (no DH table), with the estimate as the projection."""
    cfg = load_config(ROOT / "configs" / "panda_track.toml")
    ctrl = random_joint_controller("panda_track.toml", {}, 8, 1.0, u_max=(3.0, 3.0))
    text = step_sources(ctrl, arm_for(cfg), name="ctl")["ctl_step.c"]
    assert "SerialChain.position" in text and "_DH[" not in text
