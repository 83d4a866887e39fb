"""Embedded MPC peers against the generated mu_0: time per control step in C, in one process, and accuracy.

The linear-quadratic variant of `configs/planar_track.toml` (quadratic `c(u)`, the box `|u_j| <= 3 m/s^2`):
a network trained on it, exported to C, and DAQP (condensed dense QP, warm-started working set), OSQP
(generated code, condensed QP, warm-started) and TinyMPC (ADMM, cached Riccati gain), all compiled into one
harness (`benchmarks/peers/embedded.py`) that calls each controller once per control step along the same closed-loop
sequence of states (a target 21 cm away that then moves along a Lissajous curve at 0.15 m/s and jumps by 18 cm
half-way: the bound binds after the start and the jump), repeated passes, interleaved. Every command is compared
with the exact optimum (SciPy's bounded least squares on the condensed problem).

    python benchmarks/bench_peers.py            # about 2 minutes on 2 shared cores
    python benchmarks/bench_peers.py --quick    # shorter training and fewer passes
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import RESULTS, write_result  # noqa: E402
from peers import embedded  # noqa: E402
from rhnc.config import load_config, with_overrides  # noqa: E402
from rhnc.problems.cartesian import build_problem  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "planar_track.toml"
CORRECT = 1e-3  # a peer is correct when every first command is within this fraction of U of the optimum


def closed_loop_states(problem, steps: int, speed: float = 0.15) -> np.ndarray:
    """Error states ``(steps, n)`` (with the target's acceleration if the predictor holds it) of the exact optimal
    controller tracking a target that starts 21 cm away and moves along a 1:2 Lissajous curve at about ``speed``
    m/s, jumping by 18 cm half-way (the end effector a point mass, exact ZOH)."""
    dt = problem.dt
    t = dt * np.arange(steps + 1)
    w = speed / 0.05 / np.sqrt(2.5)  # radius 5 cm: |v| ~ speed on average
    tgt_p = 0.05 * np.stack([np.sin(w * t), np.sin(2 * w * t) / 2], 1)
    tgt_v = 0.05 * w * np.stack([np.cos(w * t), np.cos(2 * w * t)], 1)
    tgt_a = -0.05 * w**2 * np.stack([np.sin(w * t), 2 * np.sin(2 * w * t)], 1)
    tgt_p[len(t) // 2 :] += [0.15, -0.1]  # and jumps half-way
    p, v = np.array([-0.2, 0.05]), np.zeros(2)
    xs = []
    for k in range(steps):
        x = np.concatenate([tgt_p[k] - p, tgt_v[k] - v, tgt_a[k]])[: problem.n]  # (a: constant_acceleration)
        xs.append(x)
        u = embedded.box_qp_optimum(problem, x)[0]
        p, v = p + dt * v + 0.5 * dt**2 * u, v + dt * u
    return np.array(xs)


def train_controller(cfg, steps: int):
    from rhnc.policy.files import save_controller
    from rhnc.policy.runtime import load
    from rhnc.training.trainer import train

    cfg = with_overrides(cfg, {"train.steps": steps, "train.eval_every": steps, "train.validation": 512})
    path = Path(tempfile.mkdtemp()) / "planar_lq.npz"
    save_controller(path, train(cfg))
    return load(path)


def summary(run, u_opt, u_max, timer_ns, binding) -> dict:
    t = run.times_ns / 1e3
    err = np.abs(run.u - u_opt).max(axis=1) / u_max
    return {
        "median_us": float(np.median(t)),
        "p99_us": float(np.percentile(t, 99)),
        "max_us": float(t.max()),
        "median_over_passes_of_step_max_us": float(np.median(t.max(axis=1))),
        "binding_median_us": float(np.median(t[:, binding])),
        "free_median_us": float(np.median(t[:, ~binding])),
        "timer_us": timer_ns / 1e3,
        "iterations_median": float(np.median(run.iterations)),
        "iterations_max": int(run.iterations.max()),
        "failures": int(np.sum(run.iterations < 0)),
        "error_max_over_U": float(err.max()),
        "error_median_over_U": float(np.median(err)),
        "correct": bool(err.max() <= CORRECT and np.all(run.iterations >= 0)),
    }


def section(d: dict) -> str:
    rows = d["controllers"]
    mu = rows["mu0"]["median_us"]
    label = {
        "mu0": "generated `mu_0` (C double, `-O2`)",
        "daqp": "DAQP, condensed, warm start",
        "osqp": "OSQP codegen, condensed, warm start",
        "tinympc": "TinyMPC (ADMM)",
    }
    md = [
        "## Human-speed tracking and embedded MPC peers (issue 14)\n",
        "### Embedded MPC peers\n",
        (
            f"The linear-quadratic variant of `planar_track` (quadratic `c(u)`, `|u_j| <= {d['u_max']:g}`, "
            f"{d['predictor']} predictor, n = {d['n']}, T = "
            f"{d['horizon']}, {d['variables']} QP variables): every controller compiled into one harness and called "
            f"once per control step along the same {d['states']} closed-loop states (a target 21 cm away, then a "
            f"Lissajous curve at 0.15 m/s with a jump of 18 cm half-way; the bound binds in {d['binding_steps']} steps), {d['passes']} passes, "
            "interleaved; times per call include the timer "
            f"({rows['timer']['median_us'] * 1e3:.0f} ns). Error: largest `|u_0 - u_0*| / U` over the states "
            f"against the exact optimum (bounded least squares); correct = every error below {CORRECT:g}.\n"
        ),
        "| controller | median [us] | bound binding: median [us] | p99 [us] | max [us] | / mu_0 | iterations (median, max) | max error / U | correct |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name in ("mu0", "daqp", "osqp", "tinympc"):
        r = rows.get(name)
        if r is None:
            continue
        md.append(
            f"| {label[name]} | {r['median_us']:.3g} | {r['binding_median_us']:.3g} | {r['p99_us']:.3g} | {r['max_us']:.3g} | "
            f"{r['median_us'] / mu:.3g} | {r['iterations_median']:.0f}, {r['iterations_max']} | "
            f"{r['error_max_over_U']:.1e} | {'yes' if r['correct'] else 'no'} |"
        )
    best = d["fastest_correct"]
    md += [
        "",
        (
            f"**Fastest correct peer: {best} at {rows[best]['median_us']:.3g} us per step, "
            f"{d['ratio']:.3g} times the `mu_0` call** (median; at the 99th percentile "
            f"{rows[best]['p99_us'] / rows['mu0']['p99_us']:.3g} times). The goal of 100 times is "
            f"{'met' if d['ratio'] >= 100 else 'not met'}: when the box does not bind, DAQP's first iteration is the "
            "unconstrained optimum, a product with the factor of the Hessian it keeps, so it costs a few small "
            "matrix-vector products, like the network."
        ),
        "",
        (
            "TinyMPC's terminal weight is its cached infinite-horizon cost-to-go, not the task's `Q_f`, so it "
            "solves a neighbouring problem (its error here is against the task's optimum; against the Riccati "
            "optimum of its own problem it agrees to 1e-4 U, `tests/test_embedded.py`). OSQP runs on the condensed "
            "QP: on the stage-wise sparse form its ADMM needed 10-100 times the iterations for the same accuracy."
        ),
        "",
        (
            "**The shipped quartic `c(u) = r (u^2 + kappa u^4 / U^2)`**: none of the three solves it as posed, all "
            "being QP solvers. TinyMPC cannot solve it at all (its speed is a Riccati gain cached for one constant "
            "quadratic `R`); DAQP and OSQP could only inside an outer sequential-QP loop that changes the "
            "Hessian at every iteration (a refactorisation each time, and OSQP's generated code in its "
            "`matrices` mode), not timed here."
        ),
        "",
        (
            f"Network: {d['controller']}; its own error against the optimum: median {rows['mu0']['error_median_over_U']:.1e} U, "
            f"max {rows['mu0']['error_max_over_U']:.1e} U. Sources: DAQP {embedded.SOURCES['daqp']} and TinyMPC "
            f"{embedded.SOURCES['tinympc']} from their PyPI source distributions, OSQP {d.get('osqp_version', '?')} "
            "from its code generator; peers built with `-O3`."
        ),
    ]
    return "\n".join(md)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="shorter training and fewer passes")
    ap.add_argument("--from-json", action="store_true", help="rebuild results/peers.md from results/peers.json")
    args = ap.parse_args()
    if args.from_json:
        import json

        data = json.loads((RESULTS / "peers.json").read_text())  # the run's own machine and command are kept
        write_result("peers", {k: v for k, v in data.items() if k != "benchmark"}, section(data))
        return
    cfg = with_overrides(load_config(CONFIG), embedded.LQ_VARIANT)
    problem = build_problem(cfg)
    steps = 300 if args.quick else cfg.train.steps
    ctrl = train_controller(cfg, steps)
    X = closed_loop_states(problem, 500)
    u_opt = np.array([embedded.box_qp_optimum(problem, x)[0] for x in X])
    exe = embedded.build_harness(problem, Path(tempfile.mkdtemp()) / "peers", controller=ctrl)
    passes = 5 if args.quick else 40
    runs, _ = embedded.run_harness(exe, X, repeat=passes)
    timer = float(np.median(runs["timer"].times_ns))
    binding = np.isclose(np.abs(u_opt), problem.u_max).any(axis=1)
    rows = {name: summary(r, u_opt, problem.u_max, timer, binding) for name, r in runs.items()}
    peers = [p for p in embedded.PEERS if p in rows and rows[p]["correct"]]
    best = min(peers, key=lambda p: rows[p]["median_us"])
    import osqp

    data = {
        "quick": args.quick,
        "controller": f"{CONFIG.name} with quadratic c(u), trained {steps} steps",
        "u_max": problem.u_max,
        "horizon": problem.horizon,
        "predictor": problem.predictor,
        "n": problem.n,
        "variables": problem.horizon * problem.m,
        "states": len(X),
        "passes": passes,
        "binding_steps": int(binding.sum()),
        "settings": embedded.PeerSettings().__dict__,
        "sources": embedded.SOURCES,
        "osqp_version": osqp.__version__,
        "controllers": rows,
        "fastest_correct": best,
        "ratio": rows[best]["median_us"] / rows["mu0"]["median_us"],
        "step_times_us": {k: (r.times_ns / 1e3).ravel().tolist() for k, r in runs.items()},
    }
    write_result("peers", data, section(data))
    print(section(data))


if __name__ == "__main__":
    main()
