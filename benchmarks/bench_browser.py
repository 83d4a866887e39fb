"""``rhnc serve``: the server's time per step, its period keeping with many sessions, agreement, screenshots.

For the planar (Cartesian), the iCub (joint space, two hidden layers) and the Panda (Cartesian, URDF) tracking
controllers, each a browser session's closed loop (:class:`rhnc.web.session.Session`, the loop of
``rhnc track``):

- the server's time per control step (the loop, the predicted plan's share, the row), without and with the
  plan, interleaved;
- agreement: the rows of a session, driven directly and over the WebSocket (aiohttp's client), against
  :func:`rhnc.online.loop.simulate` on the same 10 s target sequence (one that leaves the reachable set);
- period keeping: 1, 5, 10 and 20 concurrent WebSocket sessions for 5 s each, against ``rhnc serve`` in its
  own process: the simulated time each advanced per second, its late steps (started more than half a period
  after their instant) and whether it reported itself overloaded;
- screenshots of the page in headless Chromium for the README (``docs/browser_panda.png``,
  ``docs/browser_planar.png``, ``docs/browser_icub.png``).

    python benchmarks/bench_browser.py      # the controllers the benchmarks committed (results/*.npz)
    python benchmarks/bench_browser.py --planar FILE --icub FILE --panda FILE
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import RESULTS, write_result

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
DEFAULTS = {
    "planar": RESULTS / "realtime_planar_track.npz",
    "icub": RESULTS / "realtime_icub_joint.npz",
    "panda": RESULTS / "robots_panda_track.npz",
}
COUNTS = (1, 5, 10, 20)


def _target(arm, rows: int, dt: float) -> np.ndarray:
    """A 10 s path that leaves the workspace ball (and, for the planar arm, the reachable set)."""
    c, r, t = arm.workspace_center, arm.workspace_radius, dt * np.arange(rows)[:, None]
    if arm.nc == 2:
        return c + np.hstack([2.2 * r * np.sin(0.9 * t), 2.0 * r * np.sin(1.3 * t + 0.4)])
    return c + 1.2 * r * np.hstack([np.cos(1.1 * t), np.sin(1.1 * t), 0.5 * np.sin(1.7 * t)])


def step_times(served, steps: int = 500) -> dict:
    """The server's work per streamed step, without and with the plan (interleaved in blocks): wall time of
    the loop step (median, 99th percentile) and CPU time of the step with its frame built and serialised
    (median), which gives the sessions one core keeps at the period (the GIL: one core for all)."""
    from rhnc.web.server import _Runner
    from rhnc.web.session import Session

    sessions = {plan: Session([served]) for plan in (False, True)}
    for plan, s in sessions.items():
        s.configure(plan=plan, motion="lissajous")
        s.step(20)  # warm
    wall: dict[bool, list] = {False: [], True: []}
    cpu: dict[bool, list] = {False: [], True: []}
    for _ in range(steps // 50):
        for plan, s in sessions.items():
            runner = _Runner(s, None)  # only its frame is used: what the server sends per step
            for _ in range(50):
                tic = time.process_time()
                (row,) = s.step()
                json.dumps(runner._frame(row, 0.0))
                cpu[plan].append(time.process_time() - tic)
                wall[plan].append(row["step_ms"])
    period = served.cfg.dynamics.dt
    return {
        ("with_plan" if plan else "loop_only"): {
            "median_ms": float(np.median(wall[plan])),
            "p99_ms": float(np.percentile(wall[plan], 99)),
            "cpu_ms_per_frame": 1e3 * float(np.mean(cpu[plan])),
            "sessions_per_core": float(period / max(np.mean(cpu[plan]), 1e-9)),
        }
        for plan in (False, True)
    } | {"period_ms": 1e3 * period}


def agreement(served, url: str) -> dict:
    """Largest differences of the session's rows, direct and over the WebSocket, from simulate's."""
    import aiohttp

    from rhnc.online.loop import simulate
    from rhnc.web.session import Session

    arm, dt = served.arm, served.cfg.dynamics.dt
    target = _target(arm, 501, dt)
    run = simulate(served.controller, arm, served.cfg, target, measurement_noise=0.0)
    s = Session([served])
    direct = []
    for p in target:
        s.set_target(p)
        direct += s.step()

    async def over_socket():
        rows: list = []
        async with aiohttp.ClientSession() as http_, http_.ws_connect(url + "ws") as ws:

            async def command(msg):
                await ws.send_str(json.dumps(msg))
                while True:
                    got = json.loads((await ws.receive()).data)
                    if got["type"] == "state" and got.get("step", -1) >= 0 and "late_ms" in got:
                        rows.append(got)
                    if got["type"] in ("ack", "error") and got.get("id") == msg["id"]:
                        return got

            await command({"type": "settings", "controller": served.name, "paused": True, "id": "s"})
            await command({"type": "reset", "id": "r"})
            rows.clear()
            for k, p in enumerate(target):
                await command({"type": "target", "p": p.tolist(), "id": 2 * k})
                await command({"type": "step", "steps": 1, "id": 2 * k + 1})
        return rows

    socket = asyncio.run(over_socket())

    def diff(rows, key, want):
        return float(np.abs(np.array([r[key] for r in rows]) - want).max())

    return {
        "steps": len(target),
        "direct_max_ee_m": diff(direct, "ee", run.ee),
        "direct_max_q_rad": diff(direct, "q", run.q),
        "socket_rows": len(socket),
        "socket_max_ee_m": diff(socket, "ee", run.ee),
        "socket_max_q_rad": diff(socket, "q", run.q),
        "target_projected_max_m": float(np.abs(run.target_estimate - target).max()),
    }


def period_keeping(url: str, controller: str, dt: float, count: int, seconds: float = 5.0) -> dict:
    """``count`` concurrent sessions of ``controller`` streaming for ``seconds``: simulated time per second."""
    import aiohttp

    async def crowd():
        async with aiohttp.ClientSession() as http_:
            sockets = [await http_.ws_connect(url + "ws") for _ in range(count)]
            for ws in sockets:
                await ws.send_str(json.dumps({"type": "settings", "controller": controller, "motion": "lissajous"}))

            async def watch(ws):
                clock = asyncio.get_running_loop()
                t_sim, late, over, end = [], 0, False, clock.time() + seconds + 1.0
                while clock.time() < end:
                    msg = json.loads((await ws.receive()).data)
                    if msg["type"] == "state" and msg.get("controller") == controller and "late_ms" in msg:
                        if clock.time() > end - seconds:  # the first second: the controller switch settles
                            t_sim.append((clock.time(), msg["t"]))
                            late += msg["late_ms"] > 0.5e3 * dt  # the server's own criterion
                            over |= msg["overloaded"]
                return t_sim, late, over

            out = await asyncio.gather(*(watch(ws) for ws in sockets))
            for ws in sockets:
                await ws.close()
            return out

    rates, lates, overs = [], [], []
    for t_sim, late, over in asyncio.run(crowd()):
        (w0, s0), (w1, s1) = t_sim[0], t_sim[-1]
        rates.append((s1 - s0) / (w1 - w0))
        lates.append(late / max(1, len(t_sim)))
        overs.append(over)
    return {
        "sessions": count,
        "sim_s_per_s_min": float(min(rates)),
        "sim_s_per_s_median": float(np.median(rates)),
        "late_fraction_max": float(max(lates)),
        "overloaded_sessions": int(sum(overs)),
    }


@contextmanager
def serve_process(paths: list[str]):
    """``rhnc serve`` in its own process (the clients here must not share its interpreter); yields the URL."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "rhnc.cli", "serve", *paths, "--port", "0"], stdout=subprocess.PIPE, text=True
    )
    try:
        line = proc.stdout.readline() if proc.stdout else ""
        if " at http://" not in line:
            raise RuntimeError(f"rhnc serve did not start: {line!r}")
        yield line.split(" at ")[1].split()[0]
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def screenshots(url: str, names: dict[str, str]) -> str:
    """The page for each controller after a few seconds of a scripted motion; returns Chromium's version."""
    from PIL import Image

    from rhnc.web.browser import browser_page

    DOCS.mkdir(parents=True, exist_ok=True)
    with browser_page(url) as (page, messages):
        for task, name in names.items():
            page.evaluate("(n) => rhnc.load(n)", name)
            page.evaluate("rhnc.settings({motion: 'lissajous', paused: false})")
            page.wait_for_timeout(4000)
            page.evaluate("rhnc.settings({paused: true})")
            page.wait_for_timeout(300)
            out = DOCS / f"browser_{task}.png"
            page.screenshot(path=str(out))
            Image.open(out).convert("RGB").quantize(256, method=Image.Quantize.FASTOCTREE).save(out, optimize=True)
        if messages:
            raise RuntimeError(f"console errors: {messages}")
        return page.context.browser.version


