"""The numbered examples on a tiny budget (30 training steps): what each prints and writes, checked against
references computed here independently (the two-link forward kinematics written out, the RMS error from the
written trajectory, linear interpolation of the CSV target, the linear-quadratic optimum by least squares on the
condensed problem instead of the Riccati recursion the example uses)."""

import json
import re
import subprocess
import sys

import jax
import numpy as np
import pytest
from PIL import Image

from conftest import PLANAR, ROOT
from rhnc.config import load_config, with_overrides
from rhnc.policy.files import load_controller
from rhnc.problems.cartesian import build_problem

sys.path.insert(0, str(ROOT / "benchmarks"))
from peers.embedded import condensed_least_squares  # noqa: E402

EXAMPLES = ROOT / "examples"
L1, L2 = 0.152, 0.137  # the planar arm's links [m] (configs/planar_track.toml)
STEPS = 30


def run_example(name: str, *args: str) -> str:
    """Run ``examples/<name>`` with ``--steps 30`` and ``args``; its standard output."""
    res = subprocess.run(
        [sys.executable, str(EXAMPLES / name), "--steps", str(STEPS), *args],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    return res.stdout


def number(pattern: str, text: str) -> list[float]:
    """The numbers ``pattern``'s groups match in ``text`` (the pattern must match)."""
    found = re.search(pattern, text)
    assert found, f"{pattern!r} not in {text!r}"
    return [float(g) for g in found.groups()]


def read_trajectory(path) -> dict[str, np.ndarray]:
    data = np.genfromtxt(path, delimiter=",", names=True)
    return {name: data[name] for name in data.dtype.names}


def check_planar_run(out, printed_rms_mm: float, decimals: int) -> dict[str, np.ndarray]:
    """The written run of the planar arm: end effector = forward kinematics of the joint angles, the printed and
    recorded RMS error = the trajectory's, a figure with the drawing in it; returns the trajectory."""
    tr = read_trajectory(out / "trajectory.csv")
    a, b = tr["q1"], tr["q1"] + tr["q2"]
    np.testing.assert_allclose(tr["ee_x"], L1 * np.cos(a) + L2 * np.cos(b), atol=1e-8)
    np.testing.assert_allclose(tr["ee_y"], L1 * np.sin(a) + L2 * np.sin(b), atol=1e-8)
    err = np.hypot(tr["target_x"] - tr["ee_x"], tr["target_y"] - tr["ee_y"])
    rms = np.sqrt(np.mean(err**2))
    assert abs(1e3 * rms - printed_rms_mm) <= 0.5 * 10.0**-decimals + 1e-6
    metrics = json.loads((out / "metrics.json").read_text())
    np.testing.assert_allclose(metrics["rms_error_m"], rms, rtol=1e-6)
    img = np.asarray(Image.open(out / "tracking.png").convert("RGB"))
    assert img.shape[0] > 200 and img.shape[1] > 200
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 50  # curves, axes and labels, not a blank canvas
    return tr


def test_01_train_and_track(tmp_path):
    out = run_example("01_train_and_track.py", "--out", str(tmp_path))
    val, ref = number(r"validation cost (\S+) \(Riccati reference (\S+)\)", out)
    (rms_mm,) = number(r"RMS tracking error (\S+) mm; figure ", out)
    assert f"figure {tmp_path}/tracking.png" in out
    trained = load_controller(tmp_path / "planar.npz")
    assert trained.steps_done == STEPS
    assert f"{trained.val_cost:.4f}" == f"{val:.4f}" and f"{trained.reference_cost:.4f}" == f"{ref:.4f}"
    tr = check_planar_run(tmp_path, rms_mm, decimals=2)
    np.testing.assert_allclose(tr["t"][-1] - tr["t"][0], 8.0, atol=1e-9)  # the 8 s Lissajous run


def lq_optimum(problem, x0: np.ndarray) -> np.ndarray:
    """The optimal cost of the unconstrained linear-quadratic problem from each ``x0`` ``(N, n)``: the residual of
    the least-squares problem ``min_U |M U + G x0|^2`` on the condensed commands, by a QR factorisation."""
    M, G = condensed_least_squares(problem)
    Q, _ = np.linalg.qr(M)
    R = G @ x0.T
    R -= Q @ (Q.T @ R)
    return np.sum(R**2, axis=0)


def test_02_optimality_against_riccati():
    out = run_example("02_optimality_against_riccati.py")
    nn, opt, gap = number(r"networks (\S+), Riccati optimum (\S+): suboptimality (\S+)%", out)
    median, worst = number(r"per state: median (\S+)%, worst (\S+)%", out)
    cfg = with_overrides(
        load_config(PLANAR),
        {"cost.energy": "quadratic", "bounds.u_max": 20.0, "cost.q_pos": 1.0, "train.learning_rate": 0.01},
    )
    problem = build_problem(cfg)
    jax.config.update("jax_enable_x64", False)  # the example's precision: the same held-out draws
    try:
        x0 = np.asarray(problem.sample_x0(jax.random.PRNGKey(2024), 2000), dtype=float)
    finally:
        jax.config.update("jax_enable_x64", True)
    exact = lq_optimum(problem, x0)
    assert abs(exact.mean() - opt) <= 5e-6 + 1e-6 * opt
    assert nn >= opt  # no network beats the optimum
    assert abs(100 * (nn / opt - 1) - gap) <= 1e-3 + 100 * 1e-5 / opt
    assert 0.0 <= median <= worst  # per state, too


def test_03_target_from_csv(tmp_path):
    out = run_example("03_target_from_csv.py", "--out", str(tmp_path))
    rms_mm, violations = number(r"RMS error (\S+) mm \(includes the unreachable stretch\), violations (\d+)", out)
    csv = np.loadtxt(tmp_path / "target.csv", delimiter=",", skiprows=1)
    assert (tmp_path / "target.csv").read_text().splitlines()[0] == "t,x,y" and csv.shape == (120, 3)
    assert np.all(np.diff(csv[:, 0]) > 0)
    tr = check_planar_run(tmp_path, rms_mm, decimals=1)
    assert tr["t"][0] == pytest.approx(csv[0, 0], abs=1e-8)  # the run starts at the record's first stamp
    np.testing.assert_allclose(tr["target_x"], np.interp(tr["t"], csv[:, 0], csv[:, 1]), atol=1e-8)
    np.testing.assert_allclose(tr["target_y"], np.interp(tr["t"], csv[:, 0], csv[:, 2]), atol=1e-8)
    reach = np.hypot(tr["target_x"], tr["target_y"])
    assert reach.max() > L1 + L2  # part of the record is out of reach, as the example says
    assert violations == json.loads((tmp_path / "metrics.json").read_text())["joint_limit_violations"]
