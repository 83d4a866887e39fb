"""``rhnc serve``: the page, and one closed loop in Python per browser tab, streamed over a WebSocket.

The server (aiohttp) answers a fixed set of paths and nothing else: the page (``/``, ``index.html``,
``style.css``, ``app.bundle.js``), ``controllers.json`` (what each served controller is and how to draw it,
:func:`rhnc.web.scene.scene_description`), for a URDF arm ``robots/<name>.urdf`` and its meshes
``meshes/<name>/<k>.<ext>`` (:func:`rhnc.web.scene.urdf_files`), and the WebSocket ``/ws``. Every other
path gets 404; there is no listing.

Each WebSocket is a :class:`rhnc.web.session.Session`, stepped by its own asyncio task at the control
period, each step streamed to the page as ``{"type": "state", ...}`` (the row of
:meth:`~rhnc.web.session.Session.step`, plus ``links``, the joint positions of a DH arm, ``plan`` when
one was computed, and ``late_ms``, ``overloaded``). A step that starts more than half a period after its
instant is late; a session with a late step in its last second reports ``overloaded`` (a
``{"type": "status"}`` message when that changes) and, if a whole period behind, resynchronises its clock
(the simulation then runs slower than real time, saying so) rather than lagging silently; while overloaded
it computes no predicted plan. A closed socket
cancels its task. Messages from the page are checked by :func:`rhnc.web.protocol.parse_message`; a
refused one is answered with an error to that socket only. A WebSocket from a page of another origin
(another site open in the user's browser) is refused.
"""

from __future__ import annotations

import asyncio
import json
import threading
from collections import deque
from dataclasses import dataclass, field
from importlib.resources import files

from aiohttp import WSMsgType, web

from rhnc.errors import InputError, RhncError
from rhnc.web.protocol import MAX_MESSAGE, MAX_STEPS, ProtocolError, parse_message
from rhnc.web.scene import MESH_TYPES, scene_description, urdf_files
from rhnc.web.session import Session

__all__ = ["BUNDLE", "MAX_SESSIONS", "ServerThread", "make_app", "routes", "serve"]

BUNDLE = "static/app.bundle.js"  # built by `npm ci && npm run build` (make install)
MAX_SESSIONS = 64
_PAGE = {
    "index.html": "text/html; charset=utf-8",
    "style.css": "text/css; charset=utf-8",
    BUNDLE: "text/javascript; charset=utf-8",
}
_HEADERS = {
    "Cache-Control": "no-store",
    "X-Content-Type-Options": "nosniff",
    "Content-Security-Policy": "default-src 'self'; img-src 'self' data: blob:; connect-src 'self'; "
    "style-src 'self' 'unsafe-inline'",
}
_JSON = "application/json"
_LATE = 0.5  # a step starting this many periods after its instant is late
_WINDOW = 50  # steps over which lateness is remembered (1 s at 50 Hz)
_OVERLOAD_STEPS = 3  # late steps in the window that make a session overloaded (one hiccup does not)


def routes(served) -> dict[str, tuple[str, object]]:
    """Every served path and its ``(content type, body)``; a body is bytes, or the path of a mesh file."""
    web_dir = files("rhnc") / "web"
    bundle = web_dir / BUNDLE
    if not bundle.is_file():
        raise InputError(
            f"the page's script {BUNDLE} is not built: run `make install`, or `npm ci && npm run build` "
            "in the source tree (Node.js and npm: apt-get install -y nodejs npm)"
        )
    table: dict[str, tuple[str, object]] = {
        f"/{name.rsplit('/', 1)[-1]}": (ctype, (web_dir / name).read_bytes()) for name, ctype in _PAGE.items()
    }
    table["/"] = table["/index.html"]
    scenes = [scene_description(s) for s in served]
    table["/controllers.json"] = (_JSON, json.dumps(scenes, allow_nan=False).encode())
    for s in served:
        if getattr(s.arm, "kind", "") == "urdf":
            model = urdf_files(s.name, s.arm.source)
            table[f"/robots/{s.name}.urdf"] = ("application/xml", model.urdf)
            for mesh, path in model.meshes.items():
                table[f"/meshes/{s.name}/{mesh}"] = (MESH_TYPES[path.suffix.lower()], path)
    return table


