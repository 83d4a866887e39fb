"""The generated C step (rhnc.export.cstep) against the NumPy loop rhnc.online.loop.Loop over 10 s closed loops.

A harness written here drives the C step with its own kinematic plant (the servo model of
rhnc.plants.kinematic.KinematicPlant, written out in C) on the measurements the NumPy run saw; the joint trajectory and
every command sent must equal the NumPy loop's to 1e-12 in double, and stay within FLOAT_TOL in float.
"""

import shutil
import subprocess

import jax
import numpy as np
import pytest

from conftest import ROOT, require_program
from rhnc.config import TaskConfig, load_config, with_overrides
from rhnc.errors import InputError
from rhnc.export.c_harness import CFLAGS
from rhnc.export.cstep import export_c_step
from rhnc.factory import arm_for
from rhnc.online.loop import make_loop, simulate
from rhnc.online.targets import target_trajectory
from rhnc.policy import runtime
from rhnc.policy.files import expected_shapes
from rhnc.policy.network import init_params
from rhnc.policy.record import Trained

# [rad/s] and [rad]: the float step's largest difference from the NumPy loop over 10 s (measured: q 6e-7 rad,
# u 7e-5 rad/s on the iCub, whose shipped controller is a residual on the damped-least-squares law: the law's
# solve amplifies float rounding by the Jacobian's conditioning; 3e-8 on the planar arm)
FLOAT_TOL = 1e-4
STRICT = list(CFLAGS) + ["-pedantic", "-Wconversion", "-Wdouble-promotion", "-Wshadow", "-Wstrict-prototypes"]

HARNESS = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include "ctl_step.h"

/* rhnc.plants.kinematic.KinematicPlant: velocity servos, first-order lag TAU after DELAY whole steps, hard stops */
static const double QMIN[CTL_NJ] = QMIN_INIT, QMAX[CTL_NJ] = QMAX_INIT, Q0[CTL_NJ] = Q0_INIT;

