"""How close the trained networks come to the exact optimum: the linear-quadratic variant against Riccati.

python examples/02_optimality_against_riccati.py [--steps N]
"""

import argparse
from pathlib import Path

import jax
import numpy as np

from rhnc.baselines.lq import lq_from_problem
from rhnc.config import load_config, with_overrides
from rhnc.policy.runtime import Controller
from rhnc.problems.cartesian import build_problem
from rhnc.problems.rollout import finite_horizon_cost
from rhnc.training.trainer import train

ROOT = Path(__file__).resolve().parent.parent

ap = argparse.ArgumentParser(description=__doc__)
ap.add_argument("--steps", type=int, default=3000)
args = ap.parse_args()

# Quadratic c(u) and a bound that never binds (with the position weight of the paper's scale, q_pos = 1): the
# problem is LQ and Riccati gives its exact optimum.
cfg = with_overrides(
    load_config(ROOT / "configs/planar_track.toml"),
    {
        "cost.energy": "quadratic",
        "bounds.u_max": 20.0,
        "cost.q_pos": 1.0,
        "train.learning_rate": 0.01,
        "train.steps": args.steps,
    },
)
trained = train(cfg)
problem = build_problem(cfg)
x0 = np.asarray(problem.sample_x0(jax.random.PRNGKey(2024), 2000), dtype=float)  # held-out initial states
nn = finite_horizon_cost(problem, Controller.from_trained(trained).policy, x0)  # every stage network in turn
opt = lq_from_problem(problem).cost(x0)
print(
    f"networks {nn.mean():.5f}, Riccati optimum {opt.mean():.5f}: suboptimality {100 * (nn.mean() / opt.mean() - 1):.3f}%"
)
print(f"per state: median {100 * np.median(nn / opt - 1):.3f}%, worst {100 * np.max(nn / opt - 1):.3f}%")