class _Runner:
    """A session's task: steps it at the control period, streams the rows, answers the page's messages."""

    def __init__(self, session: Session, ws: web.WebSocketResponse):
        self.session, self.ws = session, ws
        self.wake = asyncio.Event()
        self.late: deque[bool] = deque(maxlen=_WINDOW)
        self.overloaded = False

    def _frame(self, row: dict, late_s: float) -> dict:
        s = self.session
        out = {
            "type": "state",
            **row,
            "controller": s.current.name,
            "late_ms": 1e3 * late_s,
            "overloaded": self.overloaded,
        }
        if getattr(s.arm, "kind", "") != "urdf":
            out["links"] = s.arm.link_points(row["q"]).tolist()
        if s.settings["plan"] and s.plan is not None and row["step"] == s.plan_step:
            out["plan"] = s.plan
        return out

    async def run(self) -> None:
        """Step at the control period until cancelled; a failure ends this session only, saying why."""
        try:
            await self._run()
        except (ConnectionResetError, asyncio.CancelledError):
            raise
        except Exception as exc:  # noqa: BLE001 - any failure of this loop ends this session, not the server
            await self.ws.send_json({"type": "error", "message": f"the session stopped: {exc}", "id": None})
            await self.ws.close()

    async def _run(self) -> None:
        clock = asyncio.get_running_loop()
        deadline = clock.time()
        while True:
            if self.session.settings["paused"]:
                self.wake.clear()
                await self.wake.wait()
                deadline = clock.time()
                continue
            dt = self.session.dt
            if (wait := deadline - clock.time()) > 0:
                await asyncio.sleep(wait)
                if self.session.settings["paused"]:  # paused while asleep: no step
                    continue
            late = max(0.0, clock.time() - deadline)
            self.late.append(late > _LATE * dt)
            (row,) = self.session.step()
            await self._status(sum(self.late) >= _OVERLOAD_STEPS)
            await self.ws.send_str(json.dumps(self._frame(row, late)))
            deadline += dt
            if clock.time() - deadline > dt:  # a period behind: resynchronise (reported as overloaded)
                deadline = clock.time()

    async def _status(self, overloaded: bool) -> None:
        if overloaded != self.overloaded:
            self.overloaded = overloaded
            self.session.plan_held = overloaded  # the plan is drawn only when the loop keeps its period
            await self.ws.send_json({"type": "status", "overloaded": overloaded, "late_steps": sum(self.late)})

    async def handle(self, data) -> None:
        """Act on one message from the page and answer it (an error changes nothing)."""
        s, msg_id = self.session, None
        try:
            kind, fields, msg_id = parse_message(data)
            name = s.current.name
            if kind == "target":
                s.set_target(fields["p"])
            elif kind == "settings":
                s.configure(**fields)
            elif kind == "reset":
                s.reset()
            elif kind == "step":
                if not s.settings["paused"]:
                    raise ProtocolError("step: only a paused session is stepped by message", msg_id)
                for row in s.step(fields["steps"]):
                    await self.ws.send_str(json.dumps(self._frame(row, 0.0)))
            if s.current.name != name:
                await self.ws.send_json({"type": "scene", "controller": s.current.name})
            if kind == "state":
                await self.ws.send_json({"type": "state", **s.state()})
            self.wake.set()
            await self.ws.send_json({"type": "ack", "of": kind, "id": msg_id})
        except RhncError as exc:
            known = getattr(exc, "id", None)
            await self.ws.send_json({"type": "error", "message": str(exc), "id": msg_id if known is None else known})


def _same_origin(request: web.Request) -> bool:
    """A browser's WebSocket from this server's own page (scripts without an Origin header pass)."""
    origin = request.headers.get("Origin")
    return origin is None or origin in (f"http://{request.host}", f"https://{request.host}")


