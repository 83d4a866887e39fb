"""Controller files: exact round trip; every kind of damage refused with a message naming it; no pickle."""

import json
import os
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from rhnc.cli.main import main
from rhnc.config import PROBLEM_SECTIONS, RUN_SECTIONS, config_to_dict
from rhnc.errors import ControllerFileError
from rhnc.policy.files import FORMAT, MAX_ABS, VERSION, load_controller, save_controller


def members(path):
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def rewrite(src, dst, change):
    """Copy controller file ``src`` to ``dst`` with ``change(members)`` applied (a valid zip, altered content)."""
    data = members(src)
    change(data)
    with open(dst, "wb") as fh:
        np.savez(fh, **data)
    return dst


def test_round_trip(small_trained, small_controller_file, tmp_path):
    for path, with_opt in (
        (small_controller_file, True),
        (save_controller(tmp_path / "a" / "c.npz", small_trained), False),
    ):
        d = load_controller(path)
        for k in ("W1", "b1", "W2", "b2"):
            np.testing.assert_array_equal(d.params[k], np.asarray(small_trained.params[k]))
            assert d.params[k].dtype == np.asarray(small_trained.params[k]).dtype
        np.testing.assert_array_equal(d.scale, np.asarray(small_trained.scale))
        assert config_to_dict(d.config) == config_to_dict(small_trained.config)
        assert d.training["steps"] == small_trained.steps_done
        assert d.training["history"] == json.loads(json.dumps(small_trained.history))
        assert len(d.opt_state) == (len(small_trained.opt_state) if with_opt else 0)
        for a, b in zip(d.opt_state, small_trained.opt_state):
            np.testing.assert_array_equal(a, np.asarray(b))
    assert not list(tmp_path.rglob("*.tmp"))  # written under a temporary name, then renamed


def test_format_is_plain_npz(small_controller_file):
    """Only plain arrays: every member is a .npy whose dtype holds no Python objects."""
    with zipfile.ZipFile(small_controller_file) as z:
        assert all(n.endswith(".npy") for n in z.namelist())
    data = members(small_controller_file)
    assert str(data["format"]) == FORMAT and int(data["version"]) == VERSION
    assert not any(a.dtype.hasobject for a in data.values())
    meta = json.loads(str(data["meta"]))
    assert set(meta) == {"config", "training", "run", "rhnc_version"}
    # the lifecycle: the controller's identity, the run's defaults and the training record apart
    assert set(meta["config"]) <= set(PROBLEM_SECTIONS) and set(meta["run"]) == set(RUN_SECTIONS)
    assert "train" in meta["training"] and "train" not in meta["config"]


def _set(key, value):
    def change(d):
        d[key] = value

    return change


def _drop(key):
    def change(d):
        del d[key]

    return change


def _edit(key, fn):
    def change(d):
        d[key] = fn(d[key].copy())

    return change


def _poke(key, value):
    def put(a):
        a.flat[3] = value
        return a

    return _edit(key, put)


def _meta(fn):
    def change(d):
        meta = json.loads(str(d["meta"]))
        fn(meta)
        d["meta"] = np.array(json.dumps(meta))

    return change


