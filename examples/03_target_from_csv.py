"""Follow a target recorded in a CSV file (header t,x,y; uneven sampling is fine), part of it out of reach.

python examples/03_target_from_csv.py [--steps N] [--out DIR]
"""

import argparse
from pathlib import Path

import numpy as np

from rhnc.analysis.outputs import write_run
from rhnc.arms import planar_arm
from rhnc.config import load_config, with_overrides
from rhnc.online.loop import simulate
from rhnc.online.targets import target_trajectory
from rhnc.policy import runtime
from rhnc.policy.files import save_controller
from rhnc.training.trainer import train

ROOT = Path(__file__).resolve().parent.parent

ap = argparse.ArgumentParser(description=__doc__)
ap.add_argument("--steps", type=int, default=3000)
ap.add_argument("--out", default="out/example03")
args = ap.parse_args()
out = Path(args.out)
out.mkdir(parents=True, exist_ok=True)

# A camera-like record: irregular time stamps, a sweep that leaves the workspace and comes back.
t = np.cumsum(np.random.default_rng(0).uniform(0.02, 0.08, 120))
x, y = 0.15 + 0.2 * np.cos(0.8 * t), 0.1 + 0.1 * np.sin(1.6 * t)
np.savetxt(out / "target.csv", np.column_stack([t, x, y]), delimiter=",", header="t,x,y", comments="")

cfg = with_overrides(load_config(ROOT / "configs/planar_track.toml"), {"train.steps": args.steps})
ctrl = runtime.load(save_controller(out / "planar.npz", train(cfg)))
arm = planar_arm()
t0, target = target_trajectory(cfg, arm, csv_path=out / "target.csv")
run = simulate(ctrl, arm, cfg, target, t0=t0)
m = write_run(run, arm, out, title="CSV target (partly out of reach)")
print(
    f"RMS error {1e3 * m['rms_error_m']:.1f} mm (includes the unreachable stretch), violations {m['joint_limit_violations']}"
)
