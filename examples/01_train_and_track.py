"""Train the planar tracking controller and follow a Lissajous target with the NumPy runtime.

python examples/01_train_and_track.py [--steps N] [--out DIR]
"""

import argparse
from pathlib import Path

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
ap.add_argument("--out", default="out/example01")
args = ap.parse_args()

cfg = with_overrides(load_config(ROOT / "configs/planar_track.toml"), {"train.steps": args.steps})
trained = train(cfg)
print(f"validation cost {trained.val_cost:.4f} (Riccati reference {trained.reference_cost:.4f})")
path = save_controller(Path(args.out) / "planar.npz", trained)

ctrl = runtime.load(path)  # NumPy only from here on
arm = planar_arm()
_, target = target_trajectory(cfg, arm, kind="lissajous", duration=8.0)
run = simulate(ctrl, arm, cfg, target)
metrics = write_run(run, arm, args.out, title="Lissajous target")
print(f"RMS tracking error {1e3 * metrics['rms_error_m']:.2f} mm; figure {args.out}/tracking.png")
