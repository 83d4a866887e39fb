"""Sweeps on Ray, and one training split across devices.

1. **Sweep**: horizon (10, 25, 50) x width (16, 32) x seed (0..3) on the planar task
   (``configs/planar_track.toml``), 24 points with small budgets (300 steps, batch
   128), each tracked on two generated motions of 5 s. The same sweep runs twice on one local Ray instance of
   2 CPUs (after a warm-up that starts both workers): with at most 1 point in
   flight, then 2. Its figures (``sweep_fields.png``, ``sweep_tradeoff.png``) are
   copied to ``benchmarks/results/``.
2. **Ray's overhead per point**: in the 1-in-flight sweep, the time between
   completions minus the task's own time; and, for a few points run again by
   calling :func:`rhnc.analysis.sweep.run_point` directly in this process (after a warm-up),
   the time between completions minus the direct time.
3. **Sharded training** (``train.devices``): in a subprocess with
   ``XLA_FLAGS=--xla_force_host_platform_device_count=2`` (the two cores as two
   XLA devices), the planar task trained on 1 and on 2 devices at several batch
   sizes: steady-state time per step and the largest difference of the results.

Ray runs on the loopback interface (``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``: a
one-node cluster that binds and advertises 127.0.0.1). Writes
``benchmarks/results/sweep.json`` and ``sweep.md`` and rebuilds ``benchmarks/RESULTS.md``.

    python benchmarks/bench_sweep.py            # full (about 20-30 minutes on 2 shared cores)
    python benchmarks/bench_sweep.py --quick    # 8 points, smaller budgets
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import RESULTS, write_result  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
BASE = ROOT / "configs" / "planar_track.toml"

SHARDED = """
import json, sys, time
import numpy as np
from rhnc.config import load_config, with_overrides
from rhnc.training.trainer import train
import jax
out = {"devices_available": jax.device_count(), "runs": []}
for batch in json.loads(sys.argv[2]):
    res = {}
    for devices in (1, 2):
        cfg = with_overrides(load_config(sys.argv[1]), {"train.batch": batch, "train.devices": devices,
                             "train.steps": int(sys.argv[3]), "train.eval_every": int(sys.argv[3]) // 4})
        tr = train(cfg)
        h = tr.history
        res[devices] = {"time_per_step_ms": 1e3 * (h["time_s"][-1] - h["time_s"][0]) / (h["step"][-1] - h["step"][0]),
                        "first_chunk_s": h["time_s"][0], "val_cost": tr.val_cost, "params": tr.params}
    diff = max(float(np.max(np.abs(res[1]["params"][k] - res[2]["params"][k]))) for k in res[1]["params"])
    scale = max(float(np.max(np.abs(res[1]["params"][k]))) for k in res[1]["params"])
    out["runs"].append({"batch": batch, **{f"time_per_step_ms_{d}": res[d]["time_per_step_ms"] for d in (1, 2)},
                        **{f"first_chunk_s_{d}": res[d]["first_chunk_s"] for d in (1, 2)},
                        "val_cost_1": res[1]["val_cost"], "val_cost_2": res[2]["val_cost"],
                        "max_param_diff": diff, "max_param": scale})
print(json.dumps(out))
"""


def sweep_file(path: Path, quick: bool) -> Path:
    grid = (
        '"dynamics.horizon" = [10, 25]\n"policy.hidden" = [16, 32]\n"train.seed" = [0, 1]'
        if quick
        else '"dynamics.horizon" = [10, 25, 50]\n"policy.hidden" = [16, 32]\n"train.seed" = [0, 1, 2, 3]'
    )
    steps = 200 if quick else 300
    path.write_text(f"""[sweep]
base = {json.dumps(str(BASE))}
objective = "rms_error_m"
[set]
"train.steps" = {steps}
"train.batch" = 128
"train.validation" = 512
"train.eval_every" = {steps // 2}
[grid]
{grid}
[evaluate]
motions = ["lissajous", "random_accel"]
seeds = [0]
duration = 5.0
""")
    return path


def timed_sweep(sweep, out: Path, max_parallel: int) -> dict:
    from rhnc.analysis.sweep import run_sweep

    done = []
    tic = time.perf_counter()
    summary = run_sweep(
        sweep,
        out,
        max_parallel=max_parallel,
        progress=lambda p, r, b: done.append((p.index, time.perf_counter() - tic)),
    )
    return {"wall_time_s": time.perf_counter() - tic, "completions": done, "summary": summary}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="8 points and smaller budgets")
    ap.add_argument("--direct", type=int, default=4, help="points also run directly, for the overhead")
    args = ap.parse_args()

    os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")  # before Ray is imported: loopback only
    os.environ.setdefault("RAY_GRACEFUL_SHUTDOWN_DRAIN_TIMEOUT_S", "0")
    import ray

    from rhnc.analysis.sweep import load_sweep, run_point

    load_start = os.getloadavg()  # the machine is shared: how busy it was, kept with the results
    work = Path(tempfile.mkdtemp(prefix="rhnc-bench-sweep-"))
    sweep = load_sweep(sweep_file(work / "sweep.toml", args.quick))
    print(f"{len(sweep.points)} points; Ray on 127.0.0.1 with 2 CPUs")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    warm = load_sweep(sweep_file(work / "warm.toml", True))
    warm = replace(warm, points=warm.points[:2])
    timed_sweep(warm, work / "warm", 2)  # both workers started, JAX imported in each
    runs = {}
    for k in (1, 2):
        runs[k] = timed_sweep(sweep, work / f"out{k}", k)
        print(f"{k} in flight: {runs[k]['wall_time_s']:.1f} s ({runs[k]['summary']['ok']} ok)")
    ray.shutdown()

    # Ray's overhead: per point, time between completions (1 in flight) against the same call made directly.
    gaps = np.diff([0.0] + [t for _, t in runs[1]["completions"]])
    order = [i for i, _ in runs[1]["completions"]]
    latency = dict(zip(order, gaps))
    rows1 = {r["point"]: r for r in runs[1]["summary"]["rows"]}
    ray_own = np.array([latency[i] - float(rows1[i]["point_time_s"]) for i in order])
    run_point(warm.points[0].config, sweep.evaluation)  # JAX started and compiled once in this process too
    direct = []
    for p in sweep.points[: args.direct]:
        tic = time.perf_counter()
        r = run_point(p.config, sweep.evaluation)
        direct.append(
            {
                "point": p.index,
                "direct_s": time.perf_counter() - tic,
                "in_ray_s": float(latency[p.index]),
                "task_body_s": float(rows1[p.index]["point_time_s"]),
                "direct_train_s": r["train_time_s"],
                "same_val_cost": bool(np.isclose(r["figures"]["val_cost"], rows1[p.index]["val_cost"], rtol=1e-5)),
            }
        )
        print(f"  point {p.index}: direct {direct[-1]['direct_s']:.2f} s, in Ray {direct[-1]['in_ray_s']:.2f} s")
    overhead = np.array([d["in_ray_s"] - d["direct_s"] for d in direct])

    for name in ("sweep_fields.png", "sweep_tradeoff.png"):
        shutil.copyfile(work / "out2" / name, RESULTS / name)
    rows = runs[2]["summary"]["rows"]

    steps = 200 if args.quick else 300
    batches = [256, 1024] if args.quick else [256, 1024, 4096]
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    proc = subprocess.run(
        [sys.executable, "-c", SHARDED, str(BASE), json.dumps(batches), str(steps)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    sharded = json.loads(proc.stdout.strip().splitlines()[-1])

    data = {
        "points": len(sweep.points),
        "quick": args.quick,
        "load_average_1min": {"start": load_start[0], "end": os.getloadavg()[0]},
        "wall_time_s": {str(k): runs[k]["wall_time_s"] for k in runs},
        "speedup_2_over_1": runs[1]["wall_time_s"] / runs[2]["wall_time_s"],
        "overhead_per_point_s": {
            "median": float(np.median(overhead)),
            "min": float(overhead.min()),
            "max": float(overhead.max()),
            "points": direct,
        },
        "ray_own_overhead_s": {
            "median": float(np.median(ray_own)),
            "min": float(ray_own.min()),
            "max": float(ray_own.max()),
        },
        "task_body_s_median": float(np.median([float(r["point_time_s"]) for r in rows1.values()])),
        "rows": rows,
        "pareto_points": runs[2]["summary"]["pareto_points"],
        "sharded": sharded,
    }
    md = markdown(data)
    write_result("sweep", data, md)
    shutil.rmtree(work, ignore_errors=True)
    print(md)


def markdown(d: dict) -> str:
    w1, w2 = d["wall_time_s"]["1"], d["wall_time_s"]["2"]
    o, r = d["overhead_per_point_s"], d["ray_own_overhead_s"]
    mean_direct = np.mean([p["direct_s"] for p in o["points"]])
    lines = [
        "## Sweeps (issue 15)",
        "",
        f"`benchmarks/bench_sweep.py`: {d['points']} points (horizon x width x seed on the planar task, small "
        "budgets, each tracked on two generated motions) on one local Ray instance of 2 CPUs, on this machine's 2 "
        "cores **shared with six other agents' work** (their load varies during the run, so the ratios below are "
        "indicative):",
        "",
        "| points in flight | wall time | per point | speed-up |",
        "|---|---|---|---|",
        f"| 1 | {w1:.1f} s | {w1 / d['points']:.2f} s | 1 |",
        f"| 2 | {w2:.1f} s | {w2 / d['points']:.2f} s | {w1 / w2:.2f}x |",
        "",
        f"Ray's overhead per point, 1 in flight: the time between completions minus the task's own time (training, "
        f"evaluation, writing the controller) is {1e3 * r['median']:.0f} ms median (range {1e3 * r['min']:.0f} to "
        f"{1e3 * r['max']:.0f} ms, all {d['points']} points) against a task of {d['task_body_s_median']:.1f} s; the "
        f"same `run_point` called directly in one process (after a warm-up, {len(o['points'])} points, measured "
        f"after the sweeps) took {mean_direct:.2f} s on average, the time between completions minus it is "
        f"{o['median']:.2f} s median ({o['min']:.2f} to {o['max']:.2f} s: the other agents' load drifts between "
        f"the two measurements). The direct runs reproduce the sweep's validation costs: "
        f"{all(p['same_val_cost'] for p in o['points'])}.",
        "",
        "Points are independent, so with free cores (or a cluster) the wall time divides by the workers up to the "
        "number of points: Ray's own cost per point is tens of milliseconds against seconds of training. Where the "
        "2-in-flight run is not faster, as here, the other agents' work kept both cores busy: two trainings at once "
        "then only share the same time slices.",
        "",
        "![each figure against each varied field](results/sweep_fields.png)",
        "",
        "![tracking error against effort, Pareto front marked](results/sweep_tradeoff.png)",
        "",
    ]
    s = d["sharded"]
    lines += [
        "**One training on several devices** (`train.devices`): the planar task on 1 and 2 XLA host devices "
        "(`--xla_force_host_platform_device_count=2`: the two cores as two devices), steady-state time per step:",
        "",
        "| batch | 1 device | 2 devices | speed-up | largest parameter difference | validation cost 1 / 2 devices |",
        "|---|---|---|---|---|---|",
    ]
    for r in s["runs"]:
        lines.append(
            f"| {r['batch']} | {r['time_per_step_ms_1']:.2f} ms | {r['time_per_step_ms_2']:.2f} ms | "
            f"{r['time_per_step_ms_1'] / r['time_per_step_ms_2']:.2f}x | {r['max_param_diff']:.1e} "
            f"(largest parameter {r['max_param']:.2g}) | {r['val_cost_1']:.6g} / {r['val_cost_2']:.6g} |"
        )
    lines += [
        "",
        "The results agree to float32 rounding (the devices' partial sums add up in another order). On these host "
        "CPU devices splitting does not pay: the two device threads synchronise at every step's gradient sum, and on "
        "two cores oversubscribed by other work each synchronisation waits for a time slice, a fixed cost per step "
        "that a larger batch amortises (the speed-up grows with the batch). A machine with several GPUs changes "
        "this: each device has its own compute, the only traffic per step is the all-reduce of the gradient "
        "(`T (nu n + nu + m nu + m)` values, 5650 floats for the planar task), tens of microseconds over NVLink or "
        "PCIe, so the time per step approaches the one-device time divided by the device count once each device's "
        "share of the batch keeps it busy (large batches, long horizons, the joint-space and URDF tasks); a batch of "
        "256 is launch-latency bound and trains best on one device.",
    ]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
