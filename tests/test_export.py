"""Exports against the NumPy runtime: compiled C (double and float), ONNX via onnxruntime, JSON round trip."""

import json
import math
import re
import shutil
import subprocess

import numpy as np
import pytest

from conftest import ROOT, require_module, require_program
from rhnc.cli.main import main
from rhnc.errors import ControllerFileError, InputError
from rhnc.export import export_c, export_json, export_onnx
from rhnc.export.c_harness import CFLAGS, evaluate_c, time_bodies
from rhnc.export.json import load_json
from rhnc.policy import runtime

GCC = shutil.which("gcc")
STRICT = list(CFLAGS) + ["-pedantic", "-Wconversion", "-Wdouble-promotion", "-Wshadow", "-Wstrict-prototypes"]


def needs_gcc(test):
    """The test compiles C: without gcc it fails saying how to install it (it never skips)."""
    import functools

    @functools.wraps(test)
    def run(*args, **kwargs):
        require_program("gcc", "gcc")
        return test(*args, **kwargs)

    return run


@pytest.fixture(scope="module")
def ctrl(small_controller_file):
    return runtime.load(small_controller_file)


@pytest.fixture(scope="module")
def states(ctrl):
    """>= 10,000 states: typical, wide-ranging (subnormal to 1e308), with NaN/inf entries, and edge values."""
    rng = np.random.default_rng(7)
    n, s = ctrl.n, ctrl.scale[0]
    typical = rng.normal(size=(6000, n)) / s * rng.choice([0.01, 0.3, 1.0, 3.0], size=(6000, 1))
    wide = rng.choice([-1.0, 1.0], size=(2000, n)) * 10.0 ** rng.uniform(-320, 308, size=(2000, n))
    bad = rng.normal(size=(2000, n)) / s
    hit = rng.random((2000, n)) < 0.4
    hit[np.arange(2000), rng.integers(n, size=2000)] = True  # at least one non-finite entry per row
    bad[hit] = rng.choice([np.nan, np.inf, -np.inf], size=int(hit.sum()))
    edges = np.array(
        [
            [0.0] * n,
            [-0.0] * n,
            [5e-324] * n,
            [1.7976931348623157e308] * n,
            [-1.7976931348623157e308] * n,
            [1e6 / s.max()] * n,
            [3.4e38] * n,
            [-3.5e38] * n,
        ]
    )
    return np.concatenate([typical, wide, bad, edges])


def _to_precision(X, precision):
    """The states a caller of the float version passes (values beyond float range become +-inf)."""
    if precision == "double":
        return X
    with np.errstate(over="ignore"):
        return X.astype(np.float32).astype(np.float64)


def _check_against_runtime(ctrl, X, u, ok, rtol, law_atol=0.0):
    """Compare a back end's (u, ok) with the NumPy runtime: relative tolerance, U as the scale near zero (plus
    ``law_atol``, per state, for a residual controller's law: :func:`law_rounding`)."""
    ref, ref_ok = ctrl.control(X, return_status=True)
    np.testing.assert_array_equal(ok, ref_ok)
    np.testing.assert_array_equal(u[~ref_ok], 0.0)
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= ctrl.u_max)
    bad = np.abs(u - ref) > rtol * np.abs(ref) + rtol * float(ctrl.u_max.max()) + law_atol
    assert not bad.any(), f"{bad.sum()} commands differ, e.g. {u[bad][:3]} against {ref[bad][:3]}"


@needs_gcc
@pytest.mark.parametrize("precision, rtol", [("double", 1e-9), ("float", 1e-5)])
def test_c_matches_numpy(ctrl, states, tmp_path, precision, rtol):
    src = tmp_path / "gen"
    export_c(ctrl, src, name="arm_ctrl", precision=precision)
    X = _to_precision(states, precision)
    assert len(X) >= 10_000 and not np.isfinite(X).all(axis=1).all()
    u, codes = evaluate_c(src, "arm_ctrl", precision, X)  # compiled with gcc -std=c99 -Wall -Wextra -Werror -O2
    assert set(np.unique(codes)) == {0, 1}
    _check_against_runtime(ctrl, X, u, codes == 0, rtol)


