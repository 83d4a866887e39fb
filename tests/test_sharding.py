"""One training split across devices gives the single-device result (up to summation order)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rhnc.config import with_overrides
from rhnc.errors import ConfigError
from rhnc.training.trainer import train

ROOT = Path(__file__).resolve().parents[1]
TINY = {
    "train.steps": 40,
    "train.batch": 64,
    "train.validation": 128,
    "train.eval_every": 20,
    "dynamics.horizon": 8,
    "policy.hidden": 8,
}

# The XLA flag must be set before JAX starts, so the two-device trainings run in a fresh process.
TWO_DEVICES = """
import json, sys
import numpy as np
import jax
from rhnc.config import load_config, with_overrides
from rhnc.errors import ConfigError
from rhnc.training.trainer import train
cfg = with_overrides(load_config(sys.argv[1]), json.loads(sys.argv[2]))
runs = {d: train(with_overrides(cfg, {"train.devices": d})) for d in (1, 2, "all")}
try:
    train(with_overrides(cfg, {"train.devices": 2, "train.batch": 63}))
    odd = None
except ConfigError as exc:
    odd = str(exc)
# Gauss-Newton (the minimum-jerk task) splits its residuals the same way
mj = with_overrides(load_config(sys.argv[3]), {**json.loads(sys.argv[2]), "train.steps": 6, "train.eval_every": 3})
gn = [train(with_overrides(mj, {"train.devices": d})).val_cost for d in (1, 2)]
print(json.dumps({"devices": jax.device_count(), "odd": odd, "gauss_newton": gn,
                  "val_cost": {str(d): r.val_cost for d, r in runs.items()},
                  "params": {str(d): {k: np.asarray(v).tolist() for k, v in r.params.items()} for d, r in runs.items()}}))
"""


def test_two_devices_match_one():
    env = {
        **os.environ,
        "XLA_FLAGS": "--xla_force_host_platform_device_count=2",
        "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")]),
    }
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            TWO_DEVICES,
            str(ROOT / "configs" / "planar_track.toml"),
            json.dumps(TINY),
            str(ROOT / "configs" / "planar_minjerk.toml"),
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["devices"] == 2
    one = out["params"]["1"]
    for d in ("2", "all"):
        assert out["val_cost"][d] == pytest.approx(out["val_cost"]["1"], rel=1e-5)
        for k, v in one.items():
            # float32 training: the devices' partial sums add up in another order, nothing more
            np.testing.assert_allclose(np.array(out["params"][d][k]), np.array(v), rtol=0, atol=1e-5, err_msg=k)
    assert "train.batch" in out["odd"] and "multiple" in out["odd"]
    # its conjugate gradients and damping updates amplify the summation order's rounding; half a batch would be % off
    assert out["gauss_newton"][1] == pytest.approx(out["gauss_newton"][0], rel=1e-4)


def test_more_devices_than_there_are_refused(planar_cfg):
    import jax

    with pytest.raises(ConfigError, match="train.devices"):
        train(with_overrides(planar_cfg, {**TINY, "train.devices": jax.device_count() + 1}))
