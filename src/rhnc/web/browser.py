"""Driving the served page in headless Chromium (Playwright): what the tests and the browser benchmark share.

Chromium comes from the system's packages (Debian: ``apt-get install -y
chromium``), not from Playwright's own download. The flags keep it from
opening connections of its own (updates, sync), so it runs on a closed network.
"""

from __future__ import annotations

import csv
import shutil
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from rhnc.errors import InputError
from rhnc.online.targets import load_target_csv, resample
from rhnc.policy.runtime import load

__all__ = ["CHROMIUM_ARGS", "browser_page", "chromium_path", "js_closed_loop", "js_control"]

CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
_INSTALL = (
    "install it with: apt-get update && apt-get install -y chromium (Debian/Ubuntu), then pip install 'rhnc[browser]'"
)


def chromium_path() -> str:
    """The system Chromium's executable, or an :class:`InputError` saying how to install it."""
    for name in ("/usr/bin/chromium", "/usr/bin/chromium-browser"):
        if Path(name).is_file():
            return name
    found = shutil.which("chromium") or shutil.which("chromium-browser")
    if found:
        return found
    raise InputError(f"no Chromium found (/usr/bin/chromium); {_INSTALL}")


@contextmanager
def browser_page(url: str, *, width: int = 1280, height: int = 760):
    """A headless Chromium page opened at ``url`` once ``window.rhnc.ready`` resolved.

    Yields ``(page, messages)``: ``messages`` collects the console errors and uncaught exceptions.
    """
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as exc:
        raise InputError(f"the browser tests need playwright: pip install 'rhnc[browser]'; {_INSTALL}") from exc
    exe = chromium_path()
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=exe, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": width, "height": height})
            messages: list[str] = []
            page.on("console", lambda m: messages.append(f"console.{m.type}: {m.text}") if m.type == "error" else None)
            page.on("pageerror", lambda e: messages.append(f"uncaught: {e}"))
            page.goto(url)
            page.evaluate("window.rhnc.ready.then(() => true)")
            yield page, messages
        finally:
            browser.close()


def js_control(page, states: np.ndarray) -> np.ndarray:
    """``rhnc.control`` of the loaded controller on every row of ``states`` ``(N, n)`` (NaN and inf carried over)."""
    out = page.evaluate("(xs) => xs.map((x) => window.rhnc.control(x))", np.asarray(states, float).tolist())
    return np.array(out, dtype=float)


def js_closed_loop(page, name: str, target: np.ndarray) -> dict[str, np.ndarray]:
    """The page's loop (``rhnc.js`` ``simulate``) on controller ``name`` over true target positions ``(K+1, nc)``.

    Returns ``t``, ``ee``, ``q``, ``u`` and ``goal`` arrays with one row per control instant, as
    :func:`rhnc.online.loop.simulate` records them.
    """
    rows = page.evaluate(
        """async ([name, target]) => {
            const m = await import("./rhnc.js");
            const get = (u) => fetch(u).then((r) => r.json());
            const [doc, arm] = await Promise.all([get(`controllers/${name}.json`), get(`controllers/${name}.arm.json`)]);
            return m.simulate(new m.Policy(doc), m.makeArm(arm), doc.config, target);
        }""",
        [name, np.asarray(target, float).tolist()],
    )
    return {k: np.array([r[k] for r in rows], dtype=float) for k in ("t", "ee", "q", "u", "goal")}


def probe_states(ctrl, rng: np.random.Generator, count: int = 10_000) -> np.ndarray:
    """States ``(count, n)`` to compare back ends on: half typical, half extreme.

    Typical: normal at the first stage's input scale (a quarter of them shrunk
    by up to 1e-6, the small errors of closed-loop tracking). Extreme: components
    replaced at random by magnitudes from 1e-300 to 1e300 of either sign, 0,
    +-inf and NaN.
    """
    x = rng.normal(size=(count, ctrl.n)) / ctrl.scale[0]
    x[: count // 4] *= 10.0 ** rng.uniform(-6, 0, (count // 4, 1))
    ext, pick = x[count // 2 :], rng.uniform(size=(count - count // 2, ctrl.n))
    huge = 10.0 ** rng.uniform(-300, 300, ext.shape) * rng.choice([-1.0, 1.0], ext.shape)
    ext[pick < 0.3] = huge[pick < 0.3]
    ext[(pick > 0.90) & (pick <= 0.92)] = 0.0
    ext[(pick > 0.92) & (pick <= 0.94)] = -np.inf
    ext[(pick > 0.94) & (pick <= 0.97)] = np.inf
    ext[pick > 0.97] = np.nan
    return x


def track_reference(
    controller: str | Path, position, nc: int, out_dir: str | Path, duration: float = 10.0
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """``rhnc track`` (noise off) on a CSV target sampled from ``position(t)`` ``(nc,)`` every 0.05 s.

    Returns the target positions at the control instants (as ``rhnc track`` resamples
    them) and the columns of the ``trajectory.csv`` it wrote.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "target.csv"
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t", "x", "y", "z"][: nc + 1])
        for t in np.linspace(0.0, duration, round(duration / 0.05) + 1):
            w.writerow([repr(float(t)), *map(repr, np.asarray(position(t), float).tolist())])
    # the command a user runs, in its own process (this module sits below the command line)
    cmd = ["track", str(controller), "--target-file", str(path), "--noise", "0", "-o", str(out / "run")]
    done = subprocess.run([sys.executable, "-m", "rhnc.cli", *cmd], capture_output=True, text=True)
    if done.returncode != 0:
        raise InputError(f"rhnc track failed on {controller}: {done.stderr.strip()}")
    times, pos = load_target_csv(path, nc)
    data = np.genfromtxt(out / "run" / "trajectory.csv", delimiter=",", names=True)
    return resample(times, pos, load(controller).dt), {k: data[k] for k in data.dtype.names or ()}
