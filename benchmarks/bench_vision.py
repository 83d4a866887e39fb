"""Visual feedback (issue 22): tracking with the target seen by cameras, late, at the camera's rate.

The shipped controllers (``icub_track``, ``icub_joint``, ``panda_track``, ``panda_joint``) track with the
target measured by the stereo rig of their arm (:mod:`rhnc.vision.source`: the arm's MuJoCo scene rendered
off screen, the ball detected and triangulated, each detection delivered ``latency`` after its capture and
folded into the estimator at its capture time), on the kinematic plant. Measured:

- tracking error (RMS after 1 s) against the camera rate (10, 30, 60, 120 Hz at 50 ms) and the latency (0,
  25, 50, 100 ms at 30 Hz), with latency compensation (``vision.compensation = "predict"``) and without
  (``"none"``: a detection taken as a measurement of the instant it is read), beside the same controller's
  perfect-measurement run on the same target (the Lissajous motion of ``track``);
- issue 22's goals at 30 Hz and 50 ms: a 3 cm circle at 0.25 Hz and the Lissajous motion (RMS after 1 s
  against the perfect-measurement figure), the recovery after a 0.5 s occlusion (the ball hidden from the
  cameras on the circle; time until the error stays within 5 mm), joint-limit violations;
- the detector on rendered frames of random arm postures and ball positions (a fifth of the frames without
  the ball): 3-D error by distance, misses of a fully visible ball, detections of a hidden ball, detections
  farther than 3 standard deviations of their stated covariance, and any detection in a frame without a
  ball (false detections); render and detection time per frame.

Controllers: ``results/icub_controller.npz`` for ``icub_track`` (``bench_icub.py``'s, the shipped config),
``results/joint_icub_joint.npz`` for ``icub_joint`` and ``results/joint_panda_joint.npz`` for ``panda_joint`` (the
shipped joint-space controllers: residual, teacher, on-policy, DAgger), ``results/vision_<task>.npz`` for the others (trained with the shipped config when absent: minutes each).

    python benchmarks/bench_vision.py              # every task, 5 s runs, 150 detector frames per rig
    python benchmarks/bench_vision.py --quick      # 3 s runs, 40 frames per rig
    python benchmarks/bench_vision.py --duration 4 --frames 80  # sizes between
    python benchmarks/bench_vision.py --tasks icub_track,panda_track
    python benchmarks/bench_vision.py --tasks panda_joint --keep-detector  # add a task, the detector table kept
    python benchmarks/bench_vision.py --from-json  # the section and figure again from vision.json
    python benchmarks/bench_vision.py --on-target  # add the circle's goals started on the circle
    python benchmarks/bench_vision.py --trained    # add the delay-aware training pairs (TRAINED)
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import RESULTS, write_result  # noqa: E402
from rhnc.config import load_config, with_overrides  # noqa: E402
from rhnc.factory import arm_for  # noqa: E402
from rhnc.online.loop import simulate  # noqa: E402
from rhnc.online.targets import circle_target, target_trajectory  # noqa: E402
from rhnc.policy.files import save_controller  # noqa: E402
from rhnc.policy.runtime import Controller, load  # noqa: E402
from rhnc.training.trainer import train  # noqa: E402
from rhnc.vision.detect import detect  # noqa: E402
from rhnc.vision.model import model_camera  # noqa: E402
from rhnc.vision.render import Scene  # noqa: E402
from rhnc.vision.source import camera_source, rig_for  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
TASKS = ("icub_track", "icub_joint", "panda_track", "panda_joint")
RATES_HZ = (10.0, 30.0, 60.0, 120.0)
LATENCIES_S = (0.0, 0.025, 0.05, 0.1)
NOMINAL = {"vision.camera_rate": 30.0, "vision.latency": 0.05}
OCCLUSION = (2.0, 0.5)  # [s]: start, duration
ESTIMATORS = (("largest", 1.0), ("full", 1.0), ("largest", 0.1), ("full", 0.1))  # covariance, process noise scale
# delay-aware training (vision.training): the same task and reduced budget without and with it
# (the shipped budget's "off" is the shipped controller, bench_joint.py's)
TRAINED = {
    "icub_joint (reduced budget)": {
        "off": "vision_icub_joint_train_off.npz",
        "camera": "vision_icub_joint_train_camera.npz",
    },
    "icub_joint (shipped budget)": {
        "off": "joint_icub_joint.npz",
        "camera": "vision_icub_joint_shipped_camera.npz",
    },
}
KEYS = ("rms_error_after_1s_m", "max_error_m", "joint_limit_violations", "detection_rate", "detection_error_rms_m")


# the shipped controllers the other benchmarks trained (bench_icub.py; bench_joint.py, the issue-19 recipe)
SHIPPED = {
    "icub_track": "icub_controller.npz",
    "icub_joint": "joint_icub_joint.npz",
    "panda_joint": "joint_panda_joint.npz",
}


def controller_for(task: str) -> Controller:
    """The task's controller: a shipped one (:data:`SHIPPED`), else cached under ``results/`` (trained with the
    shipped config when absent)."""
    path = RESULTS / SHIPPED.get(task, f"vision_{task}.npz")
    if not path.is_file():
        trained = train(load_config(ROOT / "configs" / f"{task}.toml"))
        print(f"trained {task}: {trained.steps_done} steps in {trained.wall_time_s:.1f} s -> {path}", flush=True)
        save_controller(path, trained)
    return load(path)


def _run(ctrl, arm, cfg, target, overrides: dict | None, q0=None, model: bool = False) -> dict:
    """Metrics of one closed loop: perfect measurements (``overrides`` None) or the camera with ``overrides``
    (``model``: the noise-free camera model, :class:`rhnc.vision.model.ModelCamera`, instead of rendered
    frames); from ``q0`` (default the arm's home). Adds the estimate's RMS error after 1 s."""
    if overrides is None:
        run = simulate(ctrl, arm, cfg, target, q0=q0)
    else:
        vcfg = with_overrides(cfg, {"vision.source": "stereo", **overrides})
        camera = model_camera(vcfg, arm, noise=False) if model else camera_source(vcfg, arm)
        try:
            run = simulate(ctrl, arm, vcfg, target, camera=camera, q0=q0)
        finally:
            camera.close()
    late = run.t - run.t[0] >= 1.0
    e = run.target_estimate[late] - run.target[late]
    return {**run.metrics, "estimate_rms_after_1s_m": float(np.sqrt(np.mean(np.sum(e * e, axis=1))))}


def _pick(m: dict) -> dict:
    extra = (
        "recovery_to_5mm_s",
        "max_error_occluded_m",
        "render_ms_median",
        "detect_ms_median",
        "estimate_rms_after_1s_m",
    )
    return {k: m[k] for k in (*KEYS, *extra) if k in m}


def _setup(ctrl: Controller, duration: float):
    """``(cfg, arm, lissajous, circle)`` of a controller's benchmark runs."""
    cfg = with_overrides(ctrl.config, {"track.duration": duration, "plant.model": "kinematic"})
    arm = arm_for(cfg)
    lissajous = target_trajectory(cfg, arm, kind="lissajous")[1]
    return cfg, arm, lissajous, circle_target(arm, max(duration, 5.0), cfg.dynamics.dt)


def goals(ctrl: Controller, duration: float, vision: dict | None = None) -> dict:
    """Issue 22's goals of a controller at 30 Hz and 50 ms: perfect and vision on the circle and the
    Lissajous motion, and the occlusion on the circle (``vision``: overrides of the controller's own
    ``[vision]`` section)."""
    cfg, arm, lissajous, circle = _setup(ctrl, duration)
    cfg = with_overrides(cfg, vision or {})
    return {
        "perfect": {k: _pick(_run(ctrl, arm, cfg, t, None)) for k, t in (("lissajous", lissajous), ("circle", circle))},
        "goals": {
            "circle": _pick(_run(ctrl, arm, cfg, circle, NOMINAL)),
            "lissajous": _pick(_run(ctrl, arm, cfg, lissajous, NOMINAL)),
            "occlusion": _pick(_run(ctrl, arm, cfg, circle, {**NOMINAL, "vision.occlusion": list(OCCLUSION)})),
        },
    }


def estimator_study(ctrl: Controller, duration: float) -> dict:
    """At 30 Hz and 50 ms, per estimator setting (:data:`ESTIMATORS`: the detection's full covariance or its
    largest std; the process noise scaled by 1 or 0.1): the rendered camera, and the noise-free camera model
    (the error that the rate, the latency and the filter's lag leave; the rest is the detections' noise)."""
    cfg, arm, lissajous, circle = _setup(ctrl, duration)
    out = {}
    for cov, scale in ESTIMATORS:
        o = {**NOMINAL, "vision.covariance": cov, "vision.process_noise_scale": scale}
        out[f"{cov}/{scale:g}"] = {
            f"{kind}{name}": _pick(_run(ctrl, arm, cfg, t, o, model=bool(kind)))
            for kind in ("", "model_")
            for name, t in (("lissajous", lissajous), ("circle", circle))
        }
        print(
            f"estimator {cov} x{scale:g}: {1e3 * out[f'{cov}/{scale:g}']['lissajous']['rms_error_after_1s_m']:.2f} mm",
            flush=True,
        )
    return out


def bench_task(task: str, duration: float) -> dict:
    """The sweeps, goals and estimator study of one task."""
    ctrl = controller_for(task)
    cfg, arm, lissajous, _ = _setup(ctrl, duration)
    out = {**goals(ctrl, duration), "rate": {}, "latency": {}}
    for comp in ("predict", "none"):
        for hz in RATES_HZ:
            m = _run(ctrl, arm, cfg, lissajous, {**NOMINAL, "vision.camera_rate": hz, "vision.compensation": comp})
            out["rate"][f"{comp}/{hz:g}"] = _pick(m)
            print(f"{task} {comp} {hz:g} Hz: {1e3 * m['rms_error_after_1s_m']:.2f} mm", flush=True)
        for lat in LATENCIES_S:
            key = f"{comp}/{1e3 * lat:g}"
            if lat == NOMINAL["vision.latency"]:  # the rate sweep's 30 Hz point
                out["latency"][key] = out["rate"][f"{comp}/30"]
                continue
            m = _run(ctrl, arm, cfg, lissajous, {**NOMINAL, "vision.latency": lat, "vision.compensation": comp})
            out["latency"][key] = _pick(m)
            print(f"{task} {comp} {1e3 * lat:g} ms: {1e3 * m['rms_error_after_1s_m']:.2f} mm", flush=True)
    out["estimator"] = estimator_study(ctrl, duration)
    return out


def bench_trained(name: str, duration: float) -> dict:
    """The goals of a delay-aware training pair (:data:`TRAINED`): the controller trained without and with
    ``vision.training = 'camera'`` at the same budget."""
    # a controller file keeps the [vision] section it was trained with: the same estimator settings for both
    same = {"vision.process_noise_scale": 0.0, "vision.covariance": "full"}
    return {mode: goals(load(RESULTS / f), duration, same) for mode, f in TRAINED[name].items()}


def circle_goals_on_target(task: str, duration: float) -> dict:
    """The circle's goals started with the hand on the circle's first point (the IK posture), not at home: a
    start that does not depend on the arm standing clear of the cameras at home (the Panda's hand hid the
    workspace centre from a pair placed in front of the robot)."""
    ctrl = controller_for(task)
    cfg = with_overrides(ctrl.config, {"track.duration": duration, "plant.model": "kinematic"})
    arm = arm_for(cfg)
    circle = circle_target(arm, max(duration, 5.0), cfg.dynamics.dt)
    q0 = arm.ik(circle[0]).q
    return {
        "perfect": _pick(_run(ctrl, arm, cfg, circle, None, q0)),
        "circle": _pick(_run(ctrl, arm, cfg, circle, NOMINAL, q0)),
        "occlusion": _pick(_run(ctrl, arm, cfg, circle, {**NOMINAL, "vision.occlusion": list(OCCLUSION)}, q0)),
    }


def _ball_positions(rig, arm, n: int, rng) -> np.ndarray:
    """``n`` ball centres in the rig's view: directions within 15 degrees of the workspace centre's, at 0.5 to
    2 times its distance from the cameras' midpoint."""
    mid = 0.5 * (rig.left.center + rig.right.center)
    centre = np.zeros(3)
    centre[: len(arm.workspace_center)] = arm.workspace_center
    axis = (centre - mid) / np.linalg.norm(centre - mid)
    d = np.linalg.norm(centre - mid) * rng.uniform(0.5, 2.0, n)
    side = rng.normal(size=(n, 3))
    side -= np.outer(side @ axis, axis)  # across the axis, of a uniform length up to tan(15 deg)
    side *= np.tan(np.radians(15.0)) * rng.uniform(0.0, 1.0, (n, 1)) / np.linalg.norm(side, axis=1, keepdims=True)
    tilt = axis + side
    return mid + d[:, None] * tilt / np.linalg.norm(tilt, axis=1, keepdims=True)


def detector_accuracy(task: str, frames: int, radius: float = 0.02, seed: int = 0) -> dict:
    """The detector on rendered frames of the task's rig (see the module docstring)."""
    cfg = load_config(ROOT / "configs" / f"{task}.toml")
    arm = arm_for(cfg)
    rig = rig_for(arm)
    rng = np.random.default_rng(seed)
    scene = Scene(arm, rig, ball_radius=radius)
    rows, render_s, detect_s = [], [], []
    try:
        for p in _ball_positions(rig, arm, frames, rng):
            q = rng.uniform(arm.q_min, arm.q_max)
            shown = rng.uniform() >= 0.2
            scene.set_state(q, p)
            tic = time.perf_counter()
            images = [scene.render(c, ball=shown) for c in rig.cameras]
            toc = time.perf_counter()
            d = detect(rig, images, 0.0, radius)
            detect_s.append(time.perf_counter() - toc)
            render_s.append(toc - tic)
            visible = min(scene.visible_fraction(c) for c in rig.cameras) if shown else 0.0
            e = None if d is None else d.position - p
            rows.append(
                {
                    "distance_m": float(np.linalg.norm(p - rig.left.center)),
                    "shown": shown,
                    "visible": visible,
                    "seen": d is not None,
                    "error_m": None if e is None else float(np.linalg.norm(e)),
                    "sigmas": None if e is None else float(np.sqrt(e @ np.linalg.solve(d.covariance, e))),
                }
            )
    finally:
        scene.close()
    return {"frames": rows, "render_ms_median": 1e3 * float(np.median(render_s)),
            "detect_ms_median": 1e3 * float(np.median(detect_s))}  # fmt: skip


def _accuracy_table(name: str, acc: dict) -> list[str]:
    rows = acc["frames"]
    full = [r for r in rows if r["shown"] and r["visible"] >= 0.999]
    edges = np.quantile([r["distance_m"] for r in full], [0, 0.25, 0.5, 0.75, 1.0]) if full else []
    lines = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        part = [r for r in full if lo <= r["distance_m"] <= hi]
        errs = [1e3 * r["error_m"] for r in part if r["seen"]]
        lines.append(
            f"| {name} | {lo:.2f}-{hi:.2f} | {len(part)} | {100 * len(errs) / len(part):.0f} % | "
            + (f"{np.median(errs):.2f} | {max(errs):.2f} |" if errs else "- | - |")
        )
    hidden = [r for r in rows if r["shown"] and r["visible"] < 0.9]
    absent = [r for r in rows if not r["shown"]]
    far = [r for r in rows if r["seen"] and r["sigmas"] > 3.0]
    lines.append(
        f"| {name} | hidden (< 90 % visible in an eye): {len(hidden)} frames, {sum(r['seen'] for r in hidden)} "
        f"detected; no ball: {len(absent)} frames, {sum(r['seen'] for r in absent)} detected (false); "
        f"detections beyond 3 sigma: {len(far)} of {sum(r['seen'] for r in rows)} | | | | |"
    )
    return lines


def _mm(m: dict, key: str = "rms_error_after_1s_m") -> str:
    v = m.get(key)
    return "-" if v is None or not np.isfinite(v) else f"{1e3 * v:.2f}"


def section(data: dict) -> str:
    tasks, acc = data["tasks"], data["detector"]
    lines = [
        "## Visual feedback: tracking with the target seen by cameras",
        "",
        "The target measured by the arm's stereo rig (iCub: its eyes, 0.068 m baseline; Panda: an assumed fixed pair "
        "beside and in front of the robot, 0.80 m from the workspace centre, 0.25 m baseline) in the arm's MuJoCo "
        "scene rendered off screen, the ball detected, each detection delivered `latency` after its capture (an "
        "unseen target's prediction held after `hold_after`); kinematic plant, "
        f"{data['duration_s']:g} s runs, RMS after 1 s [mm]. `predict`: each detection folded in at its capture "
        "time and the estimate predicted to the control instant; `none`: taken as a measurement of the instant "
        "it is read.",
        "",
        "| task | perfect | " + " | ".join(f"{hz:g} Hz" for hz in RATES_HZ) + " | "
        + " | ".join(f"{1e3 * lat:g} ms" for lat in LATENCIES_S) + " |",
        "|---|---|" + "---|" * (len(RATES_HZ) + len(LATENCIES_S)),
    ]  # fmt: skip
    for task, r in tasks.items():
        for comp in ("predict", "none"):
            rates = " | ".join(_mm(r["rate"][f"{comp}/{hz:g}"]) for hz in RATES_HZ)
            lats = " | ".join(_mm(r["latency"][f"{comp}/{1e3 * lat:g}"]) for lat in LATENCIES_S)
            lines.append(f"| {task} ({comp}) | {_mm(r['perfect']['lissajous'])} | {rates} | {lats} |")
    lines += [
        "",
        "Rates at 50 ms latency, latencies at 30 Hz (Lissajous motion). Issue 22's goals at 30 Hz and 50 ms "
        f"(RMS after 1 s within 3 mm; after a {OCCLUSION[1]:g} s occlusion from t = {OCCLUSION[0]:g} s on the "
        "circle, the error back within 5 mm in 1 s; 0 joint-limit violations):",
        "",
        "| task | circle: perfect | circle: vision | Lissajous: perfect | Lissajous: vision | occlusion: max "
        "error [mm] | recovery to 5 mm [s] | violations | detection rate |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for task, r in tasks.items():
        g = r["goals"]
        viol = sum(int(g[k]["joint_limit_violations"]) for k in g)
        rec = g["occlusion"].get("recovery_to_5mm_s")
        lines.append(
            f"| {task} | {_mm(r['perfect']['circle'])} | {_mm(g['circle'])} | {_mm(r['perfect']['lissajous'])} | "
            f"{_mm(g['lissajous'])} | {_mm(g['occlusion'], 'max_error_occluded_m')} | "
            f"{'never' if rec is None or not np.isfinite(rec) else f'{rec:.2f}'} | {viol} | "
            f"{100 * g['lissajous']['detection_rate']:.1f} % |"
        )
    started = {t: r["on_target"] for t, r in tasks.items() if "on_target" in r}
    if started:
        lines += [
            "",
            "The circle again, started with the hand on its first point (the IK posture) instead of at home:",
            "",
            "| task | circle: perfect | circle: vision | occlusion: max error [mm] | recovery to 5 mm [s] | "
            "violations | detection rate |",
            "|---|---|---|---|---|---|---|",
        ]
        for task, g in started.items():
            rec = g["occlusion"].get("recovery_to_5mm_s")
            viol = sum(int(g[k]["joint_limit_violations"]) for k in g)
            lines.append(
                f"| {task} | {_mm(g['perfect'])} | {_mm(g['circle'])} | {_mm(g['occlusion'], 'max_error_occluded_m')} | "
                f"{'never' if rec is None or not np.isfinite(rec) else f'{rec:.2f}'} | {viol} | "
                f"{100 * g['circle']['detection_rate']:.1f} % |"
            )
    lines += _estimator_table(tasks) + _trained_table(data.get("trained", {}))
    lines += [
        "",
        f"Detector on rendered frames ({data['frames_per_rig']} per rig: random postures within the joint limits, "
        "2 cm ball within 15 degrees of the workspace centre's direction at 0.5-2 times its distance, a fifth "
        "of the frames without the ball); fully visible ball by distance from the left camera:",
        "",
        "| rig | distance [m] | frames | detected | error median [mm] | error max [mm] |",
        "|---|---|---|---|---|---|",
    ]
    for name, a in acc.items():
        lines += _accuracy_table(name, a)
    times = ", ".join(
        f"{name}: render {a['render_ms_median']:.1f} ms (both images), detect {a['detect_ms_median']:.1f} ms"
        for name, a in acc.items()
    )
    lines += ["", f"Per frame (median, 320 x 240, loaded 2-core machine): {times}.", "", "![](results/vision.png)"]
    return "\n".join(lines)


def _estimator_table(tasks: dict) -> list[str]:
    studied = {t: r["estimator"] for t, r in tasks.items() if "estimator" in r}
    if not studied:
        return []
    lines = [
        "",
        "Where the vision error comes from (30 Hz, 50 ms, compensated): per estimator setting, the rendered camera "
        "against the noise-free camera model (`rhnc.vision.model`: the true point at each frame, as late; what the "
        "rate, the latency and the filter's lag leave); the rest is the detections' noise. `covariance`: the "
        "Kalman update with each detection's full 3 x 3 covariance or its largest std on every axis; `process "
        "noise`: the estimator's jerk (acceleration) noise times `vision.process_noise_scale`. Shipped: full; x0.1 for Cartesian tasks, x1 for joint tasks (auto).",
        "",
        "| task | covariance | process noise | Lissajous: vision | estimate error | noise-free model | noise share "
        "of the MSE | circle: vision | noise-free model |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for task, st in studied.items():
        for key, r in st.items():
            cov, scale = key.split("/")
            vis, ideal = (r[k]["rms_error_after_1s_m"] for k in ("lissajous", "model_lissajous"))
            lines.append(
                f"| {task} | {cov} | x{scale} | {_mm(r['lissajous'])} | {_mm(r['lissajous'], 'estimate_rms_after_1s_m')} "
                f"| {_mm(r['model_lissajous'])} | {100 * max(0.0, 1 - (ideal / vis) ** 2):.0f} % | {_mm(r['circle'])} "
                f"| {_mm(r['model_circle'])} |"
            )
    return lines


def _trained_table(trained: dict) -> list[str]:
    if not trained:
        return []
    lines = [
        "",
        "Delay-aware training (`vision.training = 'camera'`: the on-policy states' target motions seen through the "
        "camera model and the estimator, as on line) against the same recipe and budget without it (reduced budget: "
        "`train.teacher_states = 1024`, `train.onpolicy_labels = 256`; shipped budget: the task file's, whose run "
        "without it is the shipped controller; 30 Hz, 50 ms):",
        "",
        "| controller | training | Lissajous: perfect | vision | circle: perfect | vision | occlusion: max error "
        "[mm] | recovery to 5 mm [s] | violations |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, modes in trained.items():
        for mode, r in modes.items():
            g = r["goals"]
            rec = g["occlusion"].get("recovery_to_5mm_s")
            lines.append(
                f"| {name} | {mode} | {_mm(r['perfect']['lissajous'])} | {_mm(g['lissajous'])} | "
                f"{_mm(r['perfect']['circle'])} | {_mm(g['circle'])} | {_mm(g['occlusion'], 'max_error_occluded_m')} | "
                f"{'never' if rec is None or not np.isfinite(rec) else f'{rec:.2f}'} | "
                f"{sum(int(g[k]['joint_limit_violations']) for k in g)} |"
            )
    return lines


def plot(tasks: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (task, r) in enumerate(tasks.items()):
        c = colors[i % len(colors)]
        for comp, ls in (("predict", "-"), ("none", "--")):
            label = f"{task} ({comp})"
            axes[0].plot(RATES_HZ, [1e3 * r["rate"][f"{comp}/{hz:g}"]["rms_error_after_1s_m"] for hz in RATES_HZ],
                         ls, marker="o", color=c, label=label)  # fmt: skip
            axes[1].plot([1e3 * x for x in LATENCIES_S],
                         [1e3 * r["latency"][f"{comp}/{1e3 * x:g}"]["rms_error_after_1s_m"] for x in LATENCIES_S],
                         ls, marker="o", color=c)  # fmt: skip
        for ax in axes:
            ax.axhline(1e3 * r["perfect"]["lissajous"]["rms_error_after_1s_m"], color=c, ls=":", lw=1)
    axes[0].set_xscale("log")
    axes[0].set_xticks(RATES_HZ, [f"{hz:g}" for hz in RATES_HZ])
    axes[0].set_xlabel("camera rate [Hz] (latency 50 ms)")
    axes[1].set_xlabel("latency [ms] (30 Hz)")
    axes[0].set_ylabel("RMS error after 1 s [mm]")
    fig.suptitle("solid: latency compensated (predict), dashed: none, dotted: perfect measurements", fontsize=9)
    axes[0].set_yscale("log")
    axes[0].legend(fontsize=7)
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="3 s runs, 40 detector frames per rig")
    ap.add_argument("--duration", type=float, help="run length [s] (default 5, --quick 3)")
    ap.add_argument("--frames", type=int, help="detector frames per rig (default 150, --quick 40)")
    ap.add_argument("--tasks", default=",".join(TASKS), help="comma-separated config names (default: %(default)s)")
    ap.add_argument("--from-json", action="store_true", help="rebuild the section and figure from vision.json")
    ap.add_argument(
        "--keep-detector",
        action="store_true",
        help="keep vision.json's detector table (same --frames) instead of rerunning it",
    )
    ap.add_argument(
        "--trained",
        action="store_true",
        help="add to vision.json the goals of the delay-aware training pairs (TRAINED; their files must exist)",
    )
    ap.add_argument(
        "--on-target",
        action="store_true",
        help="add to vision.json the circle's goals started on the circle (circle_goals_on_target) for --tasks",
    )
    args = ap.parse_args()
    if args.from_json or args.on_target or args.trained:
        data = json.loads((RESULTS / "vision.json").read_text())
        for task in args.tasks.split(",") if args.on_target else ():
            data["tasks"][task]["on_target"] = circle_goals_on_target(task, data["duration_s"])
            _write(data)
        for name in TRAINED if args.trained else ():
            if all((RESULTS / f).is_file() for f in TRAINED[name].values()):
                data.setdefault("trained", {})[name] = bench_trained(name, data["duration_s"])
            _write(data)
        _write(data)
        return
    duration, frames = (3.0, 40) if args.quick else (5.0, 150)
    duration, frames = args.duration or duration, args.frames or frames
    path = RESULTS / "vision.json"
    written = json.loads(path.read_text()) if path.is_file() and not args.quick else {}
    if args.keep_detector and written.get("frames_per_rig") == frames:
        acc = written["detector"]
    else:
        acc = {
            rig: detector_accuracy(task, frames)
            for rig, task in (("iCub eyes", "icub_track"), ("Panda pair", "panda_track"))
        }
    # tasks run in separate processes: the others' results of the same duration are kept
    kept = written.get("tasks", {}) if written.get("duration_s") == duration else {}
    data = {"duration_s": duration, "frames_per_rig": frames, "tasks": kept, "detector": acc}
    if written.get("duration_s") == duration and "trained" in written:
        data["trained"] = written["trained"]
    for task in args.tasks.split(","):
        data["tasks"][task] = bench_task(task, duration)
        _write(data)  # after each task: a long run's results so far


def _write(data: dict) -> None:
    plot(data["tasks"], RESULTS / "vision.png")
    keys = ("duration_s", "frames_per_rig", "tasks", "detector", "trained")
    write_result("vision", {k: data[k] for k in keys if k in data}, section(data))


if __name__ == "__main__":
    main()
