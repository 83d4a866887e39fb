"""Human-speed tracking: the target predictors in closed loop, the weight trade-off, the estimator's tuning.

On smooth motions at human speeds (a figure-eight of amplitudes 5 cm and 3 cm at 0.3 Hz, peak speed 0.11 m/s;
Lissajous curves at 0.15 m/s; smooth random sums of sinusoids within 0.15 m/s and 0.5 m/s^2) and on jumps, on the
kinematic plant:

1. **Predictors**: networks trained on the shipped tasks with the `hold`, `constant_velocity` and
   `constant_acceleration` predictors (each with its estimator), and the previous shipped task, in closed loop:
   RMS error after the first second, the largest distance of the end effector from the target's path after the
   first second (overshoot at the turns), effort `dt sum |u|^2` and the closed-loop cost.
2. **Trade-off**: the stage position weight swept with the task's Riccati law (the optimum the networks learn,
   clipped to the bound) for each predictor: tracking RMS against effort; the shipped weight marked.
3. **Estimator**: the constant-acceleration Kalman filter's jerk noise swept (Riccati law, with and without
   0.5 mm measurement noise), and its steady-state gains and lags for the shipped setting.
4. **Figure**: the figure-eight tracked by the previous and the shipped controller (path and error over time).

    python benchmarks/bench_track.py            # about 8 minutes on 2 shared cores (trains 6 networks)
    python benchmarks/bench_track.py --quick    # short training
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import RESULTS, write_result  # noqa: E402
from rhnc.analysis.bench import closed_loop_cost  # noqa: E402
from rhnc.analysis.plots import save_figure  # noqa: E402
from rhnc.baselines.lq import lq_from_problem  # noqa: E402
from rhnc.config import load_config, with_overrides  # noqa: E402
from rhnc.factory import arm_for  # noqa: E402
from rhnc.online.estimate import ca_latency, ca_steady_gains  # noqa: E402
from rhnc.online.loop import simulate  # noqa: E402
from rhnc.online.targets import generate_motion  # noqa: E402
from rhnc.problems.cartesian import build_problem  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
TASKS = {"planar_track": ROOT / "configs" / "planar_track.toml", "icub_track": ROOT / "configs" / "icub_track.toml"}
# The tracking task as shipped before the re-tune (both arms): effort-heavy weights, constant-velocity prediction.
PREVIOUS = {
    "cost.q_pos": 1.0,
    "cost.q_vel": 0.01,
    "cost.terminal_pos": 10.0,
    "cost.terminal_vel": 0.5,
    "dynamics.predictor": "constant_velocity",
    "estimator.kind": "kalman",
    "estimator.accel_std": 3.0,
    "estimator.meas_std": 0.002,
    "train.steps": 3000,
}
PREDICTORS = {
    "hold": {"dynamics.predictor": "hold", "estimator.kind": "kalman"},
    "constant_velocity": {"dynamics.predictor": "constant_velocity", "estimator.kind": "kalman"},
    "constant_acceleration": {},
}
Q_POS = (1.0, 3.0, 10.0, 30.0, 100.0, 300.0, 1000.0)
JERK = (3.0, 10.0, 30.0, 100.0, 300.0, 1000.0)
GOALS = {"rms_mm": 5.0, "overshoot_mm": 3.0}


def figure_eight(center, duration: float, dt: float, amplitude=(0.05, 0.03), freq: float = 0.3) -> np.ndarray:
    """Positions ``(K+1, nc)`` of a figure-eight in the first two axes about ``center``."""
    t = dt * np.arange(round(duration / dt) + 1)
    w = 2.0 * np.pi * freq
    out = np.tile(np.asarray(center, float), (len(t), 1))
    out[:, 0] += amplitude[0] * np.sin(w * t)
    out[:, 1] += amplitude[1] * np.sin(2.0 * w * t)
    return out


def smooth_random(
    center, radius: float, duration: float, dt: float, seed: int, speed: float = 0.15, accel: float = 0.5
) -> np.ndarray:
    """A smooth random motion: per axis three sinusoids of 0.1-0.5 Hz, scaled within ``speed``, ``accel`` and
    ``radius``."""
    rng = np.random.default_rng(seed)
    t = dt * np.arange(round(duration / dt) + 1)
    nc = len(center)
    f = rng.uniform(0.1, 0.5, (3, nc))
    ph = rng.uniform(0, 2 * np.pi, (3, nc))
    p = np.sum(np.sin(2 * np.pi * f[:, None, :] * t[None, :, None] + ph[:, None, :]), axis=0)
    v = np.gradient(p, dt, axis=0)
    a = np.gradient(v, dt, axis=0)
    scale = min(
        radius / (np.sqrt(nc) * np.abs(p).max()),
        speed / np.linalg.norm(v, axis=1).max(),
        accel / np.linalg.norm(a, axis=1).max(),
    )
    return np.asarray(center, float) + scale * p


def motions(arm, cfg, duration: float) -> dict:
    dt, c, r = cfg.dynamics.dt, arm.workspace_center, arm.workspace_radius
    out = {"figure_eight": figure_eight(c, duration, dt)}
    for seed in (0, 1):
        out[f"lissajous_{seed}"] = generate_motion("lissajous", duration, dt, seed, c, r, 0.15)
        out[f"smooth_random_{seed}"] = smooth_random(c, r, duration, dt, seed)
    out["jumps"] = generate_motion("jumps", duration, dt, 0, c, r, 0.15)
    return out


def path_deviation(run, settle: float = 1.0) -> float:
    """Largest distance [m] of the end effector from the target's path (the polyline of all its samples), after
    ``settle`` seconds."""
    a, b = run.target[:-1], run.target[1:]
    d = b - a
    L2 = np.maximum(np.sum(d * d, axis=1), 1e-18)
    worst = 0.0
    for p in run.ee[run.t - run.t[0] >= settle]:
        s = np.clip(np.sum((p - a) * d, axis=1) / L2, 0.0, 1.0)
        worst = max(worst, float(np.min(np.linalg.norm(a + s[:, None] * d - p, axis=1))))
    return worst


def run_metrics(run, problem, arm) -> dict:
    m = run.metrics
    settled = (run.t - run.t[0] >= 1.0)[:-1]
    return {
        "rms_mm": 1e3 * m["rms_error_after_1s_m"],
        "max_mm": 1e3 * m["max_error_m"],
        "overshoot_mm": 1e3 * path_deviation(run),
        "effort": m["effort"],
        "effort_after_1s": float(run.dt * np.sum(run.u[:-1][settled] ** 2)),
        "cost": closed_loop_cost(run, problem, arm),
    }


class RiccatiLaw:
    """``u = clip(-K_0 x, -U, U)``: the task's linear-quadratic optimum, the law the networks approximate."""

    def __init__(self, problem):
        self.K, self.u_max = lq_from_problem(problem).K[0], problem.u_max

    def control(self, x, stage: int = 0):
        return np.clip(-self.K @ np.asarray(x, float), -self.u_max, self.u_max)


