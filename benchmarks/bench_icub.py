"""iCub benchmark: reaching success over random reachable targets, tracking per motion on both plants,
joint-limit and cable-constraint violations, joint speeds near singular configurations.

Trains ``configs/icub_track.toml`` (palm end effector), then:

- reaching: targets at the end effector of joint configurations drawn uniformly
  over the feasible set (limits and cable constraints), each reached from the
  home posture at rest, 4 s runs; success = within 5 mm at t = 3 s (also reported
  at 2 s and 4 s); time to 5 mm = the time after which the error stays within 5 mm; on the kinematic and
  the MuJoCo plant;
- tracking: every target motion, 3 seeds, 10 s, on both plants;
- violations: steps with a joint beyond its limit (plant count) and recorded
  configurations breaking a cable constraint, over every run;
- singular configurations: the feasible configurations with the smallest
  Jacobian singular value (palm and wrist end effectors), a 0.2 m/s command
  along the lost direction through the resolved-rate map and a closed-loop
  reach along it: the largest joint speed, against the undamped pseudo-inverse.

Writes ``benchmarks/results/icub.json`` and ``icub.md`` and rebuilds ``benchmarks/RESULTS.md``.

    python benchmarks/bench_icub.py            # 1000 reaching targets per plant (about 8 minutes on 2 cores)
    python benchmarks/bench_icub.py --quick    # 100 targets, short training (about a minute)
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_result  # noqa: E402
from rhnc.arms import icub_left_arm  # noqa: E402
from rhnc.arms.resolved_rate import JointConstraints, constraint_velocity_bounds, resolved_rate  # noqa: E402
from rhnc.config import load_config, with_overrides  # noqa: E402
from rhnc.online.loop import LIMIT_MARGIN, simulate  # noqa: E402
from rhnc.online.targets import MOTIONS, target_trajectory  # noqa: E402
from rhnc.plants.kinematic import make_plant  # noqa: E402
from rhnc.policy.files import save_controller  # noqa: E402
from rhnc.policy.runtime import Controller  # noqa: E402
from rhnc.training.trainer import train  # noqa: E402

CONFIG = Path(__file__).resolve().parent.parent / "configs" / "icub_track.toml"
PLANTS = ("kinematic", "mujoco")
REACH_TIME, REACH_TOL = 3.0, 0.005  # success: within REACH_TOL at REACH_TIME
REACH_RUN, REACH_ALSO = 4.0, (2.0, 4.0)  # runs last REACH_RUN; success also reported at these times


def feasible_configs(arm, count: int, seed: int) -> np.ndarray:
    """``count`` configurations uniform over the feasible set (rejection from the joint box)."""
    rng = np.random.default_rng(seed)
    out = []
    while sum(len(q) for q in out) < count:
        q = rng.uniform(arm.q_min, arm.q_max, (4 * count, arm.n_joints))
        out.append(q[arm.feasible(q)])
    return np.concatenate(out)[:count]


def cable_breaks(arm, q: np.ndarray) -> int:
    """Recorded configurations ``(K, 7)`` outside a coupled (cable) constraint."""
    coupled = JointConstraints.of_arm(arm).violation(q)[:, arm.n_joints :]  # none for an arm without them
    return int(np.sum(coupled.max(1, initial=0.0) > 1e-9))


def reaching(ctrl, arm, cfgs: dict, n: int) -> dict:
    """Reach ``n`` random reachable targets from home on every plant."""
    dt = ctrl.config.dynamics.dt
    K = int(round(REACH_RUN / dt))
    goals = arm.position(feasible_configs(arm, n, seed=7))
    plants = {name: make_plant(arm, cfg) for name, cfg in cfgs.items()}
    at = {t: int(round(t / dt)) for t in (REACH_TIME, *REACH_ALSO)}
    res = {
        name: {"error_m": {t: [] for t in at}, "time_to_5mm_s": [], "violations": 0, "cable_breaks": 0} for name in cfgs
    }
    moved = 0
    for p in goals:
        moved += bool(np.linalg.norm(arm.project_reachable(p) - p) > 1e-6)
        for name, cfg in cfgs.items():
            run = simulate(ctrl, arm, cfg, np.tile(p, (K + 1, 1)), plant=plants[name])
            err = np.linalg.norm(run.target - run.ee, axis=1)
            out = np.nonzero(err > REACH_TOL)[0]
            r = res[name]
            for t, k in at.items():
                r["error_m"][t].append(float(err[k]))
            r["time_to_5mm_s"].append(
                float(run.t[out[-1] + 1]) if len(out) and out[-1] < K else (0.0 if not len(out) else float("nan"))
            )
            r["violations"] += run.joint_limit_violations
            r["cable_breaks"] += cable_breaks(arm, run.q)
    summary = {}
    for name, r in res.items():
        fe, tt = np.array(r["error_m"][REACH_TIME]), np.array(r["time_to_5mm_s"])
        ok = fe <= REACH_TOL
        summary[name] = {
            "targets": int(n),
            "success_rate": float(ok.mean()),
            "failures": int((~ok).sum()),
            **{f"success_rate_at_{t:g}s": float(np.mean(np.array(r["error_m"][t]) <= REACH_TOL)) for t in REACH_ALSO},
            "final_error_median_m": float(np.median(fe)),
            "final_error_p95_m": float(np.percentile(fe, 95)),
            "final_error_max_m": float(fe.max()),
            "time_to_5mm_median_s": float(np.nanmedian(tt)),
            "time_to_5mm_p95_s": float(np.nanpercentile(tt, 95)),
            "joint_limit_violations": int(r["violations"]),
            "cable_constraint_breaks": int(r["cable_breaks"]),
        }
    summary["goals_moved_by_projection"] = int(moved)
    return summary


def tracking(ctrl, arm, cfgs: dict, seeds: int) -> dict:
    """RMS and max errors per target motion (mean over seeds) on every plant."""
    out = {}
    for name, cfg in cfgs.items():
        plant = make_plant(arm, cfg)
        per = {}
        for kind in MOTIONS:
            ms = []
            for seed in range(seeds):
                _, target = target_trajectory(cfg, arm, kind=kind, seed=seed)
                run = simulate(ctrl, arm, cfg, target, plant=plant, seed=seed)
                m = run.metrics
                after = run.t >= 1.0
                m["max_error_after_1s_m"] = float(np.linalg.norm(run.target - run.ee, axis=1)[after].max())
                m["cable_constraint_breaks"] = cable_breaks(arm, run.q)
                ms.append(m)
            per[kind] = {
                k: float(np.mean([m[k] for m in ms]))
                for k in ("rms_error_m", "rms_error_after_1s_m", "max_error_after_1s_m", "step_time_us_median")
            }
            per[kind]["joint_limit_violations"] = int(sum(m["joint_limit_violations"] for m in ms))
            per[kind]["cable_constraint_breaks"] = int(sum(m["cable_constraint_breaks"] for m in ms))
        out[name] = per
    return out


def near_singular(ctrl, cfg, count: int) -> dict:
    """Joint speeds commanded at the feasible configurations nearest a singularity."""
    pc, dt = cfg.plant, cfg.dynamics.dt
    out = {}
    for ee in ("palm", "wrist"):
        arm = icub_left_arm(ee)
        cons = JointConstraints.of_arm(arm)
        qs = feasible_configs(arm, 20000, seed=3)
        smin = np.linalg.svd(arm.jacob0(qs), compute_uv=False)[:, -1]
        worst_dls, worst_pinv, worst_loop, worst_loop_measured = 0.0, 0.0, 0.0, 0.0
        for i in np.argsort(smin)[:count]:
            q = qs[i]
            J = arm.jacob0(q)
            U = np.linalg.svd(J)[0]
            lo, hi = constraint_velocity_bounds(q, np.zeros(7), np.zeros(7), cons, dt, pc.servo_tau, LIMIT_MARGIN)
            for sign in (1.0, -1.0):
                xdot = 0.2 * sign * U[:, -1]
                qd = resolved_rate(J, xdot, lo, hi, G=cons.G, damping=pc.damping, speed_max=pc.joint_speed_max)
                worst_dls = max(worst_dls, float(np.abs(qd).max()))
                worst_pinv = max(worst_pinv, float(np.abs(np.linalg.pinv(J) @ xdot).max()))
                target = np.tile(arm.position(q) + 0.05 * sign * U[:, -1], (int(round(2.0 / dt)) + 1, 1))
                run = simulate(ctrl, arm, cfg, target, q0=q)
                worst_loop_measured = max(worst_loop_measured, float(np.abs(run.qd).max()))
                worst_loop = max(worst_loop, float(np.abs(np.diff(run.q, axis=0)).max() / dt))
        out[ee] = {
            "configurations": int(count),
            "smallest_singular_value": float(np.sort(smin)[0]),
            "largest_of_those_singular_values": float(np.sort(smin)[count - 1]),
            "max_joint_speed_dls_rad_s": worst_dls,
            "max_joint_speed_pinv_rad_s": worst_pinv,
            "max_joint_speed_closed_loop_rad_s": max(worst_loop, worst_loop_measured),
            "joint_speed_limit_rad_s": pc.joint_speed_max,
        }
    return out


def markdown(data: dict) -> str:
    tr, reach, sing = data["training"], data["reaching"], data["singular"]
    lines = [
        "## iCub left arm (7-DOF, 3-D): reaching, tracking on kinematic and MuJoCo plants",
        "",
        f"`configs/icub_track.toml` (palm end effector, order 2, nc = 3, T = {tr['horizon']}, dt = {tr['dt']} s), "
        f"trained {tr['steps']} steps in {tr['wall_time_s']:.1f} s: validation cost {tr['val_cost']:.5g}, "
        f"{100 * tr['gap_to_riccati']:+.2f}% against the Riccati law of the LQ approximation.",
        "",
        f"**Reaching** {reach['kinematic']['targets']} targets at the end effector of joint configurations drawn "
        f"uniformly over the feasible set (limits and cable constraints), each from the home posture at rest; "
        f"success = within {1e3 * REACH_TOL:.0f} mm at t = {REACH_TIME:.0f} s "
        f"({reach['goals_moved_by_projection']} goals were moved by the reachability projection, a local search).",
        "",
        f"| plant | success at {REACH_TIME:g} s | at {REACH_ALSO[0]:g} s / {REACH_ALSO[1]:g} s | error at {REACH_TIME:g} s "
        "median / p95 / max [mm] | time to 5 mm median / p95 [s] | joint-limit violations | cable breaks |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in PLANTS:
        r = reach[name]
        also = " / ".join(f"{100 * r[f'success_rate_at_{t:g}s']:.1f}%" for t in REACH_ALSO)
        lines.append(
            f"| {name} | {100 * r['success_rate']:.1f}% ({r['failures']} fail) | {also} | "
            f"{1e3 * r['final_error_median_m']:.2f} / {1e3 * r['final_error_p95_m']:.2f} / "
            f"{1e3 * r['final_error_max_m']:.1f} | {r['time_to_5mm_median_s']:.2f} / "
            f"{r['time_to_5mm_p95_s']:.2f} | {r['joint_limit_violations']} | {r['cable_constraint_breaks']} |"
        )
    lines += [
        "",
        f"**Tracking** (10 s runs from home, mean over {data['seeds']} seeds; the first second is the "
        "approach from home):",
        "",
        "| motion | plant | RMS [mm] | RMS after 1 s [mm] | max after 1 s [mm] | violations | cable breaks |",
        "|---|---|---|---|---|---|---|",
    ]
    for kind in MOTIONS:
        for name in PLANTS:
            m = data["tracking"][name][kind]
            lines.append(
                f"| {kind} | {name} | {1e3 * m['rms_error_m']:.2f} | {1e3 * m['rms_error_after_1s_m']:.2f} | "
                f"{1e3 * m['max_error_after_1s_m']:.2f} | {m['joint_limit_violations']} | "
                f"{m['cable_constraint_breaks']} |"
            )
    lines += [
        "",
        "**Near singular configurations**: the feasible configurations (of 20000 drawn) with the smallest "
        "Jacobian singular value; a 0.2 m/s command along the lost direction (both signs) through the "
        "resolved-rate map, and a closed-loop reach of 5 cm along it for 2 s:",
        "",
        "| end effector | configurations (s_min range) | max joint speed, DLS + scaling [rad/s] | "
        "undamped pseudo-inverse [rad/s] | closed loop [rad/s] | limit [rad/s] |",
        "|---|---|---|---|---|---|",
    ]
    for ee, s in sing.items():
        lines.append(
            f"| {ee} | {s['configurations']} ({s['smallest_singular_value']:.2g}-"
            f"{s['largest_of_those_singular_values']:.2g} m) | {s['max_joint_speed_dls_rad_s']:.2f} | "
            f"{s['max_joint_speed_pinv_rad_s']:.1f} | {s['max_joint_speed_closed_loop_rad_s']:.2f} | "
            f"{s['joint_speed_limit_rad_s']:.1f} |"
        )
    lines += [
        "",
        f"Total joint-limit violations over every run: **{data['total_joint_limit_violations']}**; "
        f"cable-constraint breaks: **{data['total_cable_breaks']}**. Wall time of the benchmark "
        f"{data['wall_time_s']:.0f} s.",
    ]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="100 reaching targets, 300 training steps, 1 seed")
    ap.add_argument("--targets", type=int, default=None, help="reaching targets per plant (default 1000, quick 100)")
    ap.add_argument("--seeds", type=int, default=None, help="seeds per target motion (default 3, quick 1)")
    args = ap.parse_args()
    t0 = time.perf_counter()
    base = load_config(CONFIG)
    if args.quick:
        base = with_overrides(base, {"train.steps": 300})
    n = args.targets or (100 if args.quick else 1000)
    seeds = args.seeds or (1 if args.quick else 3)
    trained = train(base)
    save_controller(Path(__file__).resolve().parent / "results" / "icub_controller.npz", trained)
    ctrl = Controller.from_trained(trained)
    print(f"trained {trained.steps_done} steps in {trained.wall_time_s:.1f} s", flush=True)
    arm = icub_left_arm(base.task.end_effector)
    cfgs = {name: with_overrides(base, {"plant.model": name}) for name in PLANTS}
    data = {
        "training": {
            "steps": trained.steps_done,
            "wall_time_s": trained.wall_time_s,
            "val_cost": trained.val_cost,
            "reference_cost": trained.reference_cost,
            "horizon": base.dynamics.horizon,
            "dt": base.dynamics.dt,
            "gap_to_riccati": trained.val_cost / trained.reference_cost - 1.0,
        },
        "seeds": seeds,
        "reach_time_s": REACH_TIME,
        "reach_tolerance_m": REACH_TOL,
    }
    data["reaching"] = reaching(ctrl, arm, cfgs, n)
    print("reaching:", {k: v["success_rate"] for k, v in data["reaching"].items() if isinstance(v, dict)}, flush=True)
    data["tracking"] = tracking(ctrl, arm, cfgs, seeds)
    data["singular"] = near_singular(ctrl, base, 5 if args.quick else 20)
    data["total_joint_limit_violations"] = int(
        sum(data["reaching"][p]["joint_limit_violations"] for p in PLANTS)
        + sum(m["joint_limit_violations"] for p in PLANTS for m in data["tracking"][p].values())
    )
    data["total_cable_breaks"] = int(
        sum(data["reaching"][p]["cable_constraint_breaks"] for p in PLANTS)
        + sum(m["cable_constraint_breaks"] for p in PLANTS for m in data["tracking"][p].values())
    )
    data["wall_time_s"] = time.perf_counter() - t0
    path = write_result("icub", data, markdown(data))
    print(markdown(data))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
