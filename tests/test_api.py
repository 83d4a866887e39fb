"""The public API, ``import rhnc``: every name resolves to its module's, and the documented flow runs."""

import subprocess
import sys

import numpy as np

import rhnc
from conftest import PLANAR
from rhnc.online.loop import simulate
from rhnc.policy.runtime import load


def test_every_public_name_is_its_modules():
    for name in rhnc.__all__:
        assert getattr(rhnc, name) is not None
    assert rhnc.simulate is simulate and rhnc.load is load
    assert rhnc.export_controller.__module__ == "rhnc.export"


def test_unknown_name_is_an_attribute_error():
    try:
        rhnc.no_such_name  # noqa: B018
    except AttributeError as exc:
        assert "no_such_name" in str(exc)
    else:
        raise AssertionError("rhnc.no_such_name resolved")


def test_import_rhnc_and_the_runtime_do_not_load_jax():
    code = "import sys, rhnc, rhnc.policy.runtime, rhnc.online.loop; rhnc.load; print('jax' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_the_documented_flow_tracks_a_target(tmp_path):
    cfg = rhnc.with_overrides(
        rhnc.load_config(PLANAR), {"train.steps": 200, "train.eval_every": 100, "train.validation": 256}
    )
    trained = rhnc.train(cfg)
    ctrl = rhnc.load(rhnc.save_controller(tmp_path / "planar.npz", trained))
    arm = rhnc.arm_for(ctrl.config)
    t0, target = rhnc.target_trajectory(ctrl.config, arm, kind="static", seed=0, duration=2.0)
    run = rhnc.simulate(ctrl, arm, ctrl.config, target, t0=t0)
    # a static target inside the workspace: the arm ends nearer to it than it started
    start, end = (np.linalg.norm(run.target[k] - run.ee[k]) for k in (0, -1))
    assert end < 0.5 * start
    files = rhnc.export_controller(ctrl, "json", tmp_path / "json")
    assert [f.suffix for f in files] == [".json"]
