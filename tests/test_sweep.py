"""Sweeps: file validation, the Pareto front, and whole sweeps on a Ray cluster this module starts on 127.0.0.1.

The cluster (``ray start --head --block``, its own session, ports chosen free,
a token of its own) is started once for the module and stopped by signalling
the processes of its session. The sweeps run as ``rhnc sweep`` subprocesses,
as a user runs them; their figures are checked against single trainings and
``rhnc track`` runs of the same points, done apart from the sweep.
"""

from __future__ import annotations

import csv
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from rhnc.analysis.sweep import load_sweep, pareto_front
from rhnc.cli.main import main
from rhnc.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
BASE = ROOT / "configs" / "planar_track.toml"
TINY = {"train.steps": 40, "train.batch": 64, "train.validation": 128, "train.eval_every": 20, "policy.hidden": 8}


def _toml(value) -> str:
    return json.dumps(value)  # numbers, strings, booleans and lists of them read the same in TOML


def write_sweep(
    path: Path,
    grid: dict,
    points: list[dict] = (),
    set_: dict | None = None,
    evaluate: str = 'motions = ["lissajous"]\nduration = 1.0',
) -> Path:
    """A sweep file over the planar task with tiny budgets."""
    lines = ["[sweep]", f"base = {_toml(str(BASE))}", "[set]"]
    lines += [f'"{k}" = {_toml(v)}' for k, v in {**TINY, **(set_ or {})}.items()]
    lines += ["[grid]"] + [f'"{k}" = {_toml(v)}' for k, v in grid.items()]
    for p in points:
        lines += ["[[points]]"] + [f'"{k}" = {_toml(v)}' for k, v in p.items()]
    lines += ["[evaluate]", evaluate]
    path.write_text("\n".join(lines) + "\n")
    return path


# ---- without Ray ----


def test_grid_and_points_expand(tmp_path):
    path = write_sweep(
        tmp_path / "s.toml",
        {"dynamics.horizon": [5, 8], "train.seed": [0, 1, 2]},
        points=[{"cost.r": 0.05}, {"policy.hidden": 0}, {"policy.hidden": [8, 4]}],
    )
    sweep = load_sweep(path)
    assert len(sweep.points) == 9
    assert sweep.points[8].config.policy.layers == (8, 4)  # a list value: two hidden layers
    grid = [(p.config.dynamics.horizon, p.config.train.seed) for p in sweep.points[:6]]
    assert grid == [(5, 0), (5, 1), (5, 2), (8, 0), (8, 1), (8, 2)]
    assert all(p.config.policy.hidden == 8 and p.config.train.steps == 40 for p in sweep.points[:7])
    assert sweep.points[6].config.cost.r == 0.05 and sweep.points[6].config.dynamics.horizon == 25
    bad = sweep.points[7]
    assert bad.config is None and "policy.hidden" in bad.error
    assert set(sweep.varied) == {"dynamics.horizon", "train.seed", "cost.r", "policy.hidden"}
    assert len({p.key for p in sweep.points}) == 9


def test_repeated_point_refused(tmp_path):
    path = write_sweep(tmp_path / "s.toml", {"dynamics.horizon": [5, 8]}, points=[{"dynamics.horizon": 8}])
    with pytest.raises(ConfigError, match="repeats point 1"):
        load_sweep(path)


@pytest.mark.parametrize(
    "grid, evaluate, extra, named",
    [
        ({"policy.hiden": [8]}, "", "", "grid.policy.hiden"),
        ({"policy.hidden": 8}, "", "", "grid.policy.hidden: must be a non-empty list"),
        ({"policy.hidden": [8]}, 'motions = ["circle"]', "", "evaluate.motions"),
        ({"policy.hidden": [8]}, 'targets = ["missing.csv"]', "", "evaluate.targets"),
        ({"policy.hidden": [8]}, "", "[resources]\ncpus = 0", "resources.cpus"),
        ({"policy.hidden": [8]}, "", "[extra]\na = 1", "[extra]: unknown table"),
        ({"policy.hidden": [8]}, "", '[[points]]\nbase = "nowhere.toml"', "points[0].base"),
    ],
)
def test_invalid_sweep_file_refused_before_anything_starts(tmp_path, capsys, grid, evaluate, extra, named):
    path = write_sweep(tmp_path / "s.toml", grid, evaluate=evaluate)
    path.write_text(path.read_text() + extra + "\n")
    out = tmp_path / "out"
    # Nothing listens at this address: reaching it would fail differently, and later.
    assert main(["sweep", str(path), "-o", str(out), "--address", "127.0.0.1:9", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rhnc: error: ") and named in err and "\n" not in err
    assert not out.exists()


def test_pareto_front():
    error = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 2.0, np.nan, 0.5])
    effort = np.array([5.0, 3.0, 3.0, 1.0, 5.0, 3.0, 0.1, 9.0])
    # (3, 3) is beaten by (2, 3); (5, 5) by all but NaN; the two (2, 3) tie and both stay; NaN never counts.
    assert pareto_front(error, effort).tolist() == [True, True, False, True, False, True, False, True]