async def _socket(request: web.Request) -> web.StreamResponse:
    state = request.app[_STATE]
    sessions = state.sessions
    if not _same_origin(request):
        return web.Response(status=403, text="cross-origin WebSocket refused\n")
    if len(sessions) >= state.max_sessions:
        return web.Response(status=503, text=f"too many sessions (at most {state.max_sessions})\n")
    ws = web.WebSocketResponse(max_msg_size=16 * MAX_MESSAGE, compress=False)
    await ws.prepare(request)
    runner = _Runner(Session(state.served), ws)
    sessions.add(runner)
    await ws.send_json({"type": "hello", "controllers": state.scenes, "state": runner.session.state(),
                        "limits": {"message_bytes": MAX_MESSAGE, "steps": MAX_STEPS}})  # fmt: skip
    task = asyncio.create_task(runner.run())
    try:
        async for msg in ws:
            if msg.type in (WSMsgType.TEXT, WSMsgType.BINARY):
                await runner.handle(msg.data)
    finally:
        task.cancel()
        sessions.discard(runner)
        await ws.close()
    return ws


@dataclass
class _State:
    """The application's: the controllers offered, their scene descriptions, the sessions running."""

    served: list
    scenes: list
    sessions: set = field(default_factory=set)
    max_sessions: int = MAX_SESSIONS


_STATE = web.AppKey("rhnc", _State)


def make_app(served, *, max_sessions: int = MAX_SESSIONS) -> web.Application:
    """The aiohttp application serving ``served`` (:func:`rhnc.web.session.load_served`)."""
    table = routes(served)

    async def page(request: web.Request) -> web.StreamResponse:
        entry = table.get(request.path)  # exact match: no directory, no '..', no encoded path
        if entry is None:
            return web.Response(status=404, text="not found\n", headers=_HEADERS)
        ctype, body = entry
        if isinstance(body, bytes):
            return web.Response(body=body, content_type=ctype.split(";")[0], charset=None, headers=_HEADERS)
        return web.FileResponse(body, headers={**_HEADERS, "Content-Type": ctype})  # type: ignore[arg-type]

    app = web.Application(client_max_size=MAX_MESSAGE)
    app[_STATE] = _State(list(served), [scene_description(s) for s in served], max_sessions=max_sessions)
    app.router.add_get("/ws", _socket)
    app.router.add_get("/{path:.*}", page)
    return app


class ServerThread:
    """The server in a background thread with its own event loop (tests, benchmarks); ``url``, ``stop()``."""

    def __init__(self, served, host: str = "127.0.0.1", port: int = 0, **kwargs):
        self._loop = asyncio.new_event_loop()
        self._runner = web.AppRunner(make_app(served, **kwargs), access_log=None)
        self._loop.run_until_complete(self._runner.setup())
        site = web.TCPSite(self._runner, host, port)
        try:
            self._loop.run_until_complete(site.start())
        except OSError as exc:
            raise InputError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
        sock = site._server.sockets[0]  # type: ignore[union-attr]
        self.host, self.port = host, sock.getsockname()[1]
        self._thread = threading.Thread(target=self._loop.run_forever, daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    @property
    def sessions(self) -> int:
        """How many sessions (open WebSockets) the server runs now."""
        return len(self._runner.app[_STATE].sessions)

    def stop(self) -> None:
        asyncio.run_coroutine_threadsafe(self._runner.cleanup(), self._loop).result(timeout=30)
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout=10)
        self._loop.close()


def serve(served, host: str, port: int, on_ready) -> None:
    """Serve until interrupted; ``on_ready(url)`` once listening."""

    async def main() -> None:
        runner = web.AppRunner(make_app(served), access_log=None)
        await runner.setup()
        site = web.TCPSite(runner, host, port)
        try:
            await site.start()
        except OSError as exc:
            raise InputError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
        bound = site._server.sockets[0].getsockname()[1]  # type: ignore[union-attr]
        on_ready(f"http://{host}:{bound}/")
        try:
            await asyncio.Event().wait()
        finally:
            await runner.cleanup()

    asyncio.run(main())
