"""Training scaling: time per step and time to a given suboptimality against T, nu, batch, state dimension, optimiser.

One variable changes at a time from the shipped planar task (``configs/planar_track.toml``:
T = 25, nu = 32, batch 256, Adam); the 3-D task (``configs/icub_track.toml``, n = 6)
is added when that file exists. The suboptimality is measured on the training
run's own validation set, ``E[J_nn] / E[J_opt] - 1`` with ``J_opt`` the exact
optimum of each validation state (IPOPT, :func:`rhnc.baselines.nmpc.cartesian.optimum`).
Time per step is the steady-state time (after the first, compiling chunk);
times to a suboptimality count from the start, compilation included.

Writes ``benchmarks/results/scaling.json`` and ``scaling.md`` and rebuilds ``benchmarks/RESULTS.md``.

    python benchmarks/bench_scaling.py            # full (about 5 minutes on 2 cores)
    python benchmarks/bench_scaling.py --quick    # small budgets (about a minute)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_result  # noqa: E402
from bench_foundation import OPTIMIZERS, time_to  # noqa: E402  (the tuned settings of the paper's SGD)
from rhnc.baselines.nmpc.cartesian import optimum  # noqa: E402
from rhnc.config import load_config, with_overrides  # noqa: E402
from rhnc.problems.cartesian import build_problem  # noqa: E402
from rhnc.training.trainer import train  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
PLANAR, ICUB = ROOT / "configs" / "planar_track.toml", ROOT / "configs" / "icub_track.toml"
GAPS = (0.01, 0.005)


def validation_optimum(cfg) -> float:
    """Mean exact optimum over the validation states ``train`` draws for ``cfg`` (same keys)."""
    import jax

    problem = build_problem(cfg)
    _, _, k_val, _ = jax.random.split(jax.random.PRNGKey(cfg.train.seed), 4)
    x_val = np.asarray(problem.sample_x0(k_val, cfg.train.validation), dtype=float)
    return float(np.mean(optimum(problem, x_val).cost))


def measure(cfg, reference: float) -> dict:
    tr = train(cfg)
    h = tr.history
    steady = (h["time_s"][-1] - h["time_s"][0]) / max(h["step"][-1] - h["step"][0], 1)
    out = {
        "steps": tr.steps_done,
        "wall_time_s": tr.wall_time_s,
        "first_chunk_s": h["time_s"][0],
        "time_per_step_ms": 1e3 * steady,
        "final_suboptimality": tr.val_cost / reference - 1.0,
        "optimum_mean": reference,
        "history": h,
    }
    for g in GAPS:
        out[f"time_to_{100 * g:g}pct_s"] = time_to(h, reference, g)
        out[f"steps_to_{100 * g:g}pct"] = next(
            (k for k, v in zip(h["step"], h["val_cost"]) if v <= (1 + g) * reference), None
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small budgets, fewer variants")
    args = ap.parse_args()
    base = load_config(PLANAR)
    budget = {
        "train.steps": 400 if args.quick else base.train.steps,
        "train.validation": 256 if args.quick else 512,
        "train.eval_every": 50,
    }
    base = with_overrides(base, budget)
    grid = {
        "horizon": ("dynamics.horizon", (10, 25) if args.quick else (10, 25, 50)),
        "hidden": ("policy.hidden", (8, 32) if args.quick else (8, 32, 128)),
        "batch": ("train.batch", (32, 256) if args.quick else (32, 256, 1024)),
    }
    cases = [("base", {})] + [
        (f"{axis}={v}", {key: v})
        for axis, (key, vals) in grid.items()
        for v in vals
        if v
        != {
            "dynamics.horizon": base.dynamics.horizon,
            "policy.hidden": base.policy.hidden,
            "train.batch": base.train.batch,
        }[key]
    ]
    cases.append(("optimizer=sgd", OPTIMIZERS["sgd"]))
    skipped = None
    if ICUB.exists():
        icub = with_overrides(load_config(ICUB), budget)
    else:
        icub, skipped = None, f"{ICUB.relative_to(ROOT)} not found: 3-D task skipped"
        print(skipped)

    references: dict = {}
    rows = {}
    todo = [(name, with_overrides(base, over)) for name, over in cases]
    if icub is not None:
        todo.append(("dimension=3-D (icub)", icub))
    for name, cfg in todo:
        key = (cfg.task.name, cfg.dynamics.horizon)
        if key not in references:
            references[key] = validation_optimum(cfg)
        r = measure(cfg, references[key])
        r.update(
            {
                "horizon": cfg.dynamics.horizon,
                "hidden": cfg.policy.hidden,
                "batch": cfg.train.batch,
                "optimizer": cfg.train.optimizer,
                "n": cfg.task.order * cfg.nc,
                "task": cfg.task.name,
            }
        )
        rows[name] = r
        print(
            f"{name:22s} {r['time_per_step_ms']:7.2f} ms/step  final suboptimality {100 * r['final_suboptimality']:7.3f}%  "
            + "  ".join(f"to {100 * g:g}%: {r[f'time_to_{100 * g:g}pct_s']}" for g in GAPS)
        )

    def fmt(v):
        return "never" if v is None else f"{v:.1f}"

    md = [
        "## Training scaling\n",
        f"One change at a time from the planar task (T = {base.dynamics.horizon}, nu = {base.policy.hidden}, "
        f"batch {base.train.batch}, Adam), {base.train.steps} steps each; suboptimality `E[J_nn]/E[J_opt] - 1` on the "
        f"run's {base.train.validation} validation states against the exact optimum (IPOPT). SGD is the paper's "
        "eq. (10) with the foundation benchmark's tuned step. Time per step is steady state; times to a "
        f"suboptimality include compilation and are resolved to the validation period ({base.train.eval_every} steps).\n",
        "| case | n | T | nu | batch | optimiser | ms/step | compile + first chunk [s] | final subopt. | "
        + " | ".join(f"steps to {100 * g:g}% | time to {100 * g:g}% [s]" for g in GAPS)
        + " |",
        "|---" * (9 + 2 * len(GAPS)) + "|",
    ]
    for name, r in rows.items():
        md.append(
            f"| {name} | {r['n']} | {r['horizon']} | {r['hidden']} | {r['batch']} | {r['optimizer']} | "
            f"{r['time_per_step_ms']:.2f} | {r['first_chunk_s']:.1f} | {100 * r['final_suboptimality']:.3f}% | "
            + " | ".join(
                f"{r[f'steps_to_{100 * g:g}pct'] or 'never'} | {fmt(r[f'time_to_{100 * g:g}pct_s'])}" for g in GAPS
            )
            + " |"
        )
    if skipped:
        md.append(f"\n{skipped}.")
    write_result("scaling", {"quick": args.quick, "budget": budget, "cases": rows, "skipped": skipped}, "\n".join(md))


if __name__ == "__main__":
    main()