@needs_gcc
@pytest.mark.parametrize("precision", ["double", "float"])
def test_c_code_is_self_contained(ctrl, tmp_path, precision):
    """Strict warnings clean; only <math.h> and <stdint.h>; every file-scope object static const; nothing writable
    in the object (vector, and plain -D<NAME>_PORTABLE, variants)."""
    export_c(ctrl, tmp_path, precision=precision)
    c_text = (tmp_path / "rhnc_policy.c").read_text()
    h_text = (tmp_path / "rhnc_policy.h").read_text()
    assert re.findall(r"#include\s*\S+", c_text) == [
        "#include <math.h>",
        "#include <stdint.h>",
        '#include "rhnc_policy.h"',
    ]
    assert "#include" not in h_text
    assert not re.search(r"\b(malloc|calloc|realloc|free|alloca)\b", c_text)
    statics = [line for line in c_text.splitlines() if line.startswith("static")]
    assert all(line.startswith("static const ") for line in statics if "(" not in line)
    assert [line for line in statics if "(" in line] == [
        f"static {precision} rhnc_policy_tanh({precision} a)",
        f"static void rhnc_policy_tanh_n({precision} *v, int blocks)",
    ]
    assert f"int rhnc_policy_control(const {precision} x[RHNC_POLICY_N], {precision} u[RHNC_POLICY_M]);" in h_text
    for needle in ("stage 0", "x[0]  e_p_x   [m]", "e_v_y   [m/s]", "[m/s^2]", "RHNC_POLICY_U_MAX", "scale s ="):
        assert needle in h_text, needle
    for variant in ([], ["-DRHNC_POLICY_PORTABLE"], ["-march=native"]):
        obj = tmp_path / "rhnc_policy.o"
        subprocess.run(
            [GCC, *STRICT, *variant, "-c", "-o", str(obj), str(tmp_path / "rhnc_policy.c")],
            check=True,
            capture_output=True,
            text=True,
        )
        nm = shutil.which("nm")
        if not nm:
            continue
        symbols = subprocess.run([nm, "--defined-only", str(obj)], check=True, capture_output=True, text=True).stdout
        kinds = [tuple(line.split()[1:]) for line in symbols.splitlines()]
        assert [name for kind, name in kinds if kind == "T"] == ["rhnc_policy_control"]  # the only global symbol
        assert {kind for kind, _ in kinds} <= {"T", "t", "r", "R"}  # code and read-only data: nothing writable


@needs_gcc
@pytest.mark.parametrize("precision", ["double", "float"])
def test_example_builds_and_runs(ctrl, tmp_path, precision):
    require_program("make", "make")
    export_c(ctrl, tmp_path, precision=precision)
    subprocess.run(["make", "-C", str(tmp_path), f"CFLAGS={' '.join(STRICT)}"], check=True, capture_output=True)
    out = subprocess.run([str(tmp_path / "example")], check=True, capture_output=True, text=True).stdout
    first, second = out.splitlines()
    x = np.zeros(ctrl.n)
    x[0] = 0.05
    u_c = [float(v) for v in re.search(r"u = \(([^)]*)\)", first).group(1).split(",")]
    np.testing.assert_allclose(u_c, ctrl.control(x), rtol=1e-5)  # printed with %g: 6 digits
    assert first.endswith("return 0") and second == "x[0] = NaN -> u[0] = 0, return 1"


def test_float_bound_rounds_down():
    """In float, U is the largest float <= U, so |u| <= U holds in double arithmetic too."""
    from rhnc.export._layout import bound

    for u_max in (0.1, 3.0, 1.0 / 3.0, 7.3):
        b = bound(u_max, "float")
        assert b <= u_max and float(np.float32(b)) == b and u_max - b < 1e-7 * u_max
        assert bound(u_max, "double") == u_max
    with pytest.raises(InputError, match="does not fit in a float"):
        bound(1e39, "float")