BAD_CONTENT = {
    "newer version": (_set("version", np.array(VERSION + 1)), f"newer rhnc (format version {VERSION + 1})"),
    "version not an integer": (_set("version", np.array("one")), "invalid format version"),
    "version zero": (_set("version", np.array(0)), "invalid format version 0"),
    "foreign format": (_set("format", np.array("something-else")), "not an rhnc controller file (format"),
    "no format": (_drop("format"), "no 'format' member"),
    "no meta": (_drop("meta"), "no 'meta' member"),
    "missing W2": (_drop("W2"), "missing array 'W2'"),
    "missing scale": (_drop("scale"), "missing array 'scale'"),
    "garbage meta": (_set("meta", np.array("{config: [oops")), "corrupt metadata (JSONDecodeError"),
    "meta not a string": (_set("meta", np.arange(3.0)), "corrupt metadata"),
    "meta without config": (_meta(lambda m: m.pop("config")), "corrupt metadata (KeyError"),
    "invalid config": (_meta(lambda m: m["config"]["dynamics"].update(dt=-1.0)), "task config is invalid (dynamics.dt"),
    "config of another size": (
        _meta(lambda m: m["config"]["policy"].update(hidden=16)),
        "array 'W1' has shape (25, 32, 6), expected (25, 16, 6)",
    ),
    "transposed W1": (_edit("W1", lambda a: np.ascontiguousarray(a.transpose(0, 2, 1))), "array 'W1' has shape"),
    "NaN weight": (_poke("W2", np.nan), "array 'W2' holds non-finite values"),
    "infinite scale": (_poke("scale", np.inf), "array 'scale' holds non-finite values"),
    "huge weight": (_poke("b1", 10 * MAX_ABS), "array 'b1' holds implausibly large values"),
    "integer weights": (_edit("b2", lambda a: a.astype(np.int64)), "array 'b2' has dtype int64"),
    "missing u_max": (_drop("u_max"), "missing array 'u_max'"),
    "u_max of another size": (_set("u_max", np.ones(3)), "array 'u_max' has shape (3,), expected (2,)"),
    "zero u_max": (_set("u_max", np.array([1.0, 0.0])), "array 'u_max' must be positive"),
}


def test_version_1_file_reads_with_the_config_bound(small_controller_file, tmp_path):
    """Version 1 had no ``u_max`` member: every component takes ``bounds.u_max`` of its config."""

    def as_v1(d):
        d["version"] = np.array(1)
        del d["u_max"]

    old = load_controller(rewrite(small_controller_file, tmp_path / "v1.npz", as_v1))
    np.testing.assert_array_equal(old.u_max, np.full(2, old.config.bounds.u_max))
    new = load_controller(rewrite(small_controller_file, tmp_path / "v2.npz", _set("u_max", np.array([0.5, 2.0]))))
    np.testing.assert_array_equal(new.u_max, [0.5, 2.0])
    np.testing.assert_array_equal(old.params["W1"], new.params["W1"])


@pytest.mark.parametrize("case", list(BAD_CONTENT))
def test_bad_content_refused(small_controller_file, tmp_path, case):
    change, message = BAD_CONTENT[case]
    path = rewrite(small_controller_file, tmp_path / "bad.npz", change)
    with pytest.raises(ControllerFileError) as err:
        load_controller(path)
    assert message in str(err.value) and str(path) in str(err.value)