def trained(cfg, steps: int | None):
    from rhnc.policy.runtime import Controller
    from rhnc.training.trainer import train

    if steps is not None:
        cfg = with_overrides(cfg, {"train.steps": steps, "train.eval_every": steps, "train.validation": 512})
    return Controller.from_trained(train(cfg))


def closed_loops(controller, cfg, arm, targets: dict) -> dict:
    problem = build_problem(cfg, arm)
    out = {}
    for name, target in targets.items():
        run = simulate(controller, arm, cfg, target)
        out[name] = run_metrics(run, problem, arm)
        out[name]["run"] = run
    return out


def smooth_summary(rows: dict) -> dict:
    smooth = [v for k, v in rows.items() if k != "jumps"]
    return {
        "rms_mm_mean": float(np.mean([v["rms_mm"] for v in smooth])),
        "rms_mm_max": float(np.max([v["rms_mm"] for v in smooth])),
        "overshoot_mm_max": float(np.max([v["overshoot_mm"] for v in smooth])),
        "effort_mean": float(np.mean([v["effort"] for v in smooth])),
        "effort_after_1s_mean": float(np.mean([v["effort_after_1s"] for v in smooth])),
        "cost_total": float(np.sum([v["cost"] for v in smooth])),
        "jumps_effort": rows["jumps"]["effort"],
        "jumps_rms_mm": rows["jumps"]["rms_mm"],
    }