@pytest.mark.parametrize("precision, rtol", [("double", 1e-9), ("float", 1e-5)])
def test_onnx_matches_numpy(ctrl, states, tmp_path, precision, rtol):
    ort = require_module("onnxruntime", "export")
    onnx = require_module("onnx", "export")
    (path,) = export_onnx(ctrl, tmp_path, precision=precision)
    model = onnx.load(str(path))
    props = {p.key: p.value for p in model.metadata_props}
    assert (int(props["n"]), int(props["m"]), props["stage"]) == (ctrl.n, ctrl.m, "0")
    assert [s["name"] for s in json.loads(props["layout"])["state"]] == [
        "e_p_x",
        "e_p_y",
        "e_v_x",
        "e_v_y",
        "a_T_x",
        "a_T_y",
    ]
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [i.name for i in sess.get_inputs()] == ["x"] and [o.name for o in sess.get_outputs()] == ["u", "ok"]
    X = _to_precision(states, precision)
    dtype = np.float64 if precision == "double" else np.float32
    u, ok = sess.run(None, {"x": X.astype(dtype)})
    assert u.dtype == dtype and ok.dtype == bool and ok.shape == (len(X),)
    _check_against_runtime(ctrl, X, u.astype(np.float64), ok, rtol)
    u1, ok1 = sess.run(None, {"x": X[:1].astype(dtype)})  # one state = a batch of one
    np.testing.assert_array_equal(u1, u[:1])


def test_json_round_trip(ctrl, tmp_path, rng):
    (path,) = export_json(ctrl, tmp_path, name="arm")
    back = runtime.Controller.from_trained(load_json(path))
    for k in ("W1", "b1", "W2", "b2"):
        np.testing.assert_array_equal(back.params[k], ctrl.params[k])  # bit for bit
    np.testing.assert_array_equal(back.scale, ctrl.scale)
    assert (back.n, back.m, back.stages, back.dt) == (ctrl.n, ctrl.m, ctrl.stages, ctrl.dt)
    np.testing.assert_array_equal(back.u_max, ctrl.u_max)
    # what another language does with the file: eq. (7) from the JSON alone
    doc = json.loads(path.read_text())
    net = doc["networks"][0]
    assert doc["n"] == ctrl.n and [c["unit"] for c in doc["command"]] == ["m/s^2"] * ctrl.m
    for x in rng.normal(size=(20, ctrl.n)).tolist():
        z = [min(max(s * v, -doc["input_clip"]), doc["input_clip"]) for s, v in zip(net["scale"], x)]
        h = [math.tanh(sum(w * zj for w, zj in zip(row, z)) + b) for row, b in zip(net["W1"], net["b1"])]
        u = [
            U * math.tanh(sum(w * hj for w, hj in zip(row, h)) + b)
            for row, b, U in zip(net["W2"], net["b2"], doc["u_max"])
        ]
        np.testing.assert_allclose(u, ctrl.control(np.array(x)), rtol=1e-12, atol=1e-13)


def _write(path, doc):
    path.write_text(json.dumps(doc))
    return path


def test_json_refuses_bad_files(ctrl, tmp_path):
    (path,) = export_json(ctrl, tmp_path)
    doc = json.loads(path.read_text())
    cases = {
        "newer": ({**doc, "version": 3}, "version 3"),
        "foreign": ({**doc, "format": "x"}, "not an rhnc policy JSON file"),
        "nan": (
            {**doc, "networks": [{**doc["networks"][0], "b2": [float("nan")] * ctrl.m}] + doc["networks"][1:]},
            "'b2' holds non-finite values",
        ),
        "short": ({**doc, "networks": doc["networks"][:3]}, "array 'W1' has shape (3, 32, 6)"),
    }
    v1 = load_json(_write(tmp_path / "v1.json", {**doc, "version": 1, "u_max": doc["u_max"][0]}))  # one bound for all
    np.testing.assert_array_equal(v1.u_max, ctrl.u_max)
    for label, (bad, message) in cases.items():
        p = tmp_path / f"{label}.json"
        p.write_text(json.dumps(bad))
        with pytest.raises(ControllerFileError, match=re.escape(message)):
            load_json(p)
    p = tmp_path / "garbage.json"
    p.write_text('{"format": "rhnc-policy-json", "version": 1, "networks": [')
    with pytest.raises(ControllerFileError, match="not a readable policy JSON file"):
        load_json(p)


