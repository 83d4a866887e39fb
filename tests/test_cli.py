"""Command line smoke runs on tiny budgets, with outputs checked against the files they write."""

import csv
import json
import re
import subprocess
import sys

import numpy as np
import pytest

from conftest import PLANAR, ROOT
from rhnc.cli.main import COMMANDS, main


def _tiny_config(tmp_path):
    text = open(PLANAR).read()
    assert "steps = 6000" in text and "validation = 2048" in text
    text = text.replace("steps = 6000", "steps = 40").replace("validation = 2048", "validation = 64")
    path = tmp_path / "tiny.toml"
    path.write_text(text)
    return path


def test_train_then_track_a_csv_target(tmp_path, capsys):
    cfg = _tiny_config(tmp_path)
    ctrl = tmp_path / "c.npz"
    assert main(["train", str(cfg), "-o", str(ctrl), "--steps", "30", "--seed", "2", "--quiet"]) == 0
    assert "wrote" in capsys.readouterr().out
    target = tmp_path / "target.csv"
    ts = np.array([0.0, 0.3, 1.1, 2.0])
    with open(target, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t", "x", "y"])
        for t in ts:
            w.writerow([t, 0.12 + 0.05 * np.sin(t), 0.1 + 0.04 * t])
    out = tmp_path / "run"
    assert main(["track", str(ctrl), "--target-file", str(target), "-o", str(out)]) == 0
    rows = np.genfromtxt(out / "trajectory.csv", delimiter=",", names=True)
    for col in ("t", "target_x", "target_y", "ee_x", "ee_y", "q1", "q2", "qd1", "qd2", "u_x", "u_y"):
        assert col in rows.dtype.names
    assert len(rows) == 101  # 2 s at 50 Hz, both ends
    np.testing.assert_allclose(rows["target_x"][15], 0.12 + 0.05 * np.sin(0.3), atol=1e-9)  # t = 0.3 is a sample
    err = np.hypot(rows["target_x"] - rows["ee_x"], rows["target_y"] - rows["ee_y"])
    m = json.loads((out / "metrics.json").read_text())
    assert m["rms_error_m"] == pytest.approx(np.sqrt(np.mean(err**2)), rel=1e-6)
    assert m["max_error_m"] == pytest.approx(err.max(), rel=1e-6)
    assert m["joint_limit_violations"] == 0 and m["steps"] == 100
    assert (out / "tracking.png").stat().st_size > 10_000


def test_resume_continues_a_checkpoint(tmp_path):
    cfg = _tiny_config(tmp_path)
    ctrl = tmp_path / "c.npz"
    assert main(["train", str(cfg), "-o", str(ctrl), "--steps", "20", "--quiet"]) == 0
    more = tmp_path / "more.npz"
    assert main(["train", str(cfg), "-o", str(more), "--steps", "40", "--resume", str(ctrl), "--quiet"]) == 0
    from rhnc.policy.files import load_controller

    assert load_controller(more).training["steps"] == 40


@pytest.mark.parametrize(
    "edit, message",
    [
        (("horizon = 25", "horizon = 0"), "dynamics.horizon: must be >= 1"),
        (("[bounds]\nu_max = 3.0", "[bounds]"), "bounds.u_max: missing required field"),
        (('energy = "quadratic_quartic"', 'energy = "cubic"'), "cost.energy: must be one of"),
    ],
)
def test_bad_config_gives_one_clear_line(tmp_path, capsys, edit, message):
    text = open(PLANAR).read()
    assert edit[0] in text
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace(*edit))
    assert main(["train", str(bad), "-o", str(tmp_path / "x.npz"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rhnc: error: ") and message in err[0]
    assert not (tmp_path / "x.npz").exists()


def test_bad_target_file_and_arguments(tmp_path, capsys, small_controller_file):
    bad = tmp_path / "t.csv"
    bad.write_text("time,x,y\n0,0,0\n")
    assert main(["track", str(small_controller_file), "--target-file", str(bad), "-o", str(tmp_path / "o")]) == 2
    assert "header must be 't,x,y'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["track", str(small_controller_file), "--duration", "-1", "-o", str(tmp_path / "o")])
    assert exc.value.code == 2
    assert "must be a finite number > 0" in capsys.readouterr().err


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_explains_its_options(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    out = " ".join(capsys.readouterr().out.split())  # argparse wraps lines
    assert out.startswith("usage: rhnc " + command)
    from rhnc.cli.main import build_parser

    sub = next(a for a in build_parser()._actions if a.choices and command in a.choices).choices[command]
    for action in sub._actions:
        if action.dest == "help":
            continue
        assert action.help, f"{command} {action.dest}: no help text"
        for opt in action.option_strings:
            assert opt in out
        for choice in action.choices or ():
            assert str(choice) in out, f"{command} {action.dest}: choice {choice} not listed"


def test_entry_point_runs_in_a_fresh_process(tmp_path):
    res = subprocess.run(
        [sys.executable, "-m", "rhnc.cli", "track", str(tmp_path / "none.npz"), "-o", str(tmp_path)],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 2
    assert res.stderr.strip() == f"rhnc: error: {tmp_path / 'none.npz'}: no such controller file"


@pytest.mark.slow
def test_demo_smoke(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "-o", str(out), "--steps", "30", "--config", str(PLANAR)]) == 0
    assert (
        capsys.readouterr().out.strip().splitlines()[-1]
        == f"play with it in the browser: rhnc serve {out / 'planar_track.npz'}"
    )
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) == {"random_accel", "turns", "jumps", "lissajous", "static"}
    assert all(m["joint_limit_violations"] == 0 for m in summary.values())
    assert (out / "lissajous" / "tracking.gif").stat().st_size > 10_000
    assert (out / "training.png").exists()


def test_a_minimum_jerk_controller_is_not_tracked(tmp_path, capsys):
    from rhnc.config import load_config, with_overrides
    from rhnc.policy.files import save_controller
    from rhnc.training.trainer import train

    cfg = with_overrides(
        load_config(ROOT / "configs/planar_minjerk.toml"),
        {
            "train.steps": 1,
            "train.eval_every": 1,
            "train.validation": 8,
            "train.batch": 8,
            "policy.hidden": 4,
            "dynamics.horizon": 5,
        },
    )
    path = save_controller(tmp_path / "mj.npz", train(cfg))
    assert main(["track", str(path), "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "minimum-jerk" in err[0] and "rhnc minjerk" in err[0]


def test_robots_lists_the_example_robot_data_chains(capsys):
    assert main(["robots"]) == 0
    lines = {line.split()[0]: line for line in capsys.readouterr().out.splitlines()}
    assert "base panda_link0;" in lines["panda"] and "panda_hand_tcp (7 joints)" in lines["panda"]
    assert "base base_link;" in lines["so101"] and "gripper_frame_link (5 joints)" in lines["so101"]
    assert "j2s6s200_end_effector (6 joints)" in lines["kinova"]
    assert all(" base " in line or " unparsable: " in line for line in lines.values())


def test_robots_lists_a_file_that_does_not_parse(tmp_path, monkeypatch, capsys):
    from rhnc.arms import urdf_source

    good = tmp_path / "a" / "two" / "two.urdf"
    good.parent.mkdir(parents=True)
    good.write_text(
        '<robot name="two"><link name="b"/><link name="m"/><link name="t"/>'
        '<joint name="j1" type="revolute"><parent link="b"/><child link="m"/><axis xyz="0 0 1"/>'
        '<limit lower="-1" upper="1" velocity="1" effort="1"/></joint>'
        '<joint name="j2" type="revolute"><parent link="m"/><child link="t"/><origin xyz="0.1 0 0"/>'
        '<axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="1" effort="1"/></joint></robot>'
    )
    bad = tmp_path / "a" / "broken" / "broken.urdf"
    bad.parent.mkdir()
    bad.write_text("<robot name='broken'><link name='x'>")
    monkeypatch.setattr(urdf_source, "_robots_dir", lambda: tmp_path)
    assert main(["robots"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split() == ["broken", "unparsable:", *out[0].split()[2:]] and "not well-formed" in out[0]
    assert out[1].split() == ["two", "base", "b;", "tips", "t", "(2", "joints)"]


@pytest.mark.parametrize("command", COMMANDS)
def test_help_says_each_default_once(command, capsys):
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = capsys.readouterr().out
    assert "(default: None)" not in text
    options = re.split(r"\n  (?=-)", text)  # one chunk per option, its wrapped help included
    for chunk in options:
        assert len(re.findall(r"\(?default[: ]", chunk)) <= 1, chunk


def test_a_singular_home_is_one_warning_line(tmp_path, capsys):
    text = (ROOT / "configs" / "so101_track.toml").read_text()
    start, end = text.index("\n[arm]\n"), text.index("\n[dynamics]\n")
    text = (
        text[:start] + '\n[arm]\nurdf = "example-robot-data:kinova"\ntip_link = "j2s6s200_end_effector"\n' + text[end:]
    )
    cfg = tmp_path / "kinova.toml"
    cfg.write_text(text)
    assert main(["train", str(cfg), "-o", str(tmp_path)]) == 2  # stops at the output (a directory)
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("rhnc: warning: kinova: q_home (default: the middle of the limits) is near a singularity")
    assert "smallest singular value of the position Jacobian is" in err[0]
    assert err[1].startswith("rhnc: error: ") and len(err) == 2