def strip(rows: dict) -> dict:
    return {k: {kk: vv for kk, vv in v.items() if kk != "run"} for k, v in rows.items()}


def plot_tradeoff(sweep: dict, chosen: float, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.2))
    for pred, rows in sweep.items():
        e = [r["effort_after_1s_mean"] for r in rows]
        s = [r["rms_mm_mean"] for r in rows]
        ax.plot(e, s, "o-", label=pred)
        for r in rows:
            ax.annotate(
                f"{r['q_pos']:g}",
                (r["effort_after_1s_mean"], r["rms_mm_mean"]),
                fontsize=7,
                textcoords="offset points",
                xytext=(3, 3),
            )
        if pred == "constant_acceleration":
            best = next(r for r in rows if r["q_pos"] == chosen)
            ax.plot(
                best["effort_after_1s_mean"], best["rms_mm_mean"], "r*", ms=14, label=f"shipped (q_pos = {chosen:g})"
            )
    ax.axhline(GOALS["rms_mm"], color="gray", ls=":", lw=1)
    ax.set_yscale("log")
    ax.set_xlabel("effort dt sum |u|^2 after the first second [(m/s^2)^2 s]")
    ax.set_ylabel("RMS error after 1 s [mm]")
    ax.set_title("planar_track, Riccati law, smooth motions: q_pos swept")
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def plot_figure_eight(old, new, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2))
    a.plot(1e3 * old.target[:, 0], 1e3 * old.target[:, 1], "k-", lw=2.5, alpha=0.3, label="target")
    for run, label in ((old, "previous task"), (new, "shipped task")):
        k = run.t >= 1.0
        a.plot(1e3 * run.ee[k, 0], 1e3 * run.ee[k, 1], lw=1, label=label)
        b.plot(run.t, 1e3 * np.linalg.norm(run.ee - run.target, axis=1), lw=1, label=label)
    a.set_aspect("equal")
    a.set_xlabel("x [mm]")
    a.set_ylabel("y [mm]")
    a.set_title("figure-eight 5 x 3 cm amplitude, 0.3 Hz: path after 1 s")
    a.legend(fontsize=8)
    b.set_xlabel("t [s]")
    b.set_ylabel("|error| [mm]")
    b.set_yscale("log")
    b.set_title("tracking error")
    b.legend(fontsize=8)
    return save_figure(fig, path)


def nmpc_ratios() -> dict | None:
    """Closed-loop cost ratios neural / NMPC per task from ``results/nmpc.json`` (None if it has not run)."""
    import json

    path = RESULTS / "nmpc.json"
    if not path.is_file():
        return None
    tasks = json.loads(path.read_text()).get("tasks") or {}
    return {
        t: {"ratio": r["closed_loop_cost_ratio"], **{k: r["closed_loop_cost_ratio_runs"][k] for k in ("min", "max")}}
        for t, r in tasks.items()
    }