def test_cli_export(small_controller_file, tmp_path, capsys):
    assert (
        main(
            [
                "export",
                str(small_controller_file),
                "--format",
                "c",
                "-o",
                str(tmp_path / "c"),
                "--name",
                "arm",
                "--precision",
                "float",
            ]
        )
        == 0
    )
    assert sorted(p.name for p in (tmp_path / "c").iterdir()) == [
        "Makefile",
        "arm.c",
        "arm.h",
        "arm_step.c",
        "arm_step.h",
        "main.c",
        "step_main.c",
    ]  # the network, and the whole step (rhnc.export.cstep)
    assert "int arm_control(const float x[ARM_N], float u[ARM_M]);" in (tmp_path / "c" / "arm.h").read_text()
    for fmt, suffix in (("onnx", ".onnx"), ("json", ".json")):
        assert main(["export", str(small_controller_file), "--format", fmt, "-o", str(tmp_path / fmt)]) == 0
        assert (tmp_path / fmt / f"rhnc_policy{suffix}").is_file()
    capsys.readouterr()
    for name in ("int", "9lives", "a-b", "x" * 41):
        assert (
            main(["export", str(small_controller_file), "--format", "c", "-o", str(tmp_path / "n"), "--name", name])
            == 2
        )
        assert capsys.readouterr().err.startswith("rhnc: error: --name must be a C identifier")
    with pytest.raises(InputError):
        export_c(runtime.load(small_controller_file), tmp_path, name="static")


def test_export_refuses_unchecked_weights(small_controller_file, tmp_path):
    """A Controller built from unvalidated data with a NaN weight never reaches generated code."""
    from rhnc.policy.files import load_controller

    data = load_controller(small_controller_file)
    data.params["b1"][0, 0] = np.nan
    bad = runtime.Controller.from_trained(data)
    for export in (export_c, export_json, export_onnx):
        with pytest.raises(ControllerFileError, match="'b1' holds non-finite values"):
            export(bad, tmp_path / "out")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "config, overrides",
    [
        ("configs/planar_track.toml", {"dynamics.delay_steps": 2}),
        ("configs/planar_minjerk.toml", {}),
        ("configs/icub_track.toml", {}),
    ],
)
def test_layout_covers_the_state(config, overrides):
    """Every state component is named once, in the order of rhnc.problems.cartesian, with the unit of its derivative."""
    from rhnc.config import load_config, with_overrides
    from rhnc.export._layout import command_layout, state_layout
    from rhnc.policy.files import expected_shapes

    cfg = with_overrides(load_config(ROOT / config), overrides)
    layout = state_layout(cfg)
    T, nu, n = expected_shapes(cfg)["W1"]
    assert [e["index"] for e in layout] == list(range(n))
    assert len({e["name"] for e in layout}) == n
    units = ["m", "m/s", "m/s^2"][: cfg.task.order] + ["m/s^2"] * (cfg.dynamics.predictor == "constant_acceleration")
    command_unit = command_layout(cfg)[0]["unit"]
    assert [e["unit"] for e in layout] == [u for u in units for _ in range(cfg.nc)] + [command_unit] * (
        cfg.dynamics.delay_steps * cfg.nc
    )


# Joint-space controllers: angle features (cos, sin of the joints), several hidden layers, per-joint bounds.


