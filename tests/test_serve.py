"""The page server: exactly its own files and the controllers given, 404 for everything else."""

import http.client
import json
import os
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from rhnc.config import load_config

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def controller_file(small_controller_file, tmp_path_factory):
    """The shared small planar controller, under the name the page lists."""
    import shutil

    return shutil.copy(small_controller_file, tmp_path_factory.mktemp("serve") / "planar.npz")


@pytest.fixture(scope="module")
def server(controller_file):
    from rhnc.web.server import load_served, make_server, routes

    srv = make_server(routes(load_served([str(controller_file)])), port=0)
    srv.serve_in_thread()
    yield srv
    srv.shutdown()
    srv.server_close()


def _get(server, path: str) -> tuple[int, dict, bytes]:
    """A raw GET (http.client sends the path as written: no client-side normalisation of '..')."""
    host, port = server.server_address[:2]
    conn = http.client.HTTPConnection(host, port, timeout=10)
    conn.request("GET", path)
    res = conn.getresponse()
    out = res.status, dict(res.getheaders()), res.read()
    conn.close()
    return out


def test_serves_the_page_its_scripts_and_the_controller(server, controller_file, tmp_path):
    from rhnc.export.json import load_json
    from rhnc.policy.runtime import load

    status, headers, body = _get(server, "/")
    assert status == 200 and headers["Content-Type"].startswith("text/html") and b"app.js" in body
    assert _get(server, "/index.html")[2] == body
    for script in ("/app.js", "/rhnc.js"):
        status, headers, body = _get(server, script)
        assert status == 200 and headers["Content-Type"].startswith("text/javascript")
        assert body == (ROOT / "src/rhnc/web" / script[1:]).read_bytes()
    listing = json.loads(_get(server, "/controllers.json")[2])
    assert [c["name"] for c in listing] == ["planar"] and listing[0]["arm"] == "planar" and listing[0]["nc"] == 2
    status, _, doc = _get(server, "/controllers/planar.json")
    (tmp_path / "p.json").write_bytes(doc)
    served, original = load_json(tmp_path / "p.json"), load(controller_file)
    for k in ("W1", "b1", "W2", "b2"):  # the JSON export, bit for bit
        np.testing.assert_array_equal(served.params[k], original.params[k])
    arm = json.loads(_get(server, "/controllers/planar.arm.json")[2])
    assert arm["kind"] == "planar" and arm["l1"] == 0.152 and arm["constraints"]["G"] == [[1.0, 0.0], [0.0, 1.0]]


@pytest.mark.parametrize(
    "path",
    [
        "/nope",
        "/controllers/",
        "/controllers",
        "/web/",
        "/web/app.js",
        "/../README.md",
        "/..%2fpyproject.toml",
        "/%2e%2e/%2e%2e/etc/passwd",
        "/controllers/../serve.py",
        "//etc/passwd",
        "/app.js/..",
        "/./app.js",
        "/controllers/planar.npz",
        "/controllers/planar.json/",
        "/serve.py",
        "/rhnc/serve.py",
        "../../etc/passwd",
        "/index.html%00",
        "/APP.JS",
    ],
)
def test_everything_else_is_404(server, path):
    status, _, body = _get(server, path)
    assert status == 404 and body == b"not found\n"


def test_query_strings_are_ignored_and_head_has_no_body(server):
    assert _get(server, "/rhnc.js?v=2")[0] == 200
    host, port = server.server_address[:2]
    conn = http.client.HTTPConnection(host, port, timeout=10)
    conn.request("HEAD", "/controllers.json")
    res = conn.getresponse()
    assert res.status == 200 and int(res.getheader("Content-Length")) > 10 and res.read() == b""
    conn.close()
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(urllib.request.Request(server.url + "controllers.json", data=b"x", method="POST"))
    assert err.value.code == 501  # only GET and HEAD


def test_names_are_made_unique_and_minimum_jerk_is_refused(controller_file, tmp_path):
    from rhnc.errors import InputError
    from rhnc.policy.files import expected_shapes, save_controller
    from rhnc.policy.record import Trained
    from rhnc.web.server import load_served

    assert [n for n, _ in load_served([str(controller_file)] * 3)] == ["planar", "planar-2", "planar-3"]
    cfg = load_config(ROOT / "configs/planar_minjerk.toml")  # untrained (ones): only its task matters here
    arrays = {k: np.ones(shape) for k, shape in expected_shapes(cfg).items()}
    mj = save_controller(
        tmp_path / "mj.npz",
        Trained(config=cfg, params=arrays, scale=arrays.pop("scale"), u_max=arrays.pop("u_max", np.ones(cfg.nc))),
    )
    with pytest.raises(InputError, match="minimum-jerk"):
        load_served([str(mj)])


def test_rhnc_serve_prints_the_url_and_serves(controller_file):
    env_path = str(ROOT / "src")
    proc = subprocess.Popen(
        [sys.executable, "-m", "rhnc.cli", "serve", str(controller_file), "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": env_path},
    )
    try:
        line = proc.stdout.readline()
        assert line.startswith("serving planar at http://127.0.0.1:"), line + proc.stderr.read()
        url = line.split(" at ")[1].split()[0]
        assert b"window.rhnc" in urllib.request.urlopen(url, timeout=10).read()
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(url + "..%2f..%2fetc%2fpasswd", timeout=10)
        assert err.value.code == 404
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_rhnc_serve_refuses_a_missing_file_and_a_bad_port(tmp_path, controller_file, capsys):
    from rhnc.cli.main import main

    assert main(["serve", str(tmp_path / "none.npz"), "--port", "0"]) == 2
    assert capsys.readouterr().err.strip() == f"rhnc: error: {tmp_path / 'none.npz'}: no such controller file"
    assert main(["serve", str(controller_file), "--port", "70000"]) == 2
    assert capsys.readouterr().err.strip() == "rhnc: error: --port must be in 0..65535, got 70000"
