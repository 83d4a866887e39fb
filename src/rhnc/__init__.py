"""rhnc: receding-horizon neural control of robot arms, trained off line by the Extended Ritz Method.

What ``import rhnc`` gives, in the order of the data flow::

    cfg     = rhnc.load_config("configs/planar_track.toml")   # a checked, frozen TaskConfig
    trained = rhnc.train(cfg)                                  # the T stage networks (JAX)
    rhnc.save_controller("planar.npz", trained)                # versioned .npz, no pickle
    ctrl    = rhnc.load("planar.npz")                          # NumPy only: u = ctrl.control(x)
    arm     = rhnc.arm_for(ctrl.config)
    t0, target = rhnc.target_trajectory(ctrl.config, arm, kind="lissajous", seed=0)
    run = rhnc.simulate(ctrl, arm, ctrl.config, target, t0=t0)   # the closed loop; run.metrics (a dict)
    rhnc.export_controller(ctrl, "c", "out/c")                 # C, ONNX or JSON

The names load on first use, so ``import rhnc`` (and the NumPy-only runtime, ``rhnc.policy.runtime``)
does not import JAX; ``rhnc.train`` does.
"""

from __future__ import annotations

import importlib
from typing import Any

# The factory adds the config rules that need the arm (rhnc.config cannot import the arms); importing it here
# makes every config loaded through rhnc.config checked by them.
from rhnc import factory as _factory  # noqa: F401
from rhnc.errors import ConfigError, ControllerFileError, InputError, RhncError, TrainingError

# public name -> (the module that defines it, its name there)
_API = {
    name: (module, name)
    for name, module in {
        "load_config": "rhnc.config",
        "TaskConfig": "rhnc.config",
        "with_overrides": "rhnc.config",
        "arm_for": "rhnc.factory",
        "problem_for": "rhnc.problems.factory",
        "train": "rhnc.training.trainer",
        "Trained": "rhnc.policy.record",
        "save_controller": "rhnc.policy.files",
        "load_controller": "rhnc.policy.files",
        "Controller": "rhnc.policy.runtime",
        "load": "rhnc.policy.runtime",
        "simulate": "rhnc.online.loop",
        "Loop": "rhnc.online.loop",
        "target_trajectory": "rhnc.online.targets",
        "write_run": "rhnc.analysis.outputs",
    }.items()
}
_API["export_controller"] = ("rhnc.export", "export")  # ``rhnc.export`` is the subpackage

__all__ = [
    "ConfigError",
    "Controller",
    "ControllerFileError",
    "InputError",
    "Loop",
    "RhncError",
    "TaskConfig",
    "Trained",
    "TrainingError",
    "arm_for",
    "export_controller",
    "load",
    "load_config",
    "load_controller",
    "problem_for",
    "save_controller",
    "simulate",
    "target_trajectory",
    "train",
    "with_overrides",
    "write_run",
]


def __getattr__(name: str) -> Any:
    """The public name ``name``, imported from its module on first use (PEP 562)."""
    if name not in _API:
        raise AttributeError(f"module 'rhnc' has no attribute {name!r}")
    module, attr = _API[name]
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