def damaged_files(src, tmp_path):
    """(label, path, expected message) for damage done to the bytes of a good file."""
    raw = src.read_bytes()
    out = []

    def put(label, data, message):
        path = tmp_path / f"{label}.npz"
        path.write_bytes(data)
        out.append((label, path, message))

    for cut in (0, 3, 100, len(raw) // 2, len(raw) - 1):
        put(
            f"truncated_{cut}",
            raw[:cut],
            {0: "empty file", 3: "truncated controller file (3 bytes)"}.get(cut, "truncated or corrupt"),
        )
    # a flipped byte inside the array data of W1 (after its .npy header): the member's CRC-32 catches it
    with zipfile.ZipFile(src) as z:
        info = z.getinfo("W1.npy")
    name_len, extra_len = np.frombuffer(raw[info.header_offset + 26 : info.header_offset + 30], "<u2")
    start = info.header_offset + 30 + int(name_len) + int(extra_len) + 128 + 17  # past the 128-byte .npy header
    flipped = bytearray(raw)
    flipped[start] ^= 0x10
    put("flipped_W1", bytes(flipped), "Bad CRC-32")
    put("text", b"W1 = [1, 2, 3]\n", "not a zip archive")
    np.save(tmp_path / "single.npy", np.zeros(3))
    put("npy", (tmp_path / "single.npy").read_bytes(), "not a zip archive")
    with zipfile.ZipFile(tmp_path / "other.zip", "w") as z:
        z.writestr("hello.txt", "not a controller")
    put("other_zip", (tmp_path / "other.zip").read_bytes(), "not an rhnc controller file (no 'format' member)")
    np.savez(tmp_path / "other.npz", a=np.ones(2))
    put("other_npz", (tmp_path / "other.npz").read_bytes(), "not an rhnc controller file (no 'format' member)")
    return out


def test_damaged_bytes_refused(small_controller_file, tmp_path):
    for label, path, message in damaged_files(small_controller_file, tmp_path):
        with pytest.raises(ControllerFileError) as err:
            load_controller(path)
        assert message in str(err.value), label


def test_every_flipped_byte_refused_or_harmless(small_controller_file, tmp_path, rng):
    """A flip anywhere either is refused with ControllerFileError or leaves the content intact (zip dates, padding)."""
    raw = small_controller_file.read_bytes()
    good = load_controller(small_controller_file)
    path = tmp_path / "flip.npz"
    positions = np.concatenate(
        [rng.choice(len(raw), 300, replace=False), np.arange(60), np.arange(len(raw) - 120, len(raw))]
    )
    refused = 0
    for pos in positions:
        data = bytearray(raw)
        data[pos] ^= 1 << int(rng.integers(8))
        path.write_bytes(bytes(data))
        try:
            d = load_controller(path)
        except ControllerFileError:
            refused += 1
            continue
        for k in ("W1", "b1", "W2", "b2"):
            np.testing.assert_array_equal(d.params[k], good.params[k])
        np.testing.assert_array_equal(d.scale, good.scale)
        assert config_to_dict(d.config) == config_to_dict(good.config)
    assert refused > len(positions) // 2  # the rest hit zip timestamps, attributes or header padding


class _Trap:
    """Unpickling this would create a marker file: proof that a file's objects were executed."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_pickled_member_never_executed(small_controller_file, tmp_path):
    marker = tmp_path / "executed"
    data = members(small_controller_file)
    data["meta"] = np.array([_Trap(str(marker))], dtype=object)
    path = tmp_path / "pickled.npz"
    np.savez(path, **data)  # savez pickles object arrays
    with pytest.raises(ControllerFileError, match="pickled Python objects"):
        load_controller(path)
    assert not marker.exists()


def test_missing_file(tmp_path):
    with pytest.raises(ControllerFileError, match="no such controller file"):
        load_controller(tmp_path / "nope.npz")


def _bad_files(small_controller_file, tmp_path):
    files = [p for _, p, _ in damaged_files(small_controller_file, tmp_path)]
    for case in ("newer version", "garbage meta", "transposed W1", "NaN weight", "missing W2"):
        files.append(rewrite(small_controller_file, tmp_path / f"{case.replace(' ', '_')}.npz", BAD_CONTENT[case][0]))
    return files + [tmp_path / "missing.npz"]


@pytest.mark.parametrize("command", [["track"], ["export", "--format", "c"], ["export", "--format", "json"]])
def test_cli_refuses_bad_files(small_controller_file, tmp_path, capsys, command):
    for path in _bad_files(small_controller_file, tmp_path):
        out_dir = tmp_path / "out"
        status = main([command[0], str(path), *command[1:], "-o", str(out_dir)])
        err = capsys.readouterr().err
        assert status == 2, path
        assert err.startswith("rhnc: error: ") and err.count("\n") == 1 and "Traceback" not in err, err
        assert str(path) in err
        assert not out_dir.exists()  # refused before anything was written


def test_cli_entry_point_one_line(small_controller_file, tmp_path):
    """The installed command (a fresh interpreter) prints one line and exits 2 on a truncated file."""
    bad = tmp_path / "bad.npz"
    bad.write_bytes(small_controller_file.read_bytes()[:500])
    for args in (
        ["track", str(bad), "-o", str(tmp_path / "o")],
        ["export", str(bad), "--format", "onnx", "-o", str(tmp_path / "o")],
    ):
        out = subprocess.run(
            [sys.executable, "-m", "rhnc.cli", *args],
            capture_output=True,
            text=True,
            timeout=120,
            env={**os.environ, "PYTHONWARNINGS": "ignore"},
        )
        assert out.returncode == 2
        assert out.stderr.count("\n") == 1 and "truncated or corrupt" in out.stderr, out.stderr
