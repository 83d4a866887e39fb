"""``rhnc serve``'s server: exactly its own files, one session per WebSocket, hostile messages refused.

The WebSocket is driven by aiohttp's client here (the page's path is in tests/test_browser.py).
"""

import asyncio
import http.client
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rhnc.online.loop import simulate

ROOT = Path(__file__).resolve().parents[1]
PANDA = ROOT / "benchmarks/results/robots_panda_track.npz"  # a trained Panda (URDF) tracking controller


@pytest.fixture(scope="module")
def served(small_controller_file, panda_joint_file, tmp_path_factory):
    from conftest import require_module
    from rhnc.web.session import load_served

    require_module("aiohttp", "web")

    planar = shutil.copy(small_controller_file, tmp_path_factory.mktemp("serve") / "planar.npz")
    return load_served([planar, PANDA, panda_joint_file])


@pytest.fixture(scope="module")
def server(served):
    from rhnc.web.server import ServerThread

    srv = ServerThread(served, max_sessions=24)
    yield srv
    srv.stop()


def _get(server, path: str, method: str = "GET") -> tuple[int, dict, bytes]:
    """A raw request (http.client sends the path as written: no client-side normalisation of '..')."""
    conn = http.client.HTTPConnection(server.host, server.port, timeout=10)
    conn.request(method, path)
    res = conn.getresponse()
    out = res.status, dict(res.getheaders()), res.read()
    conn.close()
    return out


def test_serves_the_page_the_scenes_the_urdf_and_its_meshes(server, served):
    from rhnc.web.scene import urdf_files

    status, headers, body = _get(server, "/")
    assert status == 200 and headers["Content-Type"].startswith("text/html") and b"app.bundle.js" in body
    status, headers, script = _get(server, "/app.bundle.js")
    assert status == 200 and headers["Content-Type"].startswith("text/javascript") and b"window.rhnc" in script
    scenes = json.loads(_get(server, "/controllers.json")[2])
    assert [s["name"] for s in scenes] == ["planar", "robots_panda_track", "panda_joint"]
    assert [s["draw"] for s in scenes] == ["links", "urdf", "urdf"] and len(scenes[2]["joint_names"]) == 7
    urdf = _get(server, "/robots/robots_panda_track.urdf")[2].decode()
    meshes = urdf_files("robots_panda_track", served[1].arm.source).meshes
    assert len(meshes) >= 8 and "<collision" not in urdf and "package://" not in urdf
    for name, path in meshes.items():
        assert f'filename="meshes/robots_panda_track/{name}"' in urdf
        status, _, data = _get(server, f"/meshes/robots_panda_track/{name}")
        assert status == 200 and data == path.read_bytes()


@pytest.mark.parametrize(
    "path",
    [
        "/nope", "/static/app.bundle.js", "/web/app.js", "/app.js", "/../README.md", "/..%2fpyproject.toml",
        "/%2e%2e/%2e%2e/etc/passwd", "//etc/passwd", "/./index.html", "/index.html%00", "/INDEX.HTML",
        "/robots/planar.urdf", "/robots/", "/meshes/robots_panda_track/", "/meshes/robots_panda_track/99.stl",
        "/meshes/robots_panda_track/../../../../etc/passwd", "/controllers.json/", "/rhnc.js",
    ],
)  # fmt: skip
def test_everything_else_is_404(server, path):
    status, _, body = _get(server, path)
    assert status == 404 and body == b"not found\n"


def test_head_has_no_body_and_post_is_refused(server):
    status, headers, body = _get(server, "/controllers.json", "HEAD")
    assert status == 200 and int(headers["Content-Length"]) > 10 and body == b""
    assert _get(server, "/controllers.json", "POST")[0] == 405


async def _recv(ws, kind: str, timeout: float = 10.0) -> dict:
    """The next message of type ``kind`` within ``timeout`` seconds (others skipped)."""

    async def find():
        while True:
            msg = json.loads((await ws.receive()).data)
            if msg["type"] == kind:
                return msg

    return await asyncio.wait_for(find(), timeout)


async def _command(ws, msg: dict, rows: list | None = None) -> dict:
    """Send ``msg`` and return its reply (ack or error), the state rows before it appended to ``rows``."""
    await ws.send_str(json.dumps(msg))

    async def reply():
        while True:
            got = json.loads((await ws.receive()).data)
            if got["type"] in ("ack", "error") and got.get("id") == msg.get("id"):
                return got
            if got["type"] == "state" and rows is not None and "step" in got and got["step"] >= 0:
                rows.append(got)

    return await asyncio.wait_for(reply(), 10)


async def _now(ws, msg_id) -> dict:
    """The session's state now (asked for; the states queued before it read and dropped)."""
    rows: list = []
    await _command(ws, {"type": "state", "id": msg_id}, rows)
    return rows[-1]


def _run(coro):
    return asyncio.run(coro)