# ---- on a Ray cluster ----


@dataclass(frozen=True)
class Cluster:
    address: str
    env: dict
    session: int


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _session_processes(session: int) -> list[tuple[int, str]]:
    """(pid, command line) of every process in a session (the cluster's: all started by this module)."""
    out = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            stat = Path(f"/proc/{d}/stat").read_text()
            cmd = Path(f"/proc/{d}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[3]) == session:
            out.append((int(d), cmd))
    return out


@pytest.fixture(scope="module")
def cluster():
    """A one-node Ray cluster on 127.0.0.1 with 2 CPUs, started with ``ray start --head`` and stopped afterwards."""
    ray_bin = Path(sys.executable).with_name("ray")
    if not ray_bin.exists():
        pytest.fail(f"{ray_bin} is missing: pip install 'rhnc[sweep]'")
    tmp = Path(tempfile.mkdtemp(prefix="rhnc-ray-"))  # short: Ray's unix sockets live under it
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")]),
        "RAY_AUTH_TOKEN": secrets.token_hex(32),  # a token of this cluster's own
        "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",  # one node: bind and advertise the loopback address
        "RAY_GRACEFUL_SHUTDOWN_DRAIN_TIMEOUT_S": "0",
    }
    port = _free_port()
    log = tmp / "ray_start.log"
    proc = subprocess.Popen(
        [
            str(ray_bin),
            "start",
            "--head",
            "--block",
            "--node-ip-address",
            "127.0.0.1",
            "--port",
            str(port),
            "--num-cpus",
            "2",
            "--temp-dir",
            str(tmp),
            "--disable-usage-stats",
            "--include-dashboard",
            "false",
            "--dashboard-port",
            str(_free_port()),
            "--dashboard-agent-listen-port",
            str(_free_port()),
        ],
        env=env,
        start_new_session=True,
        stdout=open(log, "w"),
        stderr=subprocess.STDOUT,
    )
    try:
        deadline = time.monotonic() + 180
        while "Ray runtime started" not in log.read_text():
            if proc.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"ray start failed:\n{log.read_text()[-2000:]}")
            time.sleep(0.5)
        yield Cluster(address=f"127.0.0.1:{port}", env=env, session=proc.pid)
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            pass
        for pid, _ in _session_processes(proc.pid):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        proc.wait(10)
        shutil.rmtree(tmp, ignore_errors=True)


# The sweep's command line, with Python's own SIGINT handler: a suite started in the background by a
# non-interactive shell inherits SIGINT ignored, and the sweep would then never see an interrupt.
_CLI = "import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); from rhnc.cli.main import main; "
_CLI += "sys.exit(main(sys.argv[1:]))"