@pytest.fixture(
    scope="module",
    params=[
        ("planar_joint.toml", [6, 5], {}),
        # as shipped: a residual on the damped-least-squares law, a task-space gate set after training
        ("icub_joint.toml", 4, {}),
        ("icub_joint.toml", 4, {"policy.deploy_gate": 0.0}),  # the output as trained, no gate
        # a gate trained with the networks (the gate set after training is then refused)
        ("icub_joint.toml", 4, {"policy.deploy_gate": 0.0, "policy.residual_gate": 0.03, "policy.residual_scale": 0.5}),
        # the gate on the residual's task-space part only, and a gain of the law other than the default
        (
            "icub_joint.toml",
            4,
            {
                "policy.deploy_gate": 0.0,
                "policy.residual_gate": 0.01,
                "policy.residual_gate_space": "task",
                "policy.residual_gain": 30.0,
            },
        ),
        ("panda_joint.toml", 4, {}),  # a residual too, on a URDF arm's serial chain
    ],
    ids=["planar", "icub-deploy-gated", "icub-ungated", "icub-gated", "icub-task-gated", "panda"],
)
def joint_ctrl(request):
    """A joint-space controller with random stage networks (the exports only evaluate them); the iCub's and the
    Panda's are residual controllers, as their shipped configs say (the iCub's once more with the gate and a
    scale)."""
    from pathlib import Path

    import jax

    from rhnc.config import load_config, with_overrides
    from rhnc.policy.files import expected_shapes
    from rhnc.policy.network import init_params
    from rhnc.policy.record import Trained

    name, hidden, overrides = request.param
    cfg = with_overrides(load_config(Path(__file__).resolve().parents[1] / "configs" / name), overrides)
    m = expected_shapes(cfg)["u_max"][0]
    u_max = np.linspace(1.0, 2.0, m)
    # the controller's bounds are its task's (as training writes them), which a residual's law clips to
    cfg = with_overrides(cfg, {"policy.hidden": hidden, "joint.u_max": u_max.tolist()})
    T, n_in = expected_shapes(cfg)["scale"]
    params = {
        k: 3.0 * np.asarray(v)
        for k, v in init_params(jax.random.PRNGKey(2), T, n_in, m, cfg.policy.hidden, "float64").items()
    }
    scale = np.random.default_rng(3).uniform(0.5, 4.0, (T, n_in))
    return runtime.Controller.from_trained(Trained(config=cfg, params=params, scale=scale, u_max=u_max))


@pytest.fixture(scope="module")
def joint_states(joint_ctrl):
    rng = np.random.default_rng(8)
    X = rng.normal(size=(3000, joint_ctrl.n)) * rng.choice([0.01, 0.3, 1.0, 3.0], size=(3000, 1))
    X[::7, 0] = np.nan
    X[5::11, 1] = 1e300  # beyond the input clip, and cos/sin of a huge angle
    return X


def dls_law_by_hand(ctrl, x):
    """The damped-least-squares law of a residual controller written out here: the Jacobian by JAX's forward
    differentiation of the arm's position (not the arm's jacob0), ``(J^T J + lambda^2 I)^-1 J^T v`` (the other
    side of the push-through identity from the runtime's ``J^T (J J^T + lambda^2 I)^-1 v``), the servo's lag and
    the clips from the config."""
    import jax

    from rhnc.factory import arm_for
    from rhnc.problems.factory import problem_for

    cfg = ctrl.config
    arm, problem = arm_for(cfg), problem_for(cfg)
    nq, nc = arm.n_joints, arm.nc
    q, qd, e, w = x[:nq], x[nq : 2 * nq], x[-2 * nc : -nc], x[-nc:]
    J = np.asarray(jax.jacfwd(arm.position)(jax.numpy.asarray(q)))  # float64: conftest enables x64
    lam = 0.01
    u = np.linalg.solve(J.T @ J + lam**2 * np.eye(nq), J.T @ (cfg.policy.residual_gain * e + w))
    tau, dt = cfg.plant.servo_tau, cfg.dynamics.dt
    a = 1 - np.exp(-dt / tau)
    z, gain_u = q + qd * tau * a, dt - tau * a  # q' = z + gain_u u
    margin = cfg.joint.limit_margin
    hi = (arm.q_max - margin - z) / gain_u
    lo = np.minimum((arm.q_min + margin - z) / gain_u, hi)
    return np.clip(np.clip(u, lo, hi), -problem.u_max, problem.u_max)