def section(data: dict) -> str:
    rows = []
    for task, r in data["tasks"].items():
        st, ag = r["step_times"], r["agreement"]
        keep = " / ".join(
            f"{k['sim_s_per_s_min']:.2f}{'*' if k['overloaded_sessions'] else ''}" for k in r["period_keeping"]
        )
        lo, hi = st["loop_only"], st["with_plan"]
        rows.append(
            f"| {task} ({r['space']}) | {lo['median_ms']:.2f} / {lo['p99_ms']:.1f} | "
            f"{hi['median_ms']:.2f} / {hi['p99_ms']:.1f} | {lo['cpu_ms_per_frame']:.2f} / {hi['cpu_ms_per_frame']:.2f} | "
            f"{lo['sessions_per_core']:.0f} / {hi['sessions_per_core']:.0f} | "
            f"{ag['direct_max_ee_m']:.0e} / {ag['socket_max_ee_m']:.0e} m | {keep} |"
        )
    counts = " / ".join(str(c) for c in COUNTS)
    return "\n".join(
        [
            "## In the browser",
            "",
            (
                "`rhnc serve`: each browser tab a session of the loop of `rhnc track`, stepped by the server at the "
                "control period and streamed over a WebSocket. Server time per step (median / 99th percentile, "
                "ms) without and with the predicted plan; CPU time per streamed step (the step, its frame built "
                "and serialised), without / with the plan, and the sessions one core keeps at the 20 ms period "
                "at that cost (all sessions share one core: the GIL); agreement of the session's rows, driven directly and "
                "over the WebSocket, with `simulate` on the same 10 s target (largest end-effector difference); "
                f"period keeping with {counts} concurrent sessions of the controller for 5 s: the least simulated "
                "time any session advanced per second of wall time (1.00 keeps the period; * some session said "
                f"it was overloaded). Chromium {data['chromium']} for the screenshots. Timings on a shared "
                f"2-core machine, other jobs running (load average {data['load_average']:.1f} at the start, "
                f"{data['load_average_end']:.1f} at the end): "
                "the wall-time columns measure that load as much as the server."
            ),
            "",
            f"| task | loop [ms] | loop + plan [ms] | CPU per step [ms] | sessions per core | agreement direct / socket | sim s per s, {counts} sessions |",
            "|---|---|---|---|---|---|---|",
            *rows,
            "",
            "![the page, Panda](../docs/browser_panda.png)",
            "",
        ]
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    for task, path in DEFAULTS.items():
        ap.add_argument(f"--{task}", type=Path, default=path, help=f"{task} controller file (default: {path.name})")
    args = ap.parse_args()

    from rhnc.web.server import ServerThread
    from rhnc.web.session import load_served

    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        paths = {}
        for task in DEFAULTS:  # the file names are the page's controller names
            paths[task] = Path(tmp) / f"{task}.npz"
            paths[task].write_bytes(getattr(args, task).read_bytes())
        served = dict(zip(DEFAULTS, load_served([str(p) for p in paths.values()])))
        srv = ServerThread(list(served.values()), max_sessions=32)
        try:
            tasks = {}
            for task, sv in served.items():
                tasks[task] = {
                    "space": sv.cfg.task.space,
                    "step_times": step_times(sv),
                    "agreement": agreement(sv, srv.url),
                }
            version = screenshots(srv.url, {"panda": "panda", "planar": "planar", "icub": "icub"})
        finally:
            srv.stop()
        with serve_process([str(p) for p in paths.values()]) as url:
            for task, sv in served.items():
                tic = time.perf_counter()
                tasks[task]["period_keeping"] = [period_keeping(url, sv.name, sv.cfg.dynamics.dt, n) for n in COUNTS]
                print(task, json.dumps(tasks[task]), f"({time.perf_counter() - tic:.0f} s)", flush=True)
    data = {
        "chromium": version,
        "load_average": load,
        "load_average_end": os.getloadavg()[0],
        "controllers": {
            k: str(v.resolve().relative_to(ROOT)) if v.resolve().is_relative_to(ROOT) else v.name
            for k, v in ((k, getattr(args, k)) for k in DEFAULTS)
        },
        "tasks": tasks,
    }
    write_result("browser", data, section(data))


if __name__ == "__main__":
    main()
