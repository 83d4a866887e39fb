"""Driving the served page in headless Chromium (Playwright): what the tests and the browser benchmark share.

WebGL runs on Chromium's software renderer (SwiftShader), so the 3-D scene draws without a GPU.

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

__all__ = ["CHROMIUM_ARGS", "browser_page", "chromium_path", "track_reference"]

CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--use-angle=swiftshader",  # WebGL without a GPU: Chromium's software renderer
    "--enable-unsafe-swiftshader",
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
            page.evaluate("window.rhnc.ready.then(() => true)")  # the first scene built, its meshes loaded
            yield page, messages
        finally:
            browser.close()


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