def _kinematics_from_json(kin, q):
    """End effector ``(N, nc)`` and position Jacobian ``(N, nc, nq)`` at ``q`` ``(N, nq)`` as the file's
    ``residual.kinematics.formula`` says."""
    N, nq = q.shape
    T = np.broadcast_to(np.array(kin["base"]), (N, 4, 4))
    axes, origins, kinds = [], [], []
    for i, joint in enumerate(kin["joints"]):
        F = T @ np.array(joint["pre"])
        k, th = np.array(joint["axis"]), q[:, i] + joint["offset"]
        M = np.broadcast_to(np.eye(4), (N, 4, 4)).copy()
        if joint["kind"] == "revolute":
            K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
            c, s = np.cos(th)[:, None, None], np.sin(th)[:, None, None]
            M[:, :3, :3] = c * np.eye(3) + s * K + (1 - c) * np.outer(k, k)  # Rodrigues
        else:
            M[:, :3, 3] = th[:, None] * k
        axes.append(F[:, :3, :3] @ k)
        origins.append(F[:, :3, 3])
        kinds.append(joint["kind"])
        T = F @ M @ np.array(joint["post"])
    p = (T @ np.array(kin["tool"]))[:, :3, 3]
    J = np.zeros((N, 3, nq))
    for i, (z, o, kind) in enumerate(zip(axes, origins, kinds)):
        J[:, :, i] = np.cross(z, p - o) if kind == "revolute" else z
    nc = kin["nc"]
    return p[:, :nc], J[:, :nc]


def evaluate_policy_json(doc, X):
    """``(u, ok)`` of a policy JSON file's ``mu_0`` on the states ``X`` ``(N, n)``, from the file alone (its
    ``formula``, and for a residual controller ``residual.formula`` and ``residual.kinematics.formula``)."""
    ok = np.isfinite(X).all(axis=1)
    X = np.where(np.isfinite(X), X, 0.0)
    net, K = doc["networks"][0], doc["angles"]
    depth = len(doc["hidden"]) if isinstance(doc["hidden"], list) else 1
    h = np.clip(np.array(net["scale"]) * np.hstack([X, np.cos(X[:, :K]), np.sin(X[:, :K])]), -1e6, 1e6)
    assert doc["input_clip"] == 1e6
    for i in range(1, depth + 2):
        h = np.tanh(h @ np.array(net[f"W{i}"]).T + np.array(net[f"b{i}"]))
    u = np.array(doc["u_max"]) * h
    r = doc["residual"]
    if r is not None:
        sl = {k: slice(*v) for k, v in r["state"].items()}
        q, e, w = X[:, sl["q"]], X[:, sl["e"]], X[:, sl["w"]]
        qd = X[:, sl["qd"]] if "qd" in sl else np.zeros_like(q)
        _, J = _kinematics_from_json(r["kinematics"], q)
        A = J @ np.swapaxes(J, 1, 2) + r["damping"] ** 2 * np.eye(J.shape[1])
        law = np.einsum("nij,ni->nj", J, np.linalg.solve(A, (r["gain"] * e + w)[..., None])[..., 0])
        z = q + r["lag_qd"] * qd
        hi = (np.array(r["q_hi"]) - z) / r["gain_u"]
        lo = np.minimum((np.array(r["q_lo"]) - z) / r["gain_u"], hi)
        U = np.array(r["u_max"])
        law = np.clip(np.clip(law, lo, hi), -U, U)
        e2 = (e**2).sum(axis=1, keepdims=True)
        g = np.sqrt(e2 / (e2 + r["gate"] ** 2)) if r["gate"] > 0 else 1.0
        if r["gate"] > 0 and r["gate_space"] == "task":
            Ju = np.einsum("nij,nj->ni", J, u)
            u = u - (1.0 - g) * np.einsum("nij,ni->nj", J, np.linalg.solve(A, Ju[..., None])[..., 0])
            g = 1.0
        u = np.clip(law + r["scale"] * g * u, -U, U)
    return np.where(ok[:, None], u, 0.0), ok


