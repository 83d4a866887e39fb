"""The page's JavaScript loop against the Python one, in headless Chromium: agreement, speed, screenshots.

For the planar, the iCub and the Panda (a URDF arm) tracking controllers, served by ``rhnc serve``'s
server and driven through ``window.rhnc`` by Playwright:

- ``rhnc.control`` against the NumPy runtime on 10,000 states (half typical,
  half extreme: huge, tiny, 0, inf, NaN; :func:`rhnc.web.browser.probe_states`);
- the page's closed loop (``rhnc.js`` ``simulate``) against ``rhnc track`` on
  the same 10 s CSV target (noise off), one that leaves the reachable set, at
  every control step;
- the time per call of ``mu_0`` and per loop step in the page and in Python,
  measured in this run (ratios);
- screenshots of the page for the README (``docs/browser_planar.png``, ``docs/browser_icub.png``).

    python benchmarks/bench_browser.py            # planar trained at the config's budget, the iCub bench's
                                                  # controller, the Panda trained for 300 steps
    python benchmarks/bench_browser.py --quick    # tiny training budgets
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import RESULTS, write_result

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def _controller(name: str, quick: bool, given: Path | None, work: Path) -> Path:
    """A controller file: the one given, the iCub benchmark's, or one trained now."""
    from rhnc.config import load_config, with_overrides
    from rhnc.policy.files import save_controller
    from rhnc.training.trainer import train

    if given is not None:
        return given
    if name == "icub" and not quick and (RESULTS / "icub_controller.npz").is_file():
        return RESULTS / "icub_controller.npz"
    cfg = load_config(ROOT / f"configs/{name}_track.toml")
    if quick or name == "panda":  # the URDF arm is here for the agreement, which needs no long training
        cfg = with_overrides(
            cfg, {"train.steps": 300 if name == "planar" else 200, "train.eval_every": 100, "train.validation": 512}
        )
    return save_controller(work / f"{name}.npz", train(cfg))


def _target(arm):
    """A 10 s path that leaves the workspace ball (and, for the planar arm, the reachable set)."""
    c, r = arm.workspace_center, arm.workspace_radius
    if arm.nc == 2:
        return lambda t: c + np.array([2.2 * r * np.sin(0.9 * t), 2.0 * r * np.sin(1.3 * t + 0.4)])
    return lambda t: c + 1.6 * r * np.array([np.cos(1.1 * t), np.sin(1.1 * t), 0.5 * np.sin(1.7 * t)])


