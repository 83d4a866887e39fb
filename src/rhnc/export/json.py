"""JSON export of every stage network with its metadata, for a browser or another language.

The file (``format`` ``"rhnc-policy-json"``, ``version`` 2) holds: ``n``,
``m``, ``hidden``, ``stages``, ``u_max`` (the bound of each command
component, ``m`` numbers; version 1 had one number for all), ``dt``, ``input_clip``,
``formula``; ``state`` and ``command`` (index, name, unit, meaning of each
component); ``networks``, one object per stage ``t`` (``networks[0]`` is
``mu_0``, the receding-horizon law) with ``W1`` (``hidden`` rows of ``n_in``),
``b1``, ``W2`` (``m`` rows of ``hidden``), ``b2``, ``scale`` (``n_in``) — with several hidden layers
(``hidden`` a list) ``W1 b1 .. W{L+1} b{L+1}`` —; ``angles`` (the number ``K`` of leading state entries
whose cos and sin the networks also see, ``n_in = n + 2 K``: see ``formula``); ``residual``: ``null``, or
for a residual controller (``policy.residual = "dls"``, :mod:`rhnc.policy.residual`) what its damped-least-squares
law needs, the command being ``clip(u_law(x) + scale g(e) u_net, -u_max, u_max)`` with ``u_net`` the network's
output: ``formula``, ``gain``, ``damping``, ``scale``, ``gate``, ``u_max``, ``q_hi``, ``q_lo``, ``lag_qd``,
``gain_u``, ``state`` (``[start, stop)`` of ``q``, ``qd``, ``e``, ``w``) and ``kinematics`` (the arm: ``base``,
``joints`` (``pre``, ``kind``, ``axis``, ``offset``, ``post``), ``tool``, ``nc`` and its ``formula``); ``config`` (the
task config), ``training`` (steps, wall time, validation and reference costs)
and ``source``. Numbers are written with 17 significant digits, so reading
them back gives the weights bit for bit (:func:`load_json`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rhnc.config import config_from_dict, config_to_dict
from rhnc.errors import ConfigError, ControllerFileError
from rhnc.export._law import law_document
from rhnc.export._layout import FORMULA, check_name, checked, command_layout, state_layout
from rhnc.policy.files import check_arrays, trained_from_record
from rhnc.policy.network import INPUT_CLIP, param_names
from rhnc.policy.record import Trained

__all__ = ["FORMAT", "VERSION", "policy_json", "export_json", "load_json"]

FORMAT = "rhnc-policy-json"
VERSION = 2


def _arrays(depth: int) -> tuple[str, ...]:
    return param_names(depth) + ("scale",)


def policy_json(ctrl, source: str = "") -> dict:
    """The JSON document (a dict of plain values) for a :class:`rhnc.policy.runtime.Controller`."""
    arrays = dict(checked(ctrl).params, scale=ctrl.scale)
    training = {k: ctrl.training.get(k) for k in ("steps", "wall_time_s", "val_cost", "reference_cost")}
    return {
        "format": FORMAT,
        "version": VERSION,
        "source": source,
        "n": ctrl.n,
        "m": ctrl.m,
        "hidden": ctrl.hidden,
        "angles": ctrl.angles,
        "stages": ctrl.stages,
        "u_max": np.asarray(ctrl.u_max, np.float64).tolist(),
        "dt": ctrl.dt,
        "input_clip": INPUT_CLIP,
        "formula": FORMULA,
        "state": state_layout(ctrl.config),
        "command": command_layout(ctrl.config),
        "networks": [
            {"stage": t, **{k: np.asarray(arrays[k][t], np.float64).tolist() for k in _arrays(ctrl.depth)}}
            for t in range(ctrl.stages)
        ],
        "residual": law_document(ctrl),
        "config": config_to_dict(ctrl.config),
        "training": training,
    }


def export_json(ctrl, out_dir: str | Path, name: str = "rhnc_policy", source: str = "") -> list[Path]:
    """Write ``out_dir/<name>.json`` (see :func:`policy_json`)."""
    text = json.dumps(policy_json(ctrl, source), allow_nan=False) + "\n"
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{check_name(name)}.json"
    path.write_text(text)
    return [path]


def load_json(path: str | Path) -> Trained:
    """Read a policy JSON file back, validated like a controller file (:func:`rhnc.policy.files.check_arrays`).

    ``rhnc.policy.runtime.Controller.from_trained(load_json(path))`` evaluates it.

    Raises
    ------
    ControllerFileError
        If the file is unreadable, not ours, from a newer version or malformed.
    """
    where = str(path)
    try:
        doc = json.loads(Path(path).read_text())
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            raise ControllerFileError(f"{where}: not an rhnc policy JSON file")
        if not isinstance(doc.get("version"), int) or doc["version"] > VERSION:
            raise ControllerFileError(f"{where}: policy JSON version {doc.get('version')!r}; this rhnc reads {VERSION}")
        config = config_from_dict(doc["config"])
        nets = doc["networks"]
        depth = len(config.policy.layers)
        arrays = {k: np.array([net[k] for net in nets], dtype=np.float64) for k in _arrays(depth)}
        m = len(arrays[f"b{depth + 1}"][0])
        arrays["u_max"] = np.broadcast_to(np.asarray(doc["u_max"], dtype=np.float64), (m,)).copy()
    except ControllerFileError:
        raise
    except ConfigError as exc:
        raise ControllerFileError(f"{where}: its task config is invalid ({exc})") from None
    except (OSError, ValueError, KeyError, TypeError, IndexError) as exc:
        raise ControllerFileError(
            f"{where}: not a readable policy JSON file ({exc.__class__.__name__}: {exc})"
        ) from None
    check_arrays(where, config, arrays)
    return trained_from_record(where, config, arrays, dict(doc.get("training") or {}))