def law_rounding(ctrl, X, precision):
    """``(N, 1)``: what rounding in ``precision`` may move a residual controller's damped-least-squares law by,
    ``2 eps max(1, |q|_inf) kappa(J J^T + lambda^2 I) |J^T (J J^T + lambda^2 I)^-1 v|_inf``: the forward error of
    the solve and of the Jacobian's own rounding, amplified by the conditioning, the Jacobian's error growing with
    the angles' (an angle q carries eps |q| rad: the runtime takes cos(q + offset) of the DH table, the C code the
    serial chain's cos(q) then the offset's rotation, which differ by that); 0 for a plain controller. In double it
    is below 1e-10 on the test's states of ordinary angles (the angles of 1e300 rad have no digit left: no bound);
    in float the law's own difference reaches 5e-4 rad/s on a few random states with |e| ~ 0.7 m and a
    near-singular arm (typical ones: 7e-6)."""
    if ctrl.residual is None:
        return 0.0
    from rhnc.factory import arm_for

    arm, nc = arm_for(ctrl.config), ctrl.config.nc
    Z = np.where(np.isfinite(X), X, 0.0)
    J = arm.jacob0(Z[:, : arm.n_joints])
    A = J @ np.swapaxes(J, 1, 2) + ctrl.residual.damping**2 * np.eye(nc)
    v = ctrl.residual.gain * Z[:, -2 * nc : -nc] + Z[:, -nc:]
    raw = np.einsum("nij,ni->nj", J, np.linalg.solve(A, v[..., None])[..., 0])
    eps = float(np.finfo(np.float64 if precision == "double" else np.float32).eps)
    angle = np.maximum(1.0, np.abs(Z[:, : arm.n_joints]).max(axis=1, keepdims=True))
    return 2 * eps * angle * np.linalg.cond(A)[:, None] * np.abs(raw).max(axis=1, keepdims=True)


def test_joint_runtime_is_the_network_of_the_angle_features(joint_ctrl, rng):
    """The fast single-state path and the batch path both evaluate phi(x) = (x, cos q, sin q) by hand; a residual
    controller (the shipped iCub joint task) adds the gated network to the damped-least-squares law, by hand too."""
    x = rng.normal(size=joint_ctrl.n)
    k, p, s = joint_ctrl.angles, joint_ctrl.params, joint_ctrl.scale[0]
    assert k == joint_ctrl.m  # one angle per joint command
    h = s * np.concatenate([x, np.cos(x[:k]), np.sin(x[:k])])
    for i in range(1, joint_ctrl.depth + 1):
        h = np.tanh(p[f"W{i}"][0] @ h + p[f"b{i}"][0])
    last = joint_ctrl.depth + 1
    expected = joint_ctrl.u_max * np.tanh(p[f"W{last}"][0] @ h + p[f"b{last}"][0])
    pc = joint_ctrl.config.policy
    assert (pc.residual == "dls") == (joint_ctrl.config.task.arm != "planar")  # as shipped
    if pc.residual == "dls":
        e = x[-2 * joint_ctrl.config.nc : -joint_ctrl.config.nc]
        # the controller's gate: policy.deploy_gate (on the task-space part) if set, else the trained one
        e0, space = (pc.deploy_gate, "task") if pc.deploy_gate > 0 else (pc.residual_gate, pc.residual_gate_space)
        gate = 1.0 if e0 == 0 else np.linalg.norm(e) / np.hypot(np.linalg.norm(e), e0)
        law = dls_law_by_hand(joint_ctrl, x)
        if space == "task" and e0 > 0:  # the gate on the task-space part only
            J, lam = joint_ctrl.residual.problem.arm.jacob0(x[: joint_ctrl.m]), joint_ctrl.residual.damping
            # J^# J u_net by the push-through side (J^T J + lambda^2 I)^-1 J^T J, as the law by hand
            part = np.linalg.solve(J.T @ J + lam**2 * np.eye(joint_ctrl.m), J.T @ (J @ expected))
            expected, gate = expected - (1.0 - gate) * part, 1.0
        expected = np.clip(law + pc.residual_scale * gate * expected, -joint_ctrl.u_max, joint_ctrl.u_max)
        assert np.abs(expected - law).max() > 1e-3  # the network counts
    tol = 1e-14 + float(np.max(law_rounding(joint_ctrl, x[None], "double")))  # two solves of the law: rounding
    np.testing.assert_allclose(joint_ctrl.control(x), expected, rtol=1e-12, atol=tol)
    np.testing.assert_allclose(joint_ctrl.control(x[None])[0], expected, rtol=1e-12, atol=tol)


