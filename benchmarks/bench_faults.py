"""Reliability benchmark: tracking under faults, delay-aware training, and a long soak.

For the planar task (``configs/planar_track.toml``) every fault scenario runs on
the same target motions and seeds as the fault-free run; each row reports the
tracking error, its degradation against the fault-free run, joint-limit
violations and whether the loop stayed stable (all states finite, and, once the
target is held still for 2 s after the run, the end effector within 10 mm of
the target's nearest reachable point). The soak
runs the loop for a million control steps in constant memory.

    python benchmarks/bench_faults.py            # full (a few minutes)
    python benchmarks/bench_faults.py --quick    # small budgets, short soak
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_result  # noqa: E402
from rhnc.analysis.bench import closed_loop_cost  # noqa: E402
from rhnc.arms import planar_arm  # noqa: E402
from rhnc.config import load_config, with_overrides  # noqa: E402
from rhnc.online.loop import Loop, simulate  # noqa: E402
from rhnc.online.targets import generate_motion  # noqa: E402
from rhnc.policy.runtime import Controller  # noqa: E402
from rhnc.problems.cartesian import build_problem  # noqa: E402
from rhnc.training.trainer import train  # noqa: E402

CONFIG = Path(__file__).resolve().parent.parent / "configs" / "planar_track.toml"
MOTIONS = ("random_accel", "turns", "lissajous")
DELAY_MOTIONS = ("jumps", "turns", "lissajous")  # reaching after a jump is where a delay shows most
STABLE_ERROR_M = 0.01
SETTLE_S = 2.0


def controller_for(cfg, steps: int):
    return Controller.from_trained(train(with_overrides(cfg, {"train.steps": steps})))


def run_scenario(ctrl, cfg, arm, seeds, *, motions=MOTIONS, center=None, radius=None, q0=None):
    """Mean metrics over motions and seeds; ``stable`` only if every run is.

    Each run is followed by ``SETTLE_S`` seconds with the target held still:
    the loop is stable if every state stayed finite and the end effector has
    settled, by the end, within ``STABLE_ERROR_M`` of the nearest reachable
    point of the target. The other figures cover the moving part only.
    """
    rows = []
    dt = cfg.dynamics.dt
    problem = build_problem(cfg)
    for kind in motions:
        for seed in seeds:
            target = generate_motion(
                kind,
                10.0,
                dt,
                seed,
                arm.workspace_center if center is None else center,
                arm.workspace_radius if radius is None else radius,
                cfg.track.target_speed,
            )
            moving = len(target)
            held = np.vstack([target, np.tile(target[-1], (int(round(SETTLE_S / dt)), 1))])
            run = simulate(ctrl, arm, cfg, held, seed=seed, q0=q0)
            reach = np.array([arm.project_reachable(p) for p in run.target])
            err_r = np.linalg.norm(reach - run.ee, axis=1)
            err = np.linalg.norm(run.target - run.ee, axis=1)[:moving]
            rows.append(
                {
                    "closed_loop_cost": closed_loop_cost(run, problem, arm),
                    "rms_error_m": float(np.sqrt(np.mean(err**2))),
                    "max_error_m": float(err.max()),
                    "rms_error_reachable_m": float(np.sqrt(np.mean(err_r[:moving] ** 2))),
                    "effort": float(dt * np.sum(run.u[: moving - 1] ** 2)),
                    "joint_limit_violations": run.joint_limit_violations,
                    "stable": bool(
                        np.all(np.isfinite(run.ee)) and np.all(np.isfinite(run.u)) and err_r[-1] < STABLE_ERROR_M
                    ),
                }
            )
    out = {
        k: float(np.mean([r[k] for r in rows]))
        for k in ("rms_error_m", "rms_error_reachable_m", "effort", "closed_loop_cost")
    }
    out["max_error_m"] = float(max(r["max_error_m"] for r in rows))
    out["joint_limit_violations"] = int(sum(r["joint_limit_violations"] for r in rows))
    out["stable"] = all(r["stable"] for r in rows)
    out["runs"] = len(rows)
    return out


def soak(ctrl, cfg, arm, steps: int, window: int) -> dict:
    """A long run on a moving target: memory, estimator and integrator drift, time per step, per window."""
    loop = Loop(ctrl, arm, with_overrides(cfg, {"faults.dropout": 0.1}), seed=5)
    rng = np.random.default_rng(6)
    c, r = arm.workspace_center, arm.workspace_radius
    w = 2 * np.pi * np.array([0.11, 0.17])

    def rss_mb() -> float:
        return int(Path("/proc/self/statm").read_text().split()[1]) * 4096 / 2**20

    windows = []
    acc = {"err": 0.0, "est": 0.0, "xdot": 0.0}
    tic = time.perf_counter()
    for k in range(steps):
        truth = c + r / np.sqrt(2) * np.sin(w * loop.time + np.array([0.0, 1.0]))
        meas = truth + 0.002 * rng.normal(size=2)
        p = loop.step(meas).ee
        acc["err"] += float(np.sum((truth - p) ** 2))
        acc["est"] += float(np.sum((loop.estimator.s[0] - truth) ** 2))
        acc["xdot"] += float(np.sum((loop.xdot - arm.jacob0(loop.plant.q) @ loop.plant.qd) ** 2))
        if (k + 1) % window == 0:
            now = time.perf_counter()
            windows.append(
                {
                    "step": k + 1,
                    "us_per_step": 1e6 * (now - tic) / window,
                    "rss_mb": rss_mb(),
                    "rms_error_m": np.sqrt(acc["err"] / window),
                    "estimator_rms_m": np.sqrt(acc["est"] / window),
                    "xdot_mismatch_rms": np.sqrt(acc["xdot"] / window),
                }
            )
            acc = {key: 0.0 for key in acc}
            tic = now
    return {
        "steps": steps,
        "window": window,
        "windows": windows,
        "time_s": float(loop.time),
        "joint_limit_violations": int(loop.plant.violations),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small budgets and a short soak")
    ap.add_argument("--soak-steps", type=int, default=None, help="soak length (default 1,000,000; quick 20,000)")
    args = ap.parse_args()
    steps = 600 if args.quick else 3000
    seeds = (0,) if args.quick else (0, 1)
    soak_steps = args.soak_steps or (20_000 if args.quick else 1_000_000)
    base = load_config(CONFIG)
    arm = planar_arm()
    ctrl = controller_for(base, steps)
    near_singular = np.radians([20.0, 10.5])  # elbow 0.5 deg from its limit, sin(q2) = 0.18

    scenarios = [
        ("fault-free", {}, {}),
        ("measurement noise 5 mm", {"track.measurement_noise": 0.005}, {}),
        ("measurement noise 10 mm", {"track.measurement_noise": 0.01}, {}),
        ("dropped measurements 10%", {"faults.dropout": 0.1}, {}),
        ("dropped measurements 30%", {"faults.dropout": 0.3}, {}),
        ("servo lag 3x the model", {"faults.servo_tau_scale": 3.0}, {}),
        ("servo lag 0.25x the model", {"faults.servo_tau_scale": 0.25}, {}),
        ("control period jitter 20%", {"faults.jitter": 0.2}, {}),
        ("plant gain +20%", {"faults.gain_error": 0.2}, {}),
        ("plant gain -20%", {"faults.gain_error": -0.2}, {}),
        ("sudden target jumps", {}, {"motions": ("jumps",)}),
        ("targets partly out of reach", {}, {"center": np.array([0.2, 0.15]), "radius": 0.2}),
        ("start near singular (elbow 10.5 deg)", {}, {"q0": near_singular}),
    ]
    table = {}
    for name, over, kw in scenarios:
        table[name] = run_scenario(ctrl, with_overrides(base, over), arm, seeds, **kw)
        print(f"{name:40s} RMS {1e3 * table[name]['rms_error_m']:6.2f} mm  stable {table[name]['stable']}")
    delays = {0: {"unaware": run_scenario(ctrl, base, arm, seeds, motions=DELAY_MOTIONS)}}
    for d in (1, 3, 5):
        plant = with_overrides(base, {"plant.delay_steps": d})
        aware = controller_for(with_overrides(plant, {"dynamics.delay_steps": d}), steps)
        delays[d] = {
            "unaware": run_scenario(ctrl, plant, arm, seeds, motions=DELAY_MOTIONS),
            "aware": run_scenario(
                aware, with_overrides(plant, {"dynamics.delay_steps": d}), arm, seeds, motions=DELAY_MOTIONS
            ),
        }
        print(
            f"delay {d}: unaware {1e3 * delays[d]['unaware']['rms_error_m']:.2f} mm, "
            f"aware {1e3 * delays[d]['aware']['rms_error_m']:.2f} mm"
        )
    soak_res = soak(ctrl, base, arm, soak_steps, max(soak_steps // 10, 1))

    free = table["fault-free"]["rms_error_m"]
    lines = [
        "## Reliability: faults, delay-aware training, soak (issue 7)\n",
        f"Planar task, {steps} training steps; each scenario runs {', '.join(MOTIONS)} (10 s, seeds "
        f"{', '.join(map(str, seeds))}) unless it names its own motion; the faults are injected in the plant and "
        f"the measurements and not told to the controller. *Degradation* is the RMS error over the fault-free "
        f"run's ({1e3 * free:.2f} mm, including the first reach from the home posture); *RMS to reachable* "
        f"measures the error to the nearest reachable point of the target; *stable*: in every run, all states "
        f"finite and, after the target is then held still for {SETTLE_S:.0f} s, the end effector within "
        f"{1e3 * STABLE_ERROR_M:.0f} mm of its nearest reachable point.\n",
        "| fault | RMS error | degradation | RMS to reachable | max error | joint-limit violations | stable |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, m in table.items():
        lines.append(
            f"| {name} | {1e3 * m['rms_error_m']:.2f} mm | {m['rms_error_m'] / free:.2f}x | "
            f"{1e3 * m['rms_error_reachable_m']:.2f} mm | {1e3 * m['max_error_m']:.1f} mm | "
            f"{m['joint_limit_violations']} | {'yes' if m['stable'] else 'NO'} |"
        )
    free_d = delays[0]["unaware"]["rms_error_m"]
    lines += [
        "",
        f"**Actuation delay**, with and without delay-aware training (motions {', '.join(DELAY_MOTIONS)}; "
        f"degradation against the fault-free run on the same motions, {1e3 * free_d:.2f} mm). *Cost* is the "
        f"closed-loop cost of the NMPC comparison (`rhnc.analysis.bench.closed_loop_cost`: the task's eq. (2) stage "
        f"cost accumulated on the true error states, here over the run and its settling phase; mean per run), "
        f"the figure the training minimises:\n",
        "| fault | RMS error | degradation | cost | max error | joint-limit violations | stable |",
        "|---|---|---|---|---|---|---|",
    ]
    for d, pair in delays.items():
        if d == 0:
            continue
        for kind in ("unaware", "aware"):
            m = pair[kind]
            lines.append(
                f"| actuation delay {d} step{'s' if d > 1 else ''}, {'delay-aware training' if kind == 'aware' else 'trained without delay'} | "
                f"{1e3 * m['rms_error_m']:.2f} mm | {m['rms_error_m'] / free_d:.2f}x | {m['closed_loop_cost']:.3f} | "
                f"{1e3 * m['max_error_m']:.1f} mm | {m['joint_limit_violations']} | {'yes' if m['stable'] else 'NO'} |"
            )
    ws = soak_res["windows"]
    lines += [
        "",
        f"**Soak**: {soak_res['steps']:,} control steps ({soak_res['time_s'] / 3600:.1f} h of simulated time) on a "
        f"Lissajous target with 2 mm noise and 10% dropped measurements; per window of {soak_res['window']:,} steps:\n",
        "| steps | time per step (whole loop) | resident memory | RMS tracking error | estimator RMS error | Cartesian command vs joints RMS |",
        "|---|---|---|---|---|---|",
    ]
    for wdw in ws:
        lines.append(
            f"| {wdw['step']:,} | {wdw['us_per_step']:.1f} us | {wdw['rss_mb']:.1f} MB | {1e3 * wdw['rms_error_m']:.2f} mm | "
            f"{1e3 * wdw['estimator_rms_m']:.2f} mm | {1e3 * wdw['xdot_mismatch_rms']:.2f} mm/s |"
        )
    lines.append(f"\nJoint-limit violations over the soak: {soak_res['joint_limit_violations']}.")
    data = {
        "quick": args.quick,
        "training_steps": steps,
        "seeds": list(seeds),
        "scenarios": table,
        "delays": {str(k): v for k, v in delays.items()},
        "soak": soak_res,
    }
    print(write_result("faults", data, "\n".join(lines)))


if __name__ == "__main__":
    main()