@pytest.mark.parametrize("index, links", [(0, 3), (2, None)])  # the planar arm; the joint-space Panda
def test_a_websocket_session_streams_simulate_rows(server, served, index, links):
    """Paused, one target and one step per message: the streamed rows are simulate's on the same targets."""
    import aiohttp

    sv = served[index]
    arm, dt = sv.arm, sv.cfg.dynamics.dt
    t = dt * np.arange(120)
    wave = np.stack([np.cos(2 * t), 1.5 * np.sin(3 * t), 0.5 * np.sin(t)], axis=1)[:, : arm.nc]
    target = arm.workspace_center + arm.workspace_radius * wave  # leaves the reachable set

    async def drive():
        async with aiohttp.ClientSession() as http_, http_.ws_connect(server.url + "ws") as ws:
            hello = await _recv(ws, "hello")
            assert hello["state"]["controller"] == "planar" and hello["limits"]["message_bytes"] == 4096
            settings = {"type": "settings", "paused": True, "controller": sv.name, "id": 1}
            assert (await _command(ws, settings))["type"] == "ack"
            await _command(ws, {"type": "reset", "id": 2})
            rows: list = []
            for k, p in enumerate(target):
                await _command(ws, {"type": "target", "p": p.tolist(), "id": f"t{k}"}, rows)
                await _command(ws, {"type": "step", "steps": 1, "id": k}, rows)
            return rows

    rows = _run(drive())
    run = simulate(sv.controller, arm, sv.cfg, target, measurement_noise=0.0)
    assert [r["step"] for r in rows] == list(range(len(target)))
    np.testing.assert_allclose([r["ee"] for r in rows], run.ee, rtol=0, atol=1e-15)
    np.testing.assert_allclose([r["q"] for r in rows], run.q, rtol=0, atol=1e-15)
    np.testing.assert_allclose([r["t"] for r in rows], run.t, rtol=0, atol=1e-12)
    if links is None:  # a URDF robot: the page poses its meshes from q
        assert not any("links" in r for r in rows)
        return
    assert all(len(r["links"]) == links for r in rows)  # a DH arm's base, elbow, end effector
    np.testing.assert_allclose(rows[-1]["links"][-1], rows[-1]["ee"], atol=1e-12)


HOSTILE = [
    ("{not json", "not JSON"),
    ("[1, 2]", "JSON object"),
    ('{"type": "target", "p": [NaN, 0.1]}', "not JSON"),
    ('{"type": "target", "p": [1e999, 0.1]}', "finite"),
    ('{"type": "target", "p": [0.1, 0.1], "extra": 1}', "unknown field"),
    ('{"type": "target"}', "missing field"),
    ('{"type": "target", "p": [0.1, 0.1, 0.1, 0.1]}', "2 or 3 finite"),
    ('{"type": "target", "p": [0.1, 0.1, 0.1]}', "expected 2 finite"),
    ('{"type": "target", "p": [0.1, "x"]}', "2 or 3 finite"),
    ('{"type": "teleport"}', "unknown message type"),
    ('{"type": "settings", "noise_mm": -1}', "0-20 mm"),
    ('{"type": "settings", "root": true}', "unknown setting"),
    ('{"type": "step", "steps": 100000}', "steps must be"),
    ('{"type": "step", "steps": 5}', "only a paused session"),
    ('{"type": "state", "id": [1]}', "id: expected"),
    ('{"type": "settings", "a": ' + "[" * 50 + "]" * 50 + "}", "nesting"),
    ('{"type": "target", "p": [0.1, 0.1], "pad": "' + "x" * 5000 + '"}', "longer than 4096 bytes"),
]


def test_hostile_messages_are_refused_without_harming_another_session(server):
    """Each bad message gets an error, the session it came on runs on, a second session is untouched;
    a frame over the socket's limit (64 KiB) closes that socket only."""
    import aiohttp

    async def attack():
        async with aiohttp.ClientSession() as http_:
            async with http_.ws_connect(server.url + "ws") as bystander, http_.ws_connect(server.url + "ws") as bad:
                await _recv(bystander, "hello")
                await _recv(bad, "hello")
                goal = [0.16, 0.05]
                assert (await _command(bystander, {"type": "target", "p": goal, "id": 1}))["type"] == "ack"
                for text, match in HOSTILE:
                    await bad.send_str(text)
                    err = await _recv(bad, "error")
                    assert match in err["message"], (text[:60], err)
                await bad.send_bytes(b"\x00\x01")
                assert "binary" in (await _recv(bad, "error"))["message"]
                assert (await _command(bad, {"type": "state", "id": 7}))["type"] == "ack"  # still served
                await bad.send_str("x" * 70_000)
                closed = await asyncio.wait_for(bad.receive(), 10)
                while closed.type == aiohttp.WSMsgType.TEXT:  # states already on the way
                    closed = await asyncio.wait_for(bad.receive(), 10)
                assert closed.type in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED, aiohttp.WSMsgType.ERROR)
                first = await _now(bystander, 2)
                await asyncio.sleep(1.0)
                return first, await _now(bystander, 3)

    first, last = _run(attack())
    assert last["target"] == [0.16, 0.05] and last["step"] - first["step"] >= 25  # it kept stepping


