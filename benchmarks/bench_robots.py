"""Robots from URDF: every shipped URDF task trained, reaching and tracking on the kinematic and MuJoCo plants,
and the iCub URDF chain against rhnc's DH iCub arm.

For each of ``configs/{panda,ur5,so101,icub_urdf}_track.toml`` (budgets as shipped):

- training time and validation cost against the Riccati law of the LQ approximation;
- reaching (as ``bench_icub.py``): targets at the end effector of joint configurations drawn uniformly within
  the limits, each from the home posture at rest, 4 s runs; success = within 5 mm at t = 3 s; on both plants;
- tracking: every built-in target motion in the arm's generated workspace ball, 10 s, on both plants;
- joint-limit violations (plant count) over every run.

The iCub comparison: the URDF chain (root link to ``l_hand_dh_frame``, torso locked at 0) and ``icub_left_arm``
(iKin's DH table, palm) at random configurations within the limits, tip positions and orientations, joint
limits, and the frame origins along the arm at q = 0.

Writes ``benchmarks/results/robots.json`` and ``robots.md`` and rebuilds ``benchmarks/RESULTS.md``.

    python benchmarks/bench_robots.py                 # 1000 reaching targets per robot and plant
    python benchmarks/bench_robots.py --quick         # 50 targets, 300 training steps, 1 seed
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_result  # noqa: E402
from bench_icub import REACH_ALSO, REACH_TIME, REACH_TOL, reaching, tracking  # noqa: E402
from rhnc.arms import icub_left_arm  # noqa: E402
from rhnc.config import load_config, with_overrides  # noqa: E402
from rhnc.factory import arm_for  # noqa: E402
from rhnc.online.targets import MOTIONS  # noqa: E402
from rhnc.policy.files import save_controller  # noqa: E402
from rhnc.policy.runtime import load  # noqa: E402
from rhnc.training.trainer import train  # noqa: E402

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
ROBOTS = ("panda_track", "ur5_track", "so101_track", "icub_urdf_track")
PLANTS = ("kinematic", "mujoco")


def icub_comparison(samples: int = 1000) -> dict:
    """The iCub URDF chain against the DH arm: tip differences, limits, frame origins at q = 0 [m, rad]."""
    urdf = arm_for(load_config(CONFIGS / "icub_urdf_track.toml"))
    dh = icub_left_arm("palm")
    q = np.random.default_rng(0).uniform(
        np.maximum(dh.q_min, urdf.q_min), np.minimum(dh.q_max, urdf.q_max), (samples, 7)
    )
    dp = np.linalg.norm(urdf.position(q) - dh.position(q), axis=1)
    R = np.swapaxes(dh.fkine(q)[:, :3, :3], 1, 2) @ urdf.fkine(q)[:, :3, :3]
    angle = np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0))

    def distinct(points: np.ndarray) -> np.ndarray:  # consecutive frames at one point counted once
        keep = [points[0]]
        for p in points[1:]:
            if np.linalg.norm(p - keep[-1]) > 1e-6:
                keep.append(p)
        return np.array(keep)

    # shoulder, elbow (offset and axis), wrist, palm: the last five distinct origins of either model
    pu, pd = distinct(urdf.link_points(np.zeros(7)))[-5:], distinct(dh.link_points(np.zeros(7)))[-5:]
    return {
        "samples": samples,
        "tip_difference_median_m": float(np.median(dp)),
        "tip_difference_max_m": float(dp.max()),
        "orientation_difference_max_rad": float(angle.max()),
        "joint_names": list(urdf.joint_names),
        "q_min_urdf": urdf.q_min.tolist(),
        "q_max_urdf": urdf.q_max.tolist(),
        "q_min_dh": dh.q_min.tolist(),
        "q_max_dh": dh.q_max.tolist(),
        "origins_at_zero_urdf_m": pu.tolist(),
        "origins_at_zero_dh_m": pd.tolist(),
        "origin_differences_at_zero_m": np.linalg.norm(pu - pd, axis=1).tolist(),
        "segment_lengths_urdf_m": np.linalg.norm(np.diff(pu, axis=0), axis=1).tolist(),
        "segment_lengths_dh_m": np.linalg.norm(np.diff(pd, axis=0), axis=1).tolist(),
        "workspace_urdf": [urdf.workspace_center.tolist(), urdf.workspace_radius],
        "workspace_dh": [dh.workspace_center.tolist(), dh.workspace_radius],
    }


def robot(name: str, quick: bool, n: int, seeds: int) -> dict:
    base = load_config(CONFIGS / f"{name}.toml")
    if quick:
        base = with_overrides(base, {"train.steps": 300})
    trained = train(base)
    ctrl = load(save_controller(Path(__file__).resolve().parent / "results" / f"robots_{name}.npz", trained))
    cfg = ctrl.config  # with the workspace ball pinned by training
    arm = arm_for(cfg)
    print(f"{name}: trained {trained.steps_done} steps in {trained.wall_time_s:.1f} s", flush=True)
    cfgs = {p: with_overrides(cfg, {"plant.model": p}) for p in PLANTS}
    out = {
        "robot": arm.name,
        "joints": list(arm.joint_names),
        "base_link": arm.base_link,
        "tip_link": arm.tip_link,
        "workspace_center": arm.workspace_center.tolist(),
        "workspace_radius": arm.workspace_radius,
        "training": {
            "steps": trained.steps_done,
            "wall_time_s": trained.wall_time_s,
            "val_cost": trained.val_cost,
            "reference_cost": trained.reference_cost,
            "gap_to_riccati": trained.val_cost / trained.reference_cost - 1.0,
        },
    }
    t0 = time.perf_counter()
    out["reaching"] = reaching(ctrl, arm, cfgs, n)
    out["reaching_wall_time_s"] = time.perf_counter() - t0
    print(
        f"{name}: reaching",
        {k: v["success_rate"] for k, v in out["reaching"].items() if isinstance(v, dict)},
        flush=True,
    )
    out["tracking"] = tracking(ctrl, arm, cfgs, seeds)
    out["joint_limit_violations"] = int(
        sum(out["reaching"][p]["joint_limit_violations"] for p in PLANTS)
        + sum(m["joint_limit_violations"] for p in PLANTS for m in out["tracking"][p].values())
    )
    return out


def markdown(data: dict) -> str:
    lines = [
        "## Robots from URDF (issue 11)",
        "",
        "Each shipped URDF task (Cartesian 3-D tracking, budgets as shipped: "
        f"{data['steps']} Adam steps of batch 256, T = 25, dt = 0.02 s; predictor {data['predictor']}, estimator "
        f"{data['estimator']}, q_pos {data['q_pos']:g}) trained once; reaching "
        f"{data['targets']} targets per robot and plant (the end effector of joint configurations drawn uniformly "
        f"within the limits, from home at rest; success = within {1e3 * REACH_TOL:.0f} mm at "
        f"t = {REACH_TIME:g} s); tracking every built-in motion (10 s, {data['seeds']} seed(s)) in the arm's "
        "generated workspace ball; joint-limit violations over every run.",
        "",
        "| robot (joints) | workspace ball r [m] | training [s] | gap to Riccati | plant | reach success at 3 s "
        f"(at {REACH_ALSO[0]:g} s / {REACH_ALSO[1]:g} s) | reach error p95 [mm] | tracking RMS after 1 s, "
        "mean over motions [mm] | worst motion [mm] | violations |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in data["robots"].values():
        for p in PLANTS:
            re, tr = r["reaching"][p], r["tracking"][p]
            rms = [tr[k]["rms_error_after_1s_m"] for k in MOTIONS]
            worst = max(MOTIONS, key=lambda k: tr[k]["rms_error_after_1s_m"])
            also = " / ".join(f"{100 * re[f'success_rate_at_{t:g}s']:.1f}%" for t in REACH_ALSO)
            viol = re["joint_limit_violations"] + sum(tr[k]["joint_limit_violations"] for k in MOTIONS)
            lines.append(
                f"| {r['robot']} ({len(r['joints'])}) | {r['workspace_radius']:.3f} | "
                f"{r['training']['wall_time_s']:.1f} | {100 * r['training']['gap_to_riccati']:+.2f}% | {p} | "
                f"{100 * re['success_rate']:.1f}% ({also}) | {1e3 * re['final_error_p95_m']:.2f} | "
                f"{1e3 * np.mean(rms):.2f} | {worst} {1e3 * max(rms):.2f} | {viol} |"
            )
    lines += [
        "",
        "Tracking RMS after 1 s per motion [mm] (kinematic / MuJoCo):",
        "",
        "| robot | " + " | ".join(MOTIONS) + " |",
        "|---|" + "---|" * len(MOTIONS),
    ]
    for r in data["robots"].values():
        lines.append(
            f"| {r['robot']} | "
            + " | ".join(
                f"{1e3 * r['tracking']['kinematic'][k]['rms_error_after_1s_m']:.2f} / "
                f"{1e3 * r['tracking']['mujoco'][k]['rms_error_after_1s_m']:.2f}"
                for k in MOTIONS
            )
            + " |"
        )
    c = data["icub_comparison"]
    seg_u, seg_d = (
        ", ".join(f"{1e3 * v:.2f}" for v in c[k]) for k in ("segment_lengths_urdf_m", "segment_lengths_dh_m")
    )
    dlim = np.degrees(
        np.abs(np.array(c["q_min_urdf"]) - c["q_min_dh"]) + np.abs(np.array(c["q_max_urdf"]) - c["q_max_dh"])
    )
    lines += [
        "",
        f"**iCub: URDF chain against the DH arm** ({c['samples']} configurations within both models' "
        f"limits): palm position difference median {1e3 * c['tip_difference_median_m']:.3f} mm, max "
        f"{1e3 * c['tip_difference_max_m']:.3f} mm; orientation difference at most "
        f"{np.degrees(c['orientation_difference_max_rad']):.4f} deg. Segments shoulder - elbow offset - "
        f"elbow - wrist - palm at q = 0 [mm]: URDF {seg_u}; DH {seg_d}; those five origins differ by "
        + ", ".join(f"{1e3 * v:.3f}" for v in c["origin_differences_at_zero_m"])
        + f" mm. Joint limits differ by at most "
        f"{dlim.max():.2f} deg ({c['joint_names'][int(np.argmax(dlim))]}). Workspace ball: URDF (generated) "
        f"r = {c['workspace_urdf'][1]:.3f} m, DH (hand-picked, with the cable constraints) "
        f"r = {c['workspace_dh'][1]:.3f} m.",
        "",
        f"Wall time of the benchmark {data['wall_time_s']:.0f} s.",
    ]
    if data["targets"] < 1000 and not data["quick"]:
        lines.insert(
            2,
            f"_{data['targets']} reaching targets per robot and plant, not 1000: the run shared its 2 cores "
            "with other jobs (`--targets` sets the count)._\n",
        )
    if data["quick"]:
        lines.insert(2, "_Quick run (`--quick`): 300 training steps, few targets; not the reference numbers._\n")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="50 reaching targets, 300 training steps, 1 seed")
    ap.add_argument("--targets", type=int, default=None, help="reaching targets per robot and plant (default 1000)")
    ap.add_argument("--seeds", type=int, default=None, help="seeds per target motion (default 1)")
    ap.add_argument("--robots", nargs="*", default=list(ROBOTS), choices=ROBOTS, help="the tasks to run")
    args = ap.parse_args()
    t0 = time.perf_counter()
    n = args.targets or (50 if args.quick else 1000)
    seeds = args.seeds or 1
    first = load_config(CONFIGS / f"{args.robots[0]}.toml")  # the shipped URDF tasks share budget and tuning
    data = {
        "quick": args.quick,
        "targets": n,
        "seeds": seeds,
        "reach_time_s": REACH_TIME,
        "reach_tolerance_m": REACH_TOL,
        "steps": 300 if args.quick else first.train.steps,
        "predictor": first.dynamics.predictor,
        "estimator": first.estimator.kind,
        "q_pos": first.cost.q_pos,
        "icub_comparison": icub_comparison(),
        "robots": {},
    }
    for name in args.robots:
        data["robots"][name] = robot(name, args.quick, n, seeds)
        data["total_joint_limit_violations"] = int(sum(r["joint_limit_violations"] for r in data["robots"].values()))
        data["wall_time_s"] = time.perf_counter() - t0
        path = write_result("robots", data, markdown(data))  # after every robot: a partial run keeps its numbers
    print(markdown(data))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