def section(d: dict) -> str:
    md = [
        "### Human-speed tracking\n",
        (
            "Kinematic plant, 10 s runs, smooth motions (a figure-eight of amplitudes 5 cm and 3 cm at 0.3 Hz, peak "
            "speed 0.11 m/s; two Lissajous curves at 0.15 m/s; two smooth random motions within 0.15 m/s and "
            "0.5 m/s^2) and a jumping target. RMS: error after the first second, mean over the smooth motions "
            "(worst in brackets); overshoot: the largest distance of the end effector from the target's path after the "
            "first second, worst smooth motion; effort: `dt sum |u|^2` [(m/s^2)^2 s] after the first second and over "
            "the whole run (with the start, the arm at home and the target elsewhere), mean over the smooth motions. "
            f"Goals: RMS under {GOALS['rms_mm']:g} mm, overshoot under {GOALS['overshoot_mm']:g} mm.\n"
        ),
        "| task | controller | RMS [mm] | overshoot [mm] | effort after 1 s | effort, whole run | jumps: RMS [mm], effort |",
        "|---|---|---|---|---|---|---|",
    ]
    for task, rows in d["predictors"].items():
        for name, r in rows.items():
            s = r["summary"]
            md.append(
                f"| {task} | {name} | {s['rms_mm_mean']:.2f} ({s['rms_mm_max']:.2f}) | "
                f"{s['overshoot_mm_max']:.2f} | {s['effort_after_1s_mean']:.3g} | {s['effort_mean']:.3g} | "
                f"{s['jumps_rms_mm']:.1f}, {s['jumps_effort']:.3g} |"
            )
    nm = d.get("nmpc")
    if nm:
        md += [
            "",
            "**Against online NMPC with the same predictor** (`benchmarks/results/nmpc.json`, written by "
            "`bench_nmpc.py` in its own run on the shipped tasks; closed-loop cost of the network over NMPC's, "
            "summed over 5 motions x 3 seeds): "
            + "; ".join(f"{t} {r['ratio']:.3f} (per run {r['min']:.3f}..{r['max']:.3f})" for t, r in nm.items())
            + ".",
        ]
    md += [
        "",
        (
            "Networks trained with each task's budget (`previous`: the task as shipped before, constant-velocity "
            "prediction with effort-heavy weights `q_pos = 1`; the others: the shipped weights with that predictor "
            "and its estimator)."
        ),
        "",
    ]
    md += [
        "![figure-eight](results/track_figure_eight.png)",
        "",
        (
            "**Trade-off** (planar, the task's Riccati law clipped to the bound, i.e. the optimum the networks learn; "
            "smooth motions; `q_pos` swept with the other weights as shipped; cells: RMS, effort after 1 s):"
        ),
        "",
        "![trade-off](results/track_tradeoff.png)",
        "",
        "| predictor | " + " | ".join(f"q_pos {q:g}" for q in Q_POS) + " |",
        "|---|" + "---|" * len(Q_POS),
    ]
    for pred, rows in d["tradeoff"].items():
        md.append(
            f"| {pred} | "
            + " | ".join(f"{r['rms_mm_mean']:.2f} mm, {r['effort_after_1s_mean']:.3g}" for r in rows)
            + " |"
        )
    e = d["estimator"]
    noisy = {r["jerk_std"]: r for r in e["sweep"]["0.5 mm"]}
    best = min(noisy.values(), key=lambda r: r["rms_mm_mean"])
    md += [
        "",
        (
            f"**Estimator**: `kalman_ca`, the Kalman filter on a constant-acceleration model (discrete Wiener "
            f"process acceleration), assumed measurement noise {1e3 * e['meas_std']:g} mm, tuned by its jerk noise "
            "(planar, Riccati law, constant-acceleration predictor, smooth motions, without and with 0.5 mm of "
            "measurement noise): lower values lag, higher ones pass the noise into the acceleration estimate. With "
            f"noise the RMS is lowest at {best['jerk_std']:g} m/s^3 ({best['rms_mm_mean']:.2f} mm, effort "
            f"{best['effort_after_1s_mean']:.3g}); the shipped {e['jerk_std']:g} gives "
            f"{noisy[e['jerk_std']]['rms_mm_mean']:.2f} mm at {noisy[e['jerk_std']]['effort_after_1s_mean']:.3g}. "
            "Measurement noise is what makes the effort grow with the tight position weight (the shipped setting "
            "assumes a clean position measurement): with a noisy sensor lower `jerk_std` (the smallest swept, "
            f"{min(noisy):g}, gives {noisy[min(noisy)]['rms_mm_mean']:.2f} mm at "
            f"{noisy[min(noisy)]['effort_after_1s_mean']:.3g}) and `q_pos`."
        ),
        "",
        "| jerk_std [m/s^3] | " + " | ".join(f"{j:g}" for j in JERK) + " |",
        "|---|" + "---|" * len(JERK),
    ]
    for noise, rows in e["sweep"].items():
        md.append(f"| RMS [mm], noise {noise} | " + " | ".join(f"{r['rms_mm_mean']:.2f}" for r in rows) + " |")
        md.append(
            f"| effort after 1 s, noise {noise} | "
            + " | ".join(f"{r['effort_after_1s_mean']:.3g}" for r in rows)
            + " |"
        )
    g, lag = e["gains"], e["latency_ms"]
    md += [
        "",
        f"Shipped: jerk_std = {e['jerk_std']:g} m/s^3, steady-state gains alpha = {g[0]:.3f}, "
        f"beta = {g[1] * d['dt']:.3f}, gamma = {g[2] * d['dt'] ** 2:.4f}; lag of the position, velocity and "
        "acceleration estimates behind a sinusoid: "
        + "; ".join(f"{float(f):g} Hz: {v[0]:.1f}, {v[1]:.1f}, {v[2]:.1f} ms" for f, v in lag.items())
        + " (negative: ahead).",
    ]
    return "\n".join(md)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="short training, planar only")
    ap.add_argument("--from-json", action="store_true", help="rebuild results/track.md from results/track.json")
    args = ap.parse_args()
    if args.from_json:
        import json

        data = json.loads((RESULTS / "track.json").read_text())  # the run's own machine and command are kept
        data["nmpc"] = nmpc_ratios()
        write_result("track", {k: v for k, v in data.items() if k != "benchmark"}, section(data))
        return
    steps = 300 if args.quick else None
    duration = 10.0
    data: dict = {"quick": args.quick, "predictors": {}}
    figure_runs = {}
    for task, path in TASKS.items():
        if args.quick and task != "planar_track":
            continue
        cfg = load_config(path)
        arm = arm_for(cfg)
        targets = motions(arm, cfg, duration)
        rows = {}
        variants = {"previous": with_overrides(cfg, PREVIOUS)}
        variants.update(
            {p: with_overrides(cfg, o) for p, o in PREDICTORS.items()}
            if task == "planar_track"
            else {"constant_acceleration": cfg}
        )
        for name, c in variants.items():
            print(f"{task}: training {name}", flush=True)
            res = closed_loops(trained(c, steps), c, arm, targets)
            if task == "planar_track" and name in ("previous", "constant_acceleration"):
                figure_runs[name] = res["figure_eight"]["run"]
            rows[name] = {"summary": smooth_summary(res), "runs": strip(res)}
            print(f"  {rows[name]['summary']}", flush=True)
        data["predictors"][task] = rows

    cfg = load_config(TASKS["planar_track"])
    arm = arm_for(cfg)
    targets = {k: v for k, v in motions(arm, cfg, duration).items()}
    data["tradeoff"], data["chosen_q_pos"] = {}, cfg.cost.q_pos
    for pred, over in PREDICTORS.items():
        rows = []
        for q in Q_POS:
            c = with_overrides(cfg, {**over, "cost.q_pos": q})
            res = closed_loops(RiccatiLaw(build_problem(c, arm)), c, arm, targets)
            rows.append({"q_pos": q, **smooth_summary(res)})
        data["tradeoff"][pred] = rows
    sweep = {}
    for noise in (0.0, 0.0005):
        rows = []
        for j in JERK:
            c = with_overrides(cfg, {"estimator.jerk_std": j, "track.measurement_noise": noise})
            res = closed_loops(RiccatiLaw(build_problem(c, arm)), c, arm, targets)
            rows.append({"jerk_std": j, **smooth_summary(res)})
        sweep[f"{1e3 * noise:g} mm"] = rows
    e = cfg.estimator
    data["nmpc"] = nmpc_ratios()
    data["dt"] = cfg.dynamics.dt
    data["estimator"] = {
        "jerk_std": e.jerk_std,
        "meas_std": e.meas_std,
        "sweep": sweep,
        "gains": ca_steady_gains(cfg.dynamics.dt, e.jerk_std, e.meas_std).tolist(),
        "latency_ms": {
            f: (1e3 * ca_latency(cfg.dynamics.dt, e.jerk_std, e.meas_std, f)).tolist() for f in (0.3, 1.0, 2.0)
        },
    }
    figs = [plot_tradeoff(data["tradeoff"], cfg.cost.q_pos, RESULTS / "track_tradeoff.png")]
    if len(figure_runs) == 2:
        figs.append(
            plot_figure_eight(
                figure_runs["previous"], figure_runs["constant_acceleration"], RESULTS / "track_figure_eight.png"
            )
        )
    data["figures"] = [str(p.relative_to(ROOT)) for p in figs]
    write_result("track", data, section(data))
    print(section(data))


if __name__ == "__main__":
    main()