def sweep_cli(cluster: Cluster, path: Path, out: Path, *extra: str, popen: bool = False):
    cmd = [sys.executable, "-c", _CLI, "sweep", str(path), "-o", str(out), "--address", cluster.address, *extra]
    if popen:
        return subprocess.Popen(cmd, env=cluster.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return subprocess.run(cmd, env=cluster.env, capture_output=True, text=True, timeout=900)


def read_rows(out: Path) -> list[dict]:
    with open(out / "sweep.csv", newline="") as fh:
        return list(csv.DictReader(fh))


SINGLE = """
import json, sys
from rhnc.config import load_config, with_overrides
from rhnc.training.trainer import train
overrides = json.loads(sys.argv[1])
trained = train(with_overrides(load_config(sys.argv[2]), overrides))
print(json.dumps({"val_cost": trained.val_cost, "reference_cost": trained.reference_cost}))
"""


@pytest.mark.slow  # a Ray cluster and several trainings: the slow tier (make test-all)
def test_tiny_sweep_matches_single_trainings(cluster, tmp_path):
    path = write_sweep(tmp_path / "s.toml", {"dynamics.horizon": [5, 8], "train.seed": [0, 1]})
    out = tmp_path / "out"
    r = sweep_cli(cluster, path, out)  # with the progress bar
    assert r.returncode == 0, r.stderr
    assert "4 points ok, 0 failed" in r.stdout and "4/4" in r.stderr and "best rms_error_m" in r.stderr
    rows = read_rows(out)
    assert [(row["dynamics.horizon"], row["train.seed"], row["status"]) for row in rows] == [
        ("5", "0", "ok"),
        ("5", "1", "ok"),
        ("8", "0", "ok"),
        ("8", "1", "ok"),
    ]
    for name in ("sweep.json", "sweep_fields.png", "sweep_tradeoff.png"):
        assert (out / name).stat().st_size > 0
    record = json.loads((out / "sweep.json").read_text())
    assert record["ok"] == 4 and len(record["points"]) == 4

    # Point 2 again, apart from Ray: its training in a fresh process, its tracking by `rhnc track`.
    row = rows[2]
    single = subprocess.run(
        [sys.executable, "-c", SINGLE, json.dumps({**TINY, "dynamics.horizon": 8, "train.seed": 0}), str(BASE)],
        env=cluster.env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert single.returncode == 0, single.stderr
    single = json.loads(single.stdout.strip().splitlines()[-1])
    assert float(row["val_cost"]) == pytest.approx(single["val_cost"], rel=1e-5)
    assert float(row["reference_cost"]) == pytest.approx(single["reference_cost"], rel=1e-12)
    assert float(row["val_gap"]) == pytest.approx(single["val_cost"] / single["reference_cost"] - 1, rel=1e-4)
    track = subprocess.run(
        [
            sys.executable,
            "-m",
            "rhnc.cli",
            "track",
            str(out / row["controller"]),
            "--target",
            "lissajous",
            "--seed",
            "0",
            "--duration",
            "1",
            "-o",
            str(tmp_path / "track"),
        ],
        env=cluster.env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert track.returncode == 0, track.stderr
    metrics = json.loads((tmp_path / "track" / "metrics.json").read_text())
    for name in ("rms_error_m", "max_error_m", "effort"):
        assert float(row[name]) == pytest.approx(metrics[name], rel=1e-12)
    assert int(row["joint_limit_violations"]) == metrics["joint_limit_violations"]


@pytest.mark.slow  # a Ray cluster and several trainings: the slow tier (make test-all)
def test_failing_point_and_killed_worker(cluster, tmp_path):
    """A point with an invalid override fails alone; a point whose worker is killed is rerun by Ray."""
    path = write_sweep(
        tmp_path / "s.toml", {"dynamics.horizon": [5, 6, 7]}, points=[{"policy.hidden": 0}], set_={"train.steps": 100}
    )
    out = tmp_path / "out"
    proc = sweep_cli(cluster, path, out, "--quiet", popen=True)
    victim = None
    deadline = time.monotonic() + 300
    while victim is None and proc.poll() is None and time.monotonic() < deadline:
        running = [(pid, cmd) for pid, cmd in _session_processes(cluster.session) if cmd.startswith("ray::rhnc-sweep-")]
        if running:
            victim = running[0]
            os.kill(victim[0], signal.SIGKILL)
        time.sleep(0.05)
    stdout, stderr = proc.communicate(timeout=600)
    assert victim is not None, "no point was seen running"
    assert proc.returncode == 0, stderr
    rows = read_rows(out)
    assert [row["status"] for row in rows] == ["ok", "ok", "ok", "failed"]
    assert "policy.hidden" in rows[3]["error"]
    key = victim[1].split()[0].removeprefix("ray::rhnc-sweep-")
    result = json.loads((out / "points" / key / "result.json").read_text())
    assert result["status"] == "ok" and result["worker"]["pid"] != victim[0]  # finished by another worker


@pytest.mark.slow  # a Ray cluster and several trainings: the slow tier (make test-all)
def test_resume_after_interruption(cluster, tmp_path):
    # points of a few seconds each, one at a time: the interrupt lands while the sweep is still running
    path = write_sweep(tmp_path / "s.toml", {"dynamics.horizon": [5, 6, 7, 8]}, set_={"train.steps": 1500})
    out = tmp_path / "out"
    proc = sweep_cli(cluster, path, out, "--max-parallel", "1", "--quiet", popen=True)
    deadline = time.monotonic() + 300
    while not list(out.glob("points/*/result.json")) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=120)
    assert proc.returncode == 130
    done = {p.parent.name: p.stat().st_mtime_ns for p in out.glob("points/*/result.json")}
    assert 1 <= len(done) < 4
    assert [row["status"] for row in read_rows(out)].count("ok") == len(done)

    again = sweep_cli(cluster, path, out, "--quiet")
    assert again.returncode == 2 and "--resume" in again.stderr  # a directory with results is not overwritten
    again = sweep_cli(cluster, path, out, "--resume", "--quiet")
    assert again.returncode == 0, again.stderr
    assert f"4 points ok, 0 failed, {len(done)} resumed" in again.stdout
    assert {k: (out / "points" / k / "result.json").stat().st_mtime_ns for k in done} == done  # not rerun
    assert [row["status"] for row in read_rows(out)] == ["ok"] * 4
