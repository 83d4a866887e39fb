"""Whether a checkpoint can continue as a config: the task it was trained for, the fields its problem reads."""

from __future__ import annotations

import dataclasses
from typing import Any

from rhnc.config import RUN_SECTIONS, TRAINING_SECTIONS, TaskConfig
from rhnc.errors import InputError
from rhnc.policy.record import Trained
from rhnc.problems.factory import problem_for

__all__ = ["check_resume", "problem_reads"]


def _chain_request(cfg: TaskConfig):
    """The ``[arm]`` section without the workspace ball training writes into it (``None`` without a URDF arm)."""
    return None if cfg.arm is None else dataclasses.replace(cfg.arm, workspace_center=[], workspace_radius=0.0)


class _ReadLog:
    """A config section that logs the name of each field read from it (for :func:`problem_reads`)."""

    def __init__(self, name: str, section, log: list[str]):
        self._name, self._section, self._log = name, section, log

    def __getattr__(self, field: str):
        self._log.append(f"{self._name}.{field}")
        return getattr(self._section, field)


def problem_reads(cfg: TaskConfig) -> list[str]:
    """The fields outside the problem sections (``"section.field"``) that building ``cfg``'s problem reads.

    A problem may take facts of the run from the config: the joint-space problem trains for the servo lag
    ``plant.servo_tau`` and caps its commands by ``plant.joint_speed_max``. Found by building the problem
    (:func:`rhnc.problems.cartesian.problem_for`) with the training and run sections logging each read, so the
    list follows the code instead of a declaration that can fall behind it.
    """
    log: list[str] = []
    logged: dict[str, Any] = {
        name: _ReadLog(name, getattr(cfg, name), log) for name in (*TRAINING_SECTIONS, *RUN_SECTIONS)
    }  # each stands in for its section (Any: the code reads them as the sections they wrap)
    problem_for(dataclasses.replace(cfg, **logged))
    return list(dict.fromkeys(log))


def _field(cfg: TaskConfig, dotted: str):
    section, name = dotted.split(".")
    return getattr(getattr(cfg, section), name)


def check_resume(checkpoint: Trained, cfg: TaskConfig) -> None:
    """Refuse a checkpoint that cannot continue as ``cfg``: no optimiser state, another task, seed or optimiser.

    The task is the problem sections and every other field the problem reads (:func:`problem_reads`).

    Raises
    ------
    InputError
        Saying why (the caller adds which file).
    """
    if not checkpoint.opt_state:
        raise InputError("holds no optimiser state, so it cannot be resumed")
    old = checkpoint.config
    # the problem and controller sections (rhnc.config.PROBLEM_SECTIONS) must match; run settings may change
    if dataclasses.replace(old.problem, arm=_chain_request(old)) != dataclasses.replace(
        cfg.problem, arm=_chain_request(cfg)
    ):
        raise InputError("was trained for a different task")
    # the problem sections being equal, building either problem reads the same fields up to the first that differs
    for dotted in problem_reads(cfg):
        if _field(old, dotted) != _field(cfg, dotted):
            raise InputError(
                f"was trained for a different task: {dotted} = {_field(old, dotted)!r}, not {_field(cfg, dotted)!r}"
            )
    if old.train.seed != cfg.train.seed or old.train.optimizer != cfg.train.optimizer:
        raise InputError("was trained with another seed or optimiser")
    if not checkpoint.history["step"] or checkpoint.history["step"][-1] != checkpoint.steps_done:
        raise InputError("its training record is incomplete, so it cannot be resumed")