int main(int argc, char **argv)
{
    long K, k;
    int j, d;
    double q[CTL_NJ], qd[CTL_NJ], queue[DELAY + 1][CTL_NJ], *meas, *rec, *replay = 0;
    TYPE tq[CTL_NJ], tqd[CTL_NJ], tm[CTL_NC], u[CTL_NJ];
    ctl_step_state st, other;
    FILE *in, *out;
    const double a = TAU > 0 ? 1.0 - exp(-DT / TAU) : 1.0;
    if (argc != 4 && argc != 5) return 2;
    K = atol(argv[1]);
    meas = malloc((size_t)(K * CTL_NC) * sizeof *meas);
    rec = malloc((size_t)(K * (3 * CTL_NJ + 1 + CTL_NC)) * sizeof *rec);
    in = fopen(argv[2], "rb");
    if (!meas || !rec || !in || fread(meas, sizeof *meas, (size_t)(K * CTL_NC), in) != (size_t)(K * CTL_NC)) return 3;
    fclose(in);
    if (argc == 5) { /* replay: the joint states of a NumPy run instead of this plant's */
        replay = malloc((size_t)(K * 2 * CTL_NJ) * sizeof *replay);
        in = fopen(argv[4], "rb");
        if (!replay || !in || fread(replay, sizeof *replay, (size_t)(K * 2 * CTL_NJ), in) != (size_t)(K * 2 * CTL_NJ)) return 4;
        fclose(in);
    }
    ctl_step_init(&st);
    ctl_step_init(&other);
    for (j = 0; j < CTL_NJ; ++j) {
        q[j] = Q0[j];
        qd[j] = 0.0;
        for (d = 0; d <= DELAY; ++d) queue[d][j] = 0.0;
    }
    for (k = 0; k < K; ++k) {
        int rc, lost = 0;
        if (replay) {
            for (j = 0; j < CTL_NJ; ++j) {
                q[j] = replay[k * 2 * CTL_NJ + j];
                qd[j] = replay[k * 2 * CTL_NJ + CTL_NJ + j];
            }
        }
        for (j = 0; j < CTL_NJ; ++j) {
            tq[j] = (TYPE)q[j];
            tqd[j] = (TYPE)qd[j];
            rec[k * (3 * CTL_NJ + 1 + CTL_NC) + j] = q[j];
            rec[k * (3 * CTL_NJ + 1 + CTL_NC) + CTL_NJ + j] = qd[j];
        }
        for (j = 0; j < CTL_NC; ++j) {
            tm[j] = (TYPE)meas[k * CTL_NC + j];
            lost |= isnan(meas[k * CTL_NC + j]);
        }
        /* a second state stepped in between: the step keeps nothing outside its state */
        ctl_step(&other, tm, tq, tqd, u);
        rc = ctl_step(&st, lost ? NULL : tm, tq, tqd, u);
        for (j = 0; j < CTL_NJ; ++j) rec[k * (3 * CTL_NJ + 1 + CTL_NC) + 2 * CTL_NJ + j] = (double)u[j];
        rec[k * (3 * CTL_NJ + 1 + CTL_NC) + 3 * CTL_NJ] = rc;
        for (j = 0; j < CTL_NC; ++j) rec[k * (3 * CTL_NJ + 1 + CTL_NC) + 3 * CTL_NJ + 1 + j] = CARTESIAN_U;
        /* the plant: the command joins the delay queue, the oldest acts for one period */
        for (j = 0; j < CTL_NJ; ++j) queue[DELAY][j] = (double)u[j];
        for (j = 0; j < CTL_NJ; ++j) {
            const double c = queue[0][j];
            double qn = q[j] + DT * c + (qd[j] - c) * TAU * a;
            qd[j] = qd[j] + a * (c - qd[j]);
            if (qn < QMIN[j] - 1e-9 || qn > QMAX[j] + 1e-9) {
                qn = qn < QMIN[j] ? QMIN[j] : QMAX[j];
                qd[j] = 0.0;
            }
            q[j] = qn;
        }
        for (d = 0; d < DELAY; ++d) for (j = 0; j < CTL_NJ; ++j) queue[d][j] = queue[d + 1][j];
    }
    out = fopen(argv[3], "wb");
    if (!out || fwrite(rec, sizeof *rec, (size_t)(K * (3 * CTL_NJ + 1 + CTL_NC)), out) != (size_t)(K * (3 * CTL_NJ + 1 + CTL_NC))) return 5;
    fclose(out);
    printf("%ld\n", GUARDS);
    free(meas);
    free(rec);
    return 0;
}
"""


def _c_array(values) -> str:
    return "{" + ", ".join(repr(float(v)) for v in values) + "}"


def random_joint_controller(
    config: str | TaskConfig, overrides: dict, hidden, gain: float, seed: int = 2, u_max=(1.0, 2.0)
):
    """A controller with random stage networks for ``config`` (a file of configs/, or a config): the step only
    evaluates them; a large ``gain`` saturates the commands (and bounds ``u_max`` above
    ``plant.joint_speed_max`` = 2 rad/s exceed the speed limit), so the arm runs into its limits and the guard
    works."""
    base = config if isinstance(config, TaskConfig) else load_config(ROOT / "configs" / config)
    cfg = with_overrides(base, {"policy.hidden": hidden, **overrides})  # as shipped: icub_joint's residual too
    shapes = expected_shapes(cfg)
    T, n_in = shapes["scale"]
    m = shapes["u_max"][0]
    params = {
        k: gain * np.asarray(v)
        for k, v in init_params(jax.random.PRNGKey(seed), T, n_in, m, cfg.policy.hidden, "float64").items()
    }
    scale = np.random.default_rng(seed).uniform(0.5, 4.0, (T, n_in))
    return runtime.Controller.from_trained(
        Trained(config=cfg, params=params, scale=scale, u_max=np.linspace(*u_max, m))
    )


def run_c_step(ctrl, arm, meas, tmp_path, precision="double", flags=CFLAGS, q0=None, replay=None):
    """The C step in closed loop with its plant on the measurements ``meas`` ``(K, nc)`` (NaN rows: lost), or
    on the joint states ``replay = (q, qd)`` of a NumPy run: joint angles, velocities and commands per row, the
    return codes, and the guard count."""
    require_program("gcc", "gcc")
    cfg = ctrl.config
    src = tmp_path / f"gen_{precision}"
    export_c_step(ctrl, src, name="ctl", precision=precision, arm=arm)
    q0 = arm.q_home if q0 is None else q0
    text = (
        HARNESS.replace("QMIN_INIT", _c_array(arm.q_min))
        .replace("QMAX_INIT", _c_array(arm.q_max))
        .replace("Q0_INIT", _c_array(q0))
        .replace("DELAY", str(cfg.plant.delay_steps))
        .replace("TAU", repr(float(cfg.plant.servo_tau)))
        .replace("DT", repr(float(cfg.dynamics.dt)))
        .replace("TYPE", precision)
        .replace("GUARDS", "st.guard_activations" if cfg.task.space == "joint" else "0L")
        .replace("CARTESIAN_U", "(double)st.u[j]" if cfg.task.space != "joint" else "0.0")
    )
    (src / "harness.c").write_text(text)
    exe = src / "harness"
    subprocess.run(
        [
            "gcc",
            *flags,
            f"-I{src}",
            "-o",
            str(exe),
            str(src / "harness.c"),
            str(src / "ctl_step.c"),
            str(src / "ctl.c"),
            "-lm",
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    (src / "meas.bin").write_bytes(np.ascontiguousarray(meas, np.float64).tobytes())
    args = [str(exe), str(len(meas)), str(src / "meas.bin"), str(src / "out.bin")]
    if replay is not None:
        (src / "replay.bin").write_bytes(np.ascontiguousarray(np.hstack(replay), np.float64).tobytes())
        args.append(str(src / "replay.bin"))
    res = subprocess.run(args, check=True, capture_output=True, text=True)
    nj = arm.n_joints
    nc = arm.nc
    rec = np.frombuffer((src / "out.bin").read_bytes(), np.float64).reshape(len(meas), 3 * nj + 1 + nc)
    if cfg.task.space != "joint":  # the command is the network's Cartesian one; the joint command drives the plant
        return rec[:, :nj], rec[:, nj : 2 * nj], rec[:, 3 * nj + 1 :], rec[:, 3 * nj].astype(int), int(res.stdout)
    return rec[:, :nj], rec[:, nj : 2 * nj], rec[:, 2 * nj : 3 * nj], rec[:, 3 * nj].astype(int), int(res.stdout)


CASES = {
    # config, overrides, hidden, gain, u_max range
    "planar-kalman": ("planar_joint.toml", {}, [16, 16], 1.0, (1.0, 2.0)),
    "planar-alpha_beta-hold": (
        "planar_joint.toml",
        {"estimator.kind": "alpha_beta", "dynamics.predictor": "hold"},
        [16, 16],
        1.0,
        (1.0, 2.0),
    ),
    "planar-kalman_ca-delay-jumps": (
        "planar_joint.toml",
        {"estimator.kind": "kalman_ca", "plant.delay_steps": 2, "track.target": "jumps"},
        [16],
        1.0,
        (1.0, 2.0),
    ),
    "planar-saturated": ("planar_joint.toml", {"track.target": "jumps"}, [16, 16], 20.0, (2.5, 3.0)),
    "icub-kalman": ("icub_joint.toml", {}, [32, 32], 1.0, (1.0, 2.0)),
    "icub-saturated-ca": ("icub_joint.toml", {"estimator.kind": "kalman_ca"}, [32, 32], 4.0, (2.5, 3.0)),
    "panda-kalman": ("panda_joint.toml", {}, [32, 32], 1.0, (1.0, 2.0)),  # a URDF arm's serial chain in the law
}
# With the guard at work on nearly every step (the saturated cases: a random network pinning the arm at its
# limits) the planar closed loop still equals the NumPy loop to 1e-12, but the iCub's is chaotic: the guard's
# active set over the joint limits and the coupled cable rows changes from step to step, so the 1e-15 differences
# of LAPACK's SVD and the C step's Jacobi SVD grow until a decision to hold a row flips (after about 120 steps).
# That case is compared step by step on the NumPy run's joint states (replay): every command to 1e-12 still.
# (The final scaling into the bounds no longer jumps where a bound is 0 to rounding: resolved_rate's BOUND_TOL.)
REPLAYED = ("icub-saturated-ca",)


@pytest.fixture(scope="module", params=sorted(CASES), ids=sorted(CASES))
def case(request):
    config, overrides, hidden, gain, u_max = CASES[request.param]
    ctrl = random_joint_controller(config, overrides, hidden, gain, u_max=u_max)
    cfg = ctrl.config
    arm = arm_for(cfg)
    _, target = target_trajectory(cfg, arm, duration=10.0, seed=11)
    run = simulate(ctrl, arm, cfg, target, seed=11)
    meas = run.target_measured.copy()
    return request.param, ctrl, arm, run, meas


def test_c_step_equals_the_numpy_loop(case, tmp_path):
    """Double: every command sent and the joint trajectory equal the NumPy loop's to 1e-12 over 10 s (500 steps)."""
    label, ctrl, arm, run, meas = case
    assert (ctrl.residual is not None) == (not label.startswith("planar"))  # as shipped: network plus law
    saturated = "saturated" in label
    q, qd, u, rc, guards = run_c_step(ctrl, arm, meas, tmp_path, replay=(run.q, run.qd) if label in REPLAYED else None)
    assert len(run.t) == 501
    np.testing.assert_allclose(q, run.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(qd, run.qd, rtol=0, atol=1e-12)
    np.testing.assert_allclose(u[:-1], run.u[:-1], rtol=0, atol=1e-12)  # the last row: NumPy does not send it
    # the guard acted on the same steps (the last, not sent, aside)
    assert guards - (rc[-1] & 2) // 2 == run.guard_activations
    if saturated:
        # the guard's solve was exercised (how often depends on rounding in the chaotic iCub case: 71 of 500 steps
        # with the residual's straight-line NumPy law, over 100 before)
        assert run.guard_activations > 50
    assert np.all(np.abs(u) <= ctrl.config.plant.joint_speed_max + 1e-12)
    print(label, "largest differences: q", np.abs(q - run.q).max(), "u", np.abs(u[:-1] - run.u[:-1]).max())


def test_c_step_float_within_tolerance(case, tmp_path):
    """Float: within FLOAT_TOL of the NumPy loop over the same 10 s. With the guard at work the two closed loops
    may take different guard decisions, which a closed loop does not forget, so those cases are compared step by
    step on the NumPy run's joint states (replay), as the double test does."""
    label, ctrl, arm, run, meas = case
    replay = (run.q, run.qd) if "saturated" in label else None  # float rounding can flip a guard decision
    q, qd, u, rc, _ = run_c_step(ctrl, arm, meas, tmp_path, precision="float", replay=replay)
    print(label, "float: largest differences: q", np.abs(q - run.q).max(), "u", np.abs(u[:-1] - run.u[:-1]).max())
    assert np.max(np.abs(q - run.q)) < FLOAT_TOL
    assert np.max(np.abs(u[:-1] - run.u[:-1])) < FLOAT_TOL


def test_c_step_lost_measurements_and_no_target_yet(tmp_path):
    """Lost measurements (NaN, implausible) are predicted through; before the first one the arm holds still."""
    ctrl = random_joint_controller("planar_joint.toml", {"faults.dropout": 0.0}, [16], 1.0)
    cfg = ctrl.config
    arm = arm_for(cfg)
    _, target = target_trajectory(cfg, arm, duration=2.0, seed=3)
    meas = target + 0.002 * np.random.default_rng(0).normal(size=target.shape)
    meas[:5] = np.nan  # nothing seen yet
    meas[20:30] = np.nan  # lost
    meas[40] = [1e4, 0.0]  # implausible (beyond MAX_POSITION)

    loop = make_loop(ctrl, arm, cfg, seed=1)
    ref_u, ref_q = [], []
    for k in range(len(meas)):
        ref_q.append(loop.plant.q.copy())
        z = None if np.isnan(meas[k]).any() else meas[k]
        ref_u.append(loop.step(z).u)
    q, _, u, rc, _ = run_c_step(ctrl, arm, meas, tmp_path)
    assert np.all(rc[:5] & 4) and not np.any(rc[5:] & 4)
    np.testing.assert_allclose(q, np.array(ref_q), rtol=0, atol=1e-12)
    np.testing.assert_allclose(u, np.array(ref_u), rtol=0, atol=1e-12)


@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize(
    "config", ["planar_joint.toml", "icub_joint.toml", "planar_track.toml", "icub_track.toml", "panda_track.toml"]
)
def test_c_step_object_has_no_writable_globals(tmp_path, precision, config):
    """Strict warnings clean; the objects hold code and read-only data only (no D/B/d/b symbols); the only global
    symbols are the four entry points. Prints the flash/RAM footprint from `size`."""
    require_program("gcc", "gcc")
    nm = require_program("nm", "binutils")
    ctrl = random_joint_controller(config, {}, [64, 64], 1.0)
    export_c_step(ctrl, tmp_path, name="ctl", precision=precision)
    text = (tmp_path / "ctl_step.c").read_text()
    assert "static " not in "".join(
        ln for ln in text.splitlines() if ln.startswith("static") and "const" not in ln and "(" not in ln
    )
    globals_ = []
    for fname in ("ctl_step.c", "ctl.c"):
        obj = tmp_path / fname.replace(".c", ".o")
        subprocess.run(
            ["gcc", *STRICT, f"-I{tmp_path}", "-c", "-o", str(obj), str(tmp_path / fname)],
            check=True,
            capture_output=True,
            text=True,
        )
        symbols = subprocess.run([nm, "--defined-only", str(obj)], check=True, capture_output=True, text=True).stdout
        kinds = [tuple(line.split()[1:]) for line in symbols.splitlines()]
        assert {kind for kind, _ in kinds} <= {"T", "t", "r", "R"}, kinds  # nothing writable
        globals_ += [name for kind, name in kinds if kind == "T"]
        if shutil.which("size"):
            print(fname, subprocess.run(["size", str(obj)], capture_output=True, text=True).stdout.splitlines()[1])
    assert sorted(globals_) == ["ctl_control", "ctl_step", "ctl_step_init", "ctl_step_position"]


def test_c_step_refuses_minimum_jerk_controllers(tmp_path):
    with pytest.raises(InputError, match="minimum-jerk"):
        export_c_step(random_joint_controller("planar_minjerk.toml", {}, 8, 1.0), tmp_path)


CARTESIAN = {
    # config, overrides, hidden: the resolved-rate step (Loop), with the estimators and predictors it pairs with
    "planar-ca": ("planar_track.toml", {}, 32),
    "planar-cv-euler": (
        "planar_track.toml",
        {"dynamics.predictor": "constant_velocity", "estimator.kind": "kalman", "dynamics.discretisation": "euler"},
        16,
    ),
    "planar-delay-aware-jumps": (
        "planar_track.toml",
        {"dynamics.delay_steps": 2, "plant.delay_steps": 2, "track.target": "jumps"},
        16,
    ),
    "planar-hold-alpha_beta": ("planar_track.toml", {"dynamics.predictor": "hold", "estimator.kind": "alpha_beta"}, 16),
    "icub-ca": ("icub_track.toml", {}, 32),  # redundant: the posture and limit-avoidance velocity in the null space
}


@pytest.mark.parametrize("label", sorted(CARTESIAN))
def test_c_step_cartesian_equals_the_numpy_loop_step_by_step(label, tmp_path):
    """A Cartesian controller's step (estimator, projection, error state, network, resolved rate within the
    joint-limit-safe bounds, the secondary velocity of a redundant arm) on the joint states of a 10 s NumPy run
    (rhnc.online.loop.Loop): every network command equals the NumPy loop's to 1e-12. (A random network's Cartesian
    closed loop is unstable, so it amplifies rounding differences without bound: the closed loop is compared
    with a trained controller below.)"""
    config, overrides, hidden = CARTESIAN[label]
    ctrl = random_joint_controller(config, overrides, hidden, 1.0, u_max=(3.0, 3.0))
    cfg = ctrl.config
    arm = arm_for(cfg)
    _, target = target_trajectory(cfg, arm, duration=10.0, seed=11)
    run = simulate(ctrl, arm, cfg, target, seed=11)
    _, _, u, rc, _ = run_c_step(ctrl, arm, run.target_measured.copy(), tmp_path, replay=(run.q, run.qd))
    print(label, "largest difference: u", np.abs(u - run.u).max())
    np.testing.assert_allclose(u, run.u, rtol=0, atol=1e-12)


def test_c_step_cartesian_closed_loop_equals_the_numpy_loop(small_controller_file, tmp_path):
    """The trained planar controller (conftest) in closed loop over 10 s with the C step's own plant: joint
    trajectory and network commands equal the NumPy loop's to 1e-12."""
    ctrl = runtime.load(small_controller_file)
    cfg = ctrl.config
    arm = arm_for(cfg)
    _, target = target_trajectory(cfg, arm, duration=10.0, seed=11)
    run = simulate(ctrl, arm, cfg, target, seed=11)
    q, qd, u, rc, _ = run_c_step(ctrl, arm, run.target_measured.copy(), tmp_path)
    print("trained planar: largest differences: q", np.abs(q - run.q).max(), "u", np.abs(u - run.u).max())
    np.testing.assert_allclose(q, run.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(qd, run.qd, rtol=0, atol=1e-12)
    np.testing.assert_allclose(u, run.u, rtol=0, atol=1e-12)
    q, _, u, _, _ = run_c_step(ctrl, arm, run.target_measured.copy(), tmp_path, precision="float")
    print("trained planar, float: largest differences: q", np.abs(q - run.q).max(), "u", np.abs(u - run.u).max())
    assert np.max(np.abs(q - run.q)) < FLOAT_TOL


def test_c_step_example_runs_against_a_csv_target(tmp_path):
    """The generated Makefile builds step_example, which follows a CSV target in closed loop."""
    require_program("make", "make")
    ctrl = random_joint_controller("planar_joint.toml", {}, [16], 1.0)
    export_c_step(ctrl, tmp_path, name="ctl")
    arm = arm_for(ctrl.config)
    t = np.linspace(0.0, 2.0, 41)
    c, r = arm.workspace_center, 0.5 * arm.workspace_radius
    rows = np.column_stack([t, c[0] + r * np.cos(t), c[1] + r * np.sin(t)])
    (tmp_path / "target.csv").write_text(
        "t,x,y\n" + "\n".join(",".join(f"{v:.6f}" for v in row) for row in rows) + "\n"
    )
    subprocess.run(
        ["make", "-C", str(tmp_path), f"CFLAGS={' '.join(STRICT)}", "step_example"], check=True, capture_output=True
    )
    out = subprocess.run(
        [str(tmp_path / "step_example"), str(tmp_path / "target.csv")], check=True, capture_output=True, text=True
    ).stdout
    data = np.array([[float(v) for v in line.split(",")] for line in out.splitlines()])
    assert data.shape == (101, 1 + 2 + 2 + 2)  # t, q, u, error, rc every 20 ms over 2 s
    assert np.all(np.isfinite(data)) and np.all(np.abs(data[:, 3:5]) <= 2.0 + 1e-12)
