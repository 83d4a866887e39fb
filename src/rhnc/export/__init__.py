"""Deployment forms of a trained controller: C99 source, ONNX graph, JSON.

Each takes a :class:`rhnc.policy.runtime.Controller` and writes into a directory:

``c``     ``<name>.h``, ``<name>.c`` (``mu_0`` in float or double), ``main.c``, ``Makefile`` (:mod:`rhnc.export.c`);
          for a tracking controller (any shipped arm: planar, iCub, URDF) also the whole on-line step ``<name>_step.h``,
          ``<name>_step.c`` and a closed-loop example ``step_main.c`` (:mod:`rhnc.export.cstep`)
``onnx``  ``<name>.onnx`` (``mu_0``; needs ``onnx``) (:mod:`rhnc.export.onnx`)
``json``  ``<name>.json`` (every stage, with the config and layout) (:mod:`rhnc.export.json`)

C and ONNX hold only ``mu_0``, the receding-horizon law used on line; JSON
holds all ``T`` stages. A residual controller (``policy.residual = "dls"``, :mod:`rhnc.policy.residual`) is
exported with its damped-least-squares law: in C inside ``<name>_control`` (:mod:`rhnc.export.cstep.law`), in the
ONNX graph (:mod:`rhnc.export.onnx_law`), and as numbers in the JSON file's ``residual``.
``rhnc export FILE --format c|onnx|json -o DIR`` is the command line.
"""

from __future__ import annotations

from pathlib import Path

from rhnc.export.c import PRECISIONS
from rhnc.export.cstep import export_c_step, step_supported
from rhnc.export.cstep.law import export_network as export_c
from rhnc.export.json import export_json
from rhnc.export.onnx import export_onnx
from rhnc.factory import arm_for

__all__ = ["FORMATS", "PRECISIONS", "export", "export_c", "export_onnx", "export_json"]

FORMATS = ("c", "onnx", "json")


def export(
    ctrl, fmt: str, out_dir: str | Path, name: str = "rhnc_policy", precision: str = "double", source: str = ""
) -> list[Path]:
    """Write ``ctrl`` in format ``fmt`` (one of :data:`FORMATS`) into ``out_dir``; returns the files written.

    ``precision`` (``"double"`` or ``"float"``) applies to C and ONNX; JSON always holds doubles.
    """
    if fmt == "c":
        if ctrl.config.task.order == 2:  # tracking (joint space or Cartesian), not minimum jerk
            arm = arm_for(ctrl.config)
            if step_supported(arm):  # the planar arm and 3-D serial chains; else the network alone
                return export_c_step(ctrl, out_dir, name, precision, source, arm=arm)
        return export_c(ctrl, out_dir, name, precision, source)
    if fmt == "onnx":
        return export_onnx(ctrl, out_dir, name, precision, source)
    if fmt == "json":
        return export_json(ctrl, out_dir, name, source)
    raise ValueError(f"format must be one of {FORMATS}, got {fmt!r}")