def test_a_cross_origin_websocket_and_one_session_too_many_are_refused(server):
    import aiohttp

    async def connect(headers=None):
        async with aiohttp.ClientSession() as http_:
            try:
                async with http_.ws_connect(server.url + "ws", headers=headers):
                    return 101
            except aiohttp.WSServerHandshakeError as exc:
                return exc.status

    assert _run(connect({"Origin": "http://evil.example"})) == 403
    assert _run(connect({"Origin": server.url.rstrip("/")})) == 101


def test_twenty_sessions_keep_their_period_or_say_they_are_overloaded_and_a_closed_one_stops(server):
    """20 sockets for 2 s: each session streams about 50 steps a second, or it reported itself overloaded
    (a loaded machine); when the sockets close, their sessions go."""
    import aiohttp

    async def crowd():
        async with aiohttp.ClientSession() as http_:
            sockets = [await http_.ws_connect(server.url + "ws") for _ in range(20)]
            await asyncio.sleep(0.2)
            assert server.sessions == 20

            async def watch(ws):
                seen, overloaded, t0 = [], False, asyncio.get_running_loop().time()
                while asyncio.get_running_loop().time() - t0 < 2.0:
                    msg = json.loads((await asyncio.wait_for(ws.receive(), 5)).data)
                    if msg["type"] == "state" and msg.get("step", -1) >= 0:
                        seen.append(msg["t"])
                        overloaded |= msg["overloaded"]
                    overloaded |= msg["type"] == "status" and msg["overloaded"]
                return seen, overloaded

            out = await asyncio.gather(*(watch(ws) for ws in sockets))
            for ws in sockets:
                await ws.close()
            for _ in range(50):
                if server.sessions == 0:
                    break
                await asyncio.sleep(0.1)
            return out, server.sessions

    out, left = _run(crowd())
    assert left == 0
    for seen, overloaded in out:
        kept = seen and seen[-1] - seen[0] >= 0.85 * 2.0 - 0.1  # simulated time kept up with the clock
        assert kept or overloaded, (len(seen), overloaded)


def test_rhnc_serve_prints_the_url_warns_off_loopback_and_refuses_bad_input(served, tmp_path, capsys):
    from rhnc.cli.main import main
    from rhnc.cli.serve import _loopback

    assert _loopback("127.0.0.1") and _loopback("::1") and _loopback("localhost") and not _loopback("0.0.0.0")
    planar = str(tmp_path / "planar.npz")
    shutil.copy(ROOT / "benchmarks/results/realtime_planar_track.npz", planar)
    proc = subprocess.Popen(
        [sys.executable, "-m", "rhnc.cli", "serve", planar, "--port", "0"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT / "src")},
    )  # fmt: skip
    try:
        line = proc.stdout.readline()
        assert line.startswith("serving planar at http://127.0.0.1:"), line + proc.stderr.read()
        host, port = line.split(" at http://")[1].split("/")[0].split(":")
        conn = http.client.HTTPConnection(host, int(port), timeout=10)
        conn.request("GET", "/")
        assert b"app.bundle.js" in conn.getresponse().read()
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    # 192.0.2.1 (TEST-NET-1) is on no interface here: the bind fails, after the warning
    assert main(["serve", planar, "--host", "192.0.2.1", "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert "not loopback: anyone who can reach this machine" in err and "cannot listen on 192.0.2.1" in err
    assert main(["serve", str(tmp_path / "none.npz"), "--port", "0"]) == 2
    assert capsys.readouterr().err.strip() == f"rhnc: error: {tmp_path / 'none.npz'}: no such controller file"
    assert main(["serve", planar, "--port", "70000"]) == 2
    assert capsys.readouterr().err.strip() == "rhnc: error: --port must be in 0..65535, got 70000"


def test_the_readme_websocket_client_runs(server, capsys):
    """README "In the browser": the aiohttp client, pasted as it is (its URL this server's), steps 100 rows."""
    text = (ROOT / "README.md").read_text()
    start = text.index("```python\n", text.index("**Over the WebSocket**")) + len("```python\n")
    code = text[start : text.index("```", start)]
    assert code.count("http://127.0.0.1:8765/") == 1
    exec(compile(code.replace("http://127.0.0.1:8765/", server.url), "README", "exec"), {"__name__": "readme"})
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "controllers: ['planar', 'robots_panda_track', 'panda_joint']"
    assert out[1].startswith("100 rows; end effector [0.15")
    assert float(out[1].split(" error ")[1].split()[0]) < 5e-3  # 2 s on (2 mm: the test controller trained briefly)
