"""A local web server for the page where the user's mouse is the target (``rhnc serve``).

It serves a fixed set of files and nothing else: the page and its scripts
(package data under ``rhnc/web/``), ``controllers.json`` (the list), and for
each controller ``controllers/<name>.json`` (the JSON export,
:func:`rhnc.export.json.policy_json`) and ``controllers/<name>.arm.json`` (the
arm's geometry, limits and constraints, :func:`arm_description`). Every other
path, a directory or a path outside those files gets 404; there is no listing.
All responses are built once, at start.
"""

from __future__ import annotations

import json
import re
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib.resources import files
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np

from rhnc.arms.resolved_rate import JointConstraints
from rhnc.errors import InputError
from rhnc.export.json import load_json, policy_json
from rhnc.factory import arm_for
from rhnc.policy.runtime import Controller, load

__all__ = ["WEB_FILES", "Server", "arm_description", "load_served", "make_server", "routes"]

WEB_FILES = {
    "index.html": "text/html; charset=utf-8",
    "app.js": "text/javascript; charset=utf-8",
    "rhnc.js": "text/javascript; charset=utf-8",
    "style.css": "text/css; charset=utf-8",
}
_JSON = "application/json"
# Cross-origin isolation gives the page a 5 us clock (performance.now) for the controller's time per step.
_HEADERS = {
    "Cache-Control": "no-store",
    "X-Content-Type-Options": "nosniff",
    "Cross-Origin-Opener-Policy": "same-origin",
    "Cross-Origin-Embedder-Policy": "require-corp",
}


def _finite_or_none(a) -> list:
    """A list for JSON, infinite bounds as ``null``."""
    return [None if not np.isfinite(v) else float(v) for v in np.asarray(a, float)]


def arm_description(arm) -> dict:
    """What the page needs to simulate and draw ``arm``: geometry, limits, constraints (``lo <= G q <= hi``).

    The arm's own :meth:`description` gives ``kind``: ``"planar"`` (link lengths), ``"icub"`` (the DH chain) or
    ``"chain"`` (a URDF's serial chain: joint origins, kinds, axes, base and tool). The arms without a
    closed-form inverse also carry the fixed table of feasible configurations their ``project_reachable``
    starts from (:func:`rhnc.arms.reach.joint_table`), so the page finds the same nearest reachable points.
    """
    if not hasattr(arm, "description"):
        raise InputError(f"the page cannot draw a {type(arm).__name__}")
    cons = JointConstraints.of_arm(arm)
    out = {
        "name": arm.name,
        "n_joints": arm.n_joints,
        "nc": arm.nc,
        "q_min": np.asarray(arm.q_min, float).tolist(),
        "q_max": np.asarray(arm.q_max, float).tolist(),
        "q_home": np.asarray(arm.q_home, float).tolist(),
        "qd_max": _finite_or_none(arm.qd_max),
        "workspace_center": np.asarray(arm.workspace_center, float).tolist(),
        "workspace_radius": float(arm.workspace_radius),
        "constraints": {"G": cons.G.tolist(), "lo": _finite_or_none(cons.lo), "hi": _finite_or_none(cons.hi)},
    }
    return {**out, **arm.description()}


def load_served(paths: list[str]) -> list[tuple[str, Controller]]:
    """``(name, controller)`` for each controller file (``.npz`` from rhnc train, or a JSON export).

    Names are the file stems (made URL-safe, numbered when repeated). Minimum-jerk
    controllers are refused (they reach in T stages, they do not track), and so are
    joint-space ones (the page runs the Cartesian loop).
    """
    out, seen = [], set()
    for path in paths:
        ctrl = Controller.from_trained(load_json(path)) if str(path).endswith(".json") else load(path)
        if ctrl.config.task.order != 2:
            raise InputError(f"{path}: a minimum-jerk controller (rhnc minjerk) reaches, it does not track a target")
        if ctrl.depth != 1:
            raise InputError(
                f"{path}: the page runs networks of one hidden layer (the JSON export's); this one has {ctrl.depth}"
            )
        if ctrl.config.task.space != "cartesian":
            raise InputError(
                f"{path}: the page runs Cartesian tracking controllers; this one is {ctrl.config.task.space}-space"
            )
        base = re.sub(r"[^A-Za-z0-9_.-]", "_", Path(path).stem) or "controller"
        name, k = base, 2
        while name in seen:
            name, k = f"{base}-{k}", k + 1
        seen.add(name)
        out.append((name, ctrl))
    return out


def routes(controllers: list[tuple[str, Controller]]) -> dict[str, tuple[str, bytes]]:
    """Every served path and its ``(content type, body)``."""
    web = files("rhnc") / "web"
    table = {f"/{name}": (ctype, (web / name).read_bytes()) for name, ctype in WEB_FILES.items()}
    table["/"] = table["/index.html"]
    listing = []
    for name, ctrl in controllers:
        cfg = ctrl.config
        listing.append(
            {
                "name": name,
                "task": cfg.task.name,
                "arm": cfg.task.arm,
                "nc": int(ctrl.m),
                "dt": ctrl.dt,
                "policy": f"controllers/{name}.json",
                "arm_file": f"controllers/{name}.arm.json",
            }
        )
        doc = policy_json(ctrl, source=name)
        table[f"/controllers/{name}.json"] = (_JSON, json.dumps(doc, allow_nan=False).encode())
        table[f"/controllers/{name}.arm.json"] = (_JSON, json.dumps(arm_description(arm_for(cfg))).encode())
    table["/controllers.json"] = (_JSON, json.dumps(listing).encode())
    return table


class Server(ThreadingHTTPServer):
    """The HTTP server; ``url`` is the page's address."""

    daemon_threads = True

    @property
    def url(self) -> str:
        host, port = str(self.server_address[0]), self.server_address[1]
        return f"http://{host}:{port}/"

    def serve_in_thread(self) -> threading.Thread:
        """Serve from a daemon thread (tests); stop with ``shutdown()``."""
        thread = threading.Thread(target=self.serve_forever, daemon=True)
        thread.start()
        return thread


def make_server(table: dict[str, tuple[str, bytes]], host: str = "127.0.0.1", port: int = 8765) -> Server:
    """A server answering exactly the paths of ``table`` (404 for the rest); port 0 picks a free one."""

    class Handler(BaseHTTPRequestHandler):
        server_version = "rhnc"
        sys_version = ""

        def _answer(self, body: bool) -> None:
            entry = table.get(urlsplit(self.path).path)  # exact match: no directory, no '..', no encoded path
            status, (ctype, data) = (200, entry) if entry else (404, ("text/plain; charset=utf-8", b"not found\n"))
            self.send_response(status)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(data)))
            for k, v in _HEADERS.items():
                self.send_header(k, v)
            self.end_headers()
            if body:
                self.wfile.write(data)

        def do_GET(self) -> None:
            self._answer(True)

        def do_HEAD(self) -> None:
            self._answer(False)

        def log_message(self, format, *args) -> None:  # quiet: the terminal shows the URL, not every request
            pass

    try:
        return Server((host, port), Handler)
    except OSError as exc:
        raise InputError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