@needs_gcc
@pytest.mark.parametrize("precision, rtol", [("double", 1e-9), ("float", 1e-4)])
@pytest.mark.parametrize(
    "extra",
    [(), ("-O3", "-march=native", "-ffp-contract=fast"), ("-DJOINT_CTRL_PORTABLE",)],
    ids=["O2", "native", "portable"],
)
def test_joint_c_matches_numpy(joint_ctrl, joint_states, tmp_path, precision, rtol, extra):
    src = tmp_path / "gen"
    export_c(joint_ctrl, src, name="joint_ctrl", precision=precision)
    header = (src / "joint_ctrl.h").read_text()
    assert "q_" in header and "e_x" in header and "JOINT_CTRL_ANGLES" in header and "pseudo" in header
    X = _to_precision(joint_states, precision)
    u, codes = evaluate_c(src, "joint_ctrl", precision, X, flags=CFLAGS + extra)
    _check_against_runtime(joint_ctrl, X, u, codes == 0, rtol, law_rounding(joint_ctrl, X, precision))


@pytest.mark.parametrize("precision, rtol", [("double", 1e-9), ("float", 1e-4)])
def test_joint_onnx_and_json_match_numpy(joint_ctrl, joint_states, tmp_path, precision, rtol):
    ort = require_module("onnxruntime", "export")
    (path,) = export_onnx(joint_ctrl, tmp_path, precision=precision)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    X = _to_precision(joint_states, precision)
    u, ok = sess.run(None, {"x": X.astype(np.float64 if precision == "double" else np.float32)})
    _check_against_runtime(joint_ctrl, X, u.astype(np.float64), ok, rtol, law_rounding(joint_ctrl, X, precision))
    (jpath,) = export_json(joint_ctrl, tmp_path, name="joint")
    back = runtime.Controller.from_trained(load_json(jpath))
    doc = json.loads(jpath.read_text())
    assert doc["angles"] == joint_ctrl.angles
    assert (doc["residual"] is None) == (joint_ctrl.residual is None)
    # a reader without rhnc: the network and the law from the file's numbers and formulas alone
    u_doc, ok_doc = evaluate_policy_json(doc, joint_states)
    _check_against_runtime(
        joint_ctrl, joint_states, u_doc, ok_doc, 1e-12, law_rounding(joint_ctrl, joint_states, "double")
    )
    np.testing.assert_array_equal(back.control(joint_states), joint_ctrl.control(joint_states))


def test_timing_harness_times_each_body_per_operation(tmp_path):
    """rhnc.export.c_harness.time_bodies: one figure per body, in order, per counted operation: a body of 64
    square roots counted as 64 is not timed as 64 times one counted once (the count divides), and a body that
    does not compile says why."""
    require_program("gcc", "gcc")
    prelude = "static double xs[64];\nstatic int setup(int argc, char **argv) { (void)argc; (void)argv; return 0; }"
    loop = "int k; for (k = 0; k < 64; ++k) { xs[k] = sqrt(xs[k] + 1.0); } acc += xs[0];"
    res = time_bodies(tmp_path, prelude, {"each": (loop, "64"), "pass": (loop, "1")}, 200)
    assert list(res) == ["each", "pass"]
    for v in res.values():
        assert 0 < v["best_ns"] <= v["median_ns"]
    assert res["pass"]["median_ns"] > 8 * res["each"]["median_ns"]  # the same work, counted 64 times fewer
    with pytest.raises(RuntimeError, match="does not compile"):
        time_bodies(tmp_path, prelude, {"bad": ("undeclared += 1;", "1")}, 10)


def test_export_takes_residual_controllers(joint_ctrl, tmp_path):
    """``rhnc export`` (rhnc.export.export) writes a joint controller, residual or not, in every format: C with the
    whole step, ONNX, JSON; the network generator alone refuses a residual controller without its law."""
    from rhnc.export import export
    from rhnc.export.c import c_sources

    c_files = {p.name for p in export(joint_ctrl, "c", tmp_path / "c", name="ctl")}
    assert {"ctl.c", "ctl_step.c", "step_main.c"} <= c_files
    assert "ctl_law" in (tmp_path / "c" / "ctl.c").read_text() or joint_ctrl.residual is None
    require_module("onnx", "export")
    assert [p.name for p in export(joint_ctrl, "onnx", tmp_path / "o", name="ctl")] == ["ctl.onnx"]
    assert [p.name for p in export(joint_ctrl, "json", tmp_path / "j", name="ctl")] == ["ctl.json"]
    if joint_ctrl.residual is not None:
        with pytest.raises(InputError, match="needs its law"):
            c_sources(joint_ctrl, "ctl")
