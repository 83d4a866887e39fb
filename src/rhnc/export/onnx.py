"""ONNX graph of the receding-horizon law ``mu_0`` (needs the ``onnx`` package: ``pip install 'rhnc[export]'``).

Input ``x``: ``(batch, n)`` float or double (one state is a batch of one).
Outputs ``u``: ``(batch, m)``, finite, ``|u_j| <= U_j``, zero on rows with a
non-finite component; ``ok``: ``(batch,)`` bool, ``False`` on those rows. The
graph's doc string and metadata give the state layout, units and bound. A residual controller's graph also
evaluates its damped-least-squares law, the arm's kinematics included (:mod:`rhnc.export.onnx_law`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rhnc.errors import InputError
from rhnc.export._layout import FORMULA, bound, check_name, command_layout, stage_arrays, state_layout
from rhnc.export.onnx_law import law_nodes
from rhnc.factory import arm_for
from rhnc.policy.network import INPUT_CLIP

__all__ = ["OPSET", "onnx_model", "export_onnx"]

OPSET = 17


def _onnx():
    try:
        import onnx
    except ImportError:
        raise InputError("--format onnx needs the onnx package: pip install 'rhnc[export]'") from None
    return onnx


def onnx_model(ctrl, name: str = "rhnc_policy", precision: str = "double", source: str = ""):
    """The ONNX ``ModelProto`` of ``mu_0`` for a :class:`rhnc.policy.runtime.Controller`, checked by ``onnx.checker``."""
    onnx = _onnx()
    from onnx import TensorProto, helper, numpy_helper

    name = check_name(name)
    dtype = {"double": np.float64, "float": np.float32}[precision]
    elem = {"double": TensorProto.DOUBLE, "float": TensorProto.FLOAT}[precision]
    w = stage_arrays(ctrl, 0)
    u_max = np.broadcast_to(bound(ctrl.u_max, precision), (ctrl.m,)).astype(dtype)
    last = ctrl.depth + 1
    consts = {
        "s": w["scale"],
        **{f"W{i}T": w[f"W{i}"].T for i in range(1, last + 1)},
        **{f"b{i}": w[f"b{i}"] for i in range(1, last + 1)},
        "clip_lo": np.asarray(-INPUT_CLIP),
        "clip_hi": np.asarray(INPUT_CLIP),
        "U": u_max,
        "zero": np.asarray(0.0),
    }
    inits = [numpy_helper.from_array(np.ascontiguousarray(v, dtype), k) for k, v in consts.items()]
    node = helper.make_node
    if ctrl.angles:  # phi(x) = (x, cos x[:K], sin x[:K])
        inits += [
            numpy_helper.from_array(np.asarray(v, np.int64), k)
            for k, v in (("k0", [0]), ("kK", [ctrl.angles]), ("axis1", [1]))
        ]
        features = [
            node("Slice", ["x_safe", "k0", "kK", "axis1"], ["angles"]),
            node("Cos", ["angles"], ["cos"]),
            node("Sin", ["angles"], ["sin"]),
            node("Concat", ["x_safe", "cos", "sin"], ["phi"], axis=1),
        ]
    else:
        features = [node("Identity", ["x_safe"], ["phi"])]
    layers = []
    for i in range(1, last + 1):
        src = "z" if i == 1 else f"h{i - 1}"
        layers += [
            node("MatMul", [src, f"W{i}T"], [f"a{i}"]),
            node("Add", [f"a{i}", f"b{i}"], [f"a{i}b"]),
            node("Tanh", [f"a{i}b"], [f"h{i}" if i < last else "t_out"]),
        ]
    nodes = [
        node("IsNaN", ["x"], ["nan"]),
        node("IsInf", ["x"], ["inf"]),
        node("Or", ["nan", "inf"], ["bad"]),
        node("Not", ["bad"], ["finite"]),
        node("Where", ["finite", "x", "zero"], ["x_safe"]),  # non-finite entries -> 0 before the net
        node("Cast", ["finite"], ["finite_t"], to=elem),
        node("ReduceMin", ["finite_t"], ["row_ok_t"], axes=[1], keepdims=1),
        node("Cast", ["row_ok_t"], ["row_ok"], to=TensorProto.BOOL),
        node("ReduceMin", ["finite_t"], ["ok_t"], axes=[1], keepdims=0),
        node("Cast", ["ok_t"], ["ok"], to=TensorProto.BOOL),
        *features,
        node("Mul", ["phi", "s"], ["sx"]),
        node("Clip", ["sx", "clip_lo", "clip_hi"], ["z"]),
        *layers,
        node("Mul", ["t_out", "U"], ["u_net"]),
    ]
    command = "u_net"
    if ctrl.residual is not None:  # the network corrects the damped-least-squares law: the law in the graph too
        law, law_inits = law_nodes(ctrl, arm_for(ctrl.config), helper, numpy_helper, dtype, "x_safe", "u_net", "u_res")
        nodes, inits, command = nodes + law, inits + law_inits, "u_res"
    nodes.append(node("Where", ["row_ok", command, "zero"], ["u"]))
    layout = {"state": state_layout(ctrl.config), "command": command_layout(ctrl.config)}
    doc = (
        f"rhnc receding-horizon controller, stage 0 (mu_0) of {ctrl.stages}, task '{ctrl.config.task.name}', "
        f"dt = {ctrl.dt:g} s, from {source or 'a controller file'}. Input x (batch, {ctrl.n}): "
        + ", ".join(f"{s['name']} [{s['unit']}]" for s in layout["state"])
        + f". Output u (batch, {ctrl.m}): "
        + ", ".join(f"{c['name']} [{c['unit']}]" for c in layout["command"])
        + f", |u_j| <= U_j, U = {[float(b) for b in u_max]!r}; ok (batch,) false where x had a non-finite entry (u = 0 there). "
        + FORMULA
        + (
            ""
            if ctrl.residual is None
            else "; then the residual on the damped-least-squares law, in the graph (rhnc.policy.residual): "
            + json.dumps(ctrl.residual.parameters())
        )
    )
    graph = helper.make_graph(
        nodes,
        name,
        [helper.make_tensor_value_info("x", elem, ["batch", ctrl.n])],
        [
            helper.make_tensor_value_info("u", elem, ["batch", ctrl.m]),
            helper.make_tensor_value_info("ok", TensorProto.BOOL, ["batch"]),
        ],
        initializer=inits,
        doc_string=doc,
    )
    model = helper.make_model(
        graph, producer_name="rhnc", opset_imports=[helper.make_opsetid("", OPSET)], doc_string=doc
    )
    model.ir_version = 8  # the IR of opset 17, readable by onnxruntime >= 1.11
    helper.set_model_props(
        model,
        {
            "n": str(ctrl.n),
            "m": str(ctrl.m),
            "u_max": json.dumps([float(b) for b in u_max]),
            "dt": repr(ctrl.dt),
            "stage": "0",
            "stages": str(ctrl.stages),
            "layout": json.dumps(layout),
        },
    )
    onnx.checker.check_model(model, full_check=True)
    return model


def export_onnx(
    ctrl, out_dir: str | Path, name: str = "rhnc_policy", precision: str = "double", source: str = ""
) -> list[Path]:
    """Write ``out_dir/<name>.onnx`` (see :func:`onnx_model`)."""
    model = onnx_model(ctrl, name, precision, source)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.onnx"
    path.write_bytes(model.SerializeToString())
    return [path]
