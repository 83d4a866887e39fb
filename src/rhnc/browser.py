"""Driving the served page in headless Chromium (Playwright): what the tests and the browser benchmark share.

Chromium comes from the system's packages (Debian: ``apt-get install -y
chromium``), not from Playwright's own download. The flags keep it from
opening connections of its own (updates, sync), so it runs on a closed network.
"""

from __future__ import annotations

import shutil
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from .errors import InputError

__all__ = ["CHROMIUM_ARGS", "browser_page", "chromium_path", "js_closed_loop", "js_control"]

CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]
_INSTALL = "install it with: apt-get update && apt-get install -y chromium (Debian/Ubuntu), then pip install 'rhnc[browser]'"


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
    :func:`rhnc.simulate.simulate` records them.
    """
    rows = page.evaluate(
        """async ([name, target]) => {
            const m = await import("./rhnc.js");
            const get = (u) => fetch(u).then((r) => r.json());
            const [doc, arm] = await Promise.all([get(`controllers/${name}.json`), get(`controllers/${name}.arm.json`)]);
            return m.simulate(new m.Policy(doc), m.makeArm(arm), doc.config, target);
        }""", [name, np.asarray(target, float).tolist()])
    return {k: np.array([r[k] for r in rows], dtype=float) for k in ("t", "ee", "q", "u", "goal")}