def measure(page, name: str, ctrl, path: Path, work: Path) -> dict:
    from rhnc.factory import arm_for
    from rhnc.online.loop import simulate
    from rhnc.web.browser import js_closed_loop, js_control, probe_states, track_reference

    page.evaluate("(n) => rhnc.load(n)", name)
    x = probe_states(ctrl, np.random.default_rng(0))
    u_js, u_py = js_control(page, x), np.array([ctrl.control(row) for row in x])
    d = np.abs(u_js - u_py)
    nz = u_py != 0
    rel = d[nz] / np.abs(u_py[nz])
    batch = ctrl.control(x)
    own = np.abs(batch - u_py)[nz] / np.abs(u_py[nz])  # NumPy's batch path against its single-state one
    bad = ~np.isfinite(x).all(axis=1)
    control = {
        "states": len(x),
        "nonfinite_states": int(bad.sum()),
        "nonfinite_give_zero": bool(np.all(u_js[bad] == 0.0)),
        "max_abs_diff": float(d.max()),
        "max_diff_over_U": float(np.max(d / ctrl.u_max)),
        "max_rel_diff_floored": float(np.max(d / np.maximum(np.abs(u_py), 1e-3 * ctrl.u_max))),
        "max_rel_diff_elementwise": float(rel.max()),
        "components_rel_over_1e-12": int(np.sum(rel > 1e-12)),
        "numpy_batch_vs_single_max_rel": float(own.max()),
    }
    arm = arm_for(ctrl.config)
    target, data = track_reference(path, _target(arm), arm.nc, work / name)
    tic = time.perf_counter()
    js = js_closed_loop(page, name, target)
    js_s = time.perf_counter() - tic
    tic = time.perf_counter()
    simulate(ctrl, arm, ctrl.config, target, measurement_noise=0.0)
    py_s = time.perf_counter() - tic
    axes = "xyz"[: arm.nc]
    ee = np.stack([data[f"ee_{a}"] for a in axes], axis=1)
    q = np.stack([data[f"q{i + 1}"] for i in range(arm.n_joints)], axis=1)
    tr = np.stack([data[f"target_{a}"] for a in axes], axis=1)
    if arm.nc == 2:  # steps where the nearest reachable point replaces the target
        inside = arm.is_reachable
    else:  # steps where the search for it runs (outside the workspace ball)

        def inside(p):
            return np.linalg.norm(p - arm.workspace_center) <= arm.workspace_radius

    steps = len(ee) - 1
    loop = {
        "steps": steps,
        "max_ee_diff_m": float(np.abs(js["ee"] - ee).max()),
        "max_q_diff_rad": float(np.abs(js["q"] - q).max()),
        "rms_error_m": float(np.sqrt(np.mean(np.sum((tr - ee) ** 2, axis=1)))),
        "steps_outside": int(np.sum([not inside(p) for p in target])),
        "js_ms_per_step": 1e3 * js_s / len(ee),
        "python_ms_per_step": 1e3 * py_s / len(ee),
    }
    typical = x[: len(x) // 2].tolist()
    js_us = page.evaluate(
        """(xs) => { let best = Infinity;  // the best of 5 passes (JIT warm-up, a shared machine)
        for (let r = 0; r < 5; r++) {
          const t0 = performance.now();
          for (const s of xs) rhnc.control(s);
          best = Math.min(best, (performance.now() - t0) / xs.length);
        }
        return 1e3 * best; }""",
        typical,
    )
    py_us = np.inf
    for _ in range(5):
        tic = time.perf_counter()
        for s in x[: len(x) // 2]:
            ctrl.control(s)
        py_us = min(py_us, 1e6 * (time.perf_counter() - tic) / (len(x) // 2))
    return {
        "control": control,
        "closed_loop": loop,
        "control_us": {"js": js_us, "numpy": py_us, "numpy_over_js": py_us / js_us},
    }


def screenshot(page, name: str, out: Path) -> None:
    page.evaluate("(n) => rhnc.load(n)", name)
    page.evaluate("rhnc.source('lissajous')")
    page.evaluate("rhnc.step(200)")
    out.parent.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(out), clip={"x": 0, "y": 0, "width": 1240, "height": 680})
    from PIL import Image

    Image.open(out).convert("RGB").quantize(256, method=Image.Quantize.FASTOCTREE).save(
        out, optimize=True
    )  # a small file for the repository


def section(data: dict) -> str:
    rows = []
    for name, r in data["tasks"].items():
        c, lp, t = r["control"], r["closed_loop"], r["control_us"]
        rows.append(
            f"| {name} | {c['max_diff_over_U']:.1e} | {c['max_rel_diff_floored']:.1e} | "
            f"{c['max_rel_diff_elementwise']:.1e} ({c['components_rel_over_1e-12']}) | "
            f"{c['numpy_batch_vs_single_max_rel']:.1e} | {c['nonfinite_states']} -> 0 | "
            f"{lp['max_ee_diff_m']:.1e} m | {lp['max_q_diff_rad']:.1e} | {lp['steps_outside']} / {lp['steps'] + 1} | "
            f"{t['js']:.2f} / {t['numpy']:.2f} us | {lp['js_ms_per_step']:.2f} / {lp['python_ms_per_step']:.2f} ms |"
        )
    return "\n".join(
        [
            "## In the browser (issue 12)",
            "",
            (
                "The page's JavaScript (`src/rhnc/web/rhnc.js`) against the Python loop, in headless Chromium "
                f"{data['chromium']}. Control: `rhnc.control` against the NumPy runtime on {data['states']:,} states (half "
                "typical, half extreme); columns: largest difference over the bound U; over max(|u|, 1e-3 U); over |u| "
                "per component (how many above 1e-12); the same for NumPy's batch path against its single-state path "
                "(rounding alone); non-finite states (all get the zero command). Closed loop: the page's loop against "
                "`rhnc track` on the same 10 s CSV target, noise off, at every step (trajectory.csv holds 9 significant "
                "digits); steps with the target outside the reachable set (planar: its nearest reachable point replaces "
                "it) or outside the workspace ball (iCub: the search for that point runs); "
                "time per `mu_0` "
                "call and per loop step, page / Python, this run."
            ),
            "",
            (
                "| task | control: / U | / max(abs u, 1e-3 U) | / abs u (n > 1e-12) | NumPy batch vs single | non-finite | "
                "closed loop: max ee diff | max q diff [rad] | target outside | mu_0 page / NumPy | loop step page / Python |"
            ),
            "|---|---|---|---|---|---|---|---|---|---|---|",
            *rows,
            "",
            "![the page, planar arm](../docs/browser_planar.png)",
            "",
        ]
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="tiny training budgets")
    ap.add_argument("--planar", type=Path, default=None, help="use this planar controller file")
    ap.add_argument("--icub", type=Path, default=None, help="use this iCub controller file")
    ap.add_argument("--panda", type=Path, default=None, help="use this Panda (URDF) controller file")
    args = ap.parse_args()

    from rhnc.web.browser import browser_page
    from rhnc.web.server import load_served, make_server, routes

    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        paths = {n: _controller(n, args.quick, getattr(args, n), work) for n in ("planar", "icub", "panda")}
        served = load_served([str(p) for p in paths.values()])
        names = [n for n, _ in served]
        srv = make_server(routes(served), port=0)
        srv.serve_in_thread()
        try:
            with browser_page(srv.url) as (page, messages):
                page.evaluate("rhnc.pause()")
                version = page.context.browser.version
                tasks = {
                    task: measure(page, name, ctrl, paths[task], work) for task, (name, ctrl) in zip(paths, served)
                }
                for task, name in zip(("planar", "icub"), names):
                    screenshot(page, name, DOCS / f"browser_{task}.png")
                if messages:
                    raise RuntimeError(f"console errors: {messages}")
        finally:
            srv.shutdown()
            srv.server_close()
    data = {
        "chromium": version,
        "states": 10_000,
        "quick": args.quick,
        "controllers": {k: str(v.relative_to(ROOT)) if v.is_relative_to(ROOT) else v.name for k, v in paths.items()},
        "tasks": tasks,
    }
    write_result("browser", data, section(data))
    for task, r in tasks.items():
        print(task, r)


if __name__ == "__main__":
    main()
