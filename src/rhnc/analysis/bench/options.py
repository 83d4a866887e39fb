"""What a benchmark run covers: the options shared by both spaces, and each space's presets."""

from __future__ import annotations

import shutil
from dataclasses import dataclass

from rhnc.baselines.nmpc.cartesian import SOLVERS
from rhnc.baselines.nmpc.joint import SOLVERS as JOINT_SOLVERS
from rhnc.online.targets import MOTIONS

__all__ = ["BenchOptions", "JointBenchOptions", "FULL", "QUICK", "JOINT_FULL", "JOINT_QUICK", "options_for"]


@dataclass(frozen=True)
class BenchOptions:
    """What one benchmark run covers (the Cartesian defaults; :class:`JointBenchOptions` adds the joint fields).

    Attributes
    ----------
    samples
        Held-out initial states for the suboptimality.
    motions, seeds, duration
        Closed-loop runs: every motion with every seed, ``duration`` seconds each.
    solvers
        NMPC configurations surveyed (keys of the space's ``SOLVERS``, ``+jit`` compiled).
    survey_duration
        Length [s] of the closed-loop run whose states the survey replays.
    tols
        Tolerances every solver is surveyed at; ``correct_rtol`` the largest
        relative cost excess over the exact optimum a solve may have to count as correct.
    """

    samples: int = 1000
    motions: tuple[str, ...] = MOTIONS
    seeds: tuple[int, ...] = (0, 1, 2)
    duration: float = 10.0
    solvers: tuple[str, ...] = tuple(SOLVERS)
    survey_duration: float = 4.0
    tols: tuple[float, ...] = (1e-6, 1e-8)
    correct_rtol: float = 1e-6


@dataclass(frozen=True)
class JointBenchOptions(BenchOptions):
    """The options of a joint-space run: those of :class:`BenchOptions` (joint defaults) and

    Attributes
    ----------
    plants
        Every closed-loop run is repeated on each of these plants (``plant.model`` values).
    survey_budget_s
        Solving time after which a configuration of the survey is stopped.
    """

    samples: int = 500
    motions: tuple[str, ...] = ("lissajous", "random_accel", "jumps")
    seeds: tuple[int, ...] = (0, 1)
    duration: float = 6.0
    solvers: tuple[str, ...] = tuple(JOINT_SOLVERS)
    survey_duration: float = 1.5
    plants: tuple[str, ...] = ("kinematic", "mujoco")
    survey_budget_s: float = 15.0


# Compiled (+jit) variants join the survey where a C compiler is installed.
_JIT = ("ipopt+jit", "fatrop+jit", "sqp-qrqp+jit") if shutil.which("gcc") else ()
FULL = BenchOptions(solvers=tuple(SOLVERS) + _JIT)
QUICK = BenchOptions(
    samples=500,
    motions=("lissajous", "random_accel", "jumps"),
    seeds=(0, 1),
    duration=5.0,
    solvers=("ipopt", "fatrop", "sqp-qrqp", "sqp-osqp") + _JIT[-1:],
    survey_duration=2.0,
)
# Joint space: compiled variants of the kinds that are fastest uncompiled (minutes each for the 7-DOF arm).
_JOINT_JIT = ("fatrop+jit", "sqp-hpipm+jit") if shutil.which("gcc") else ()
JOINT_FULL = JointBenchOptions(solvers=tuple(JOINT_SOLVERS) + _JOINT_JIT)
JOINT_QUICK = JointBenchOptions(
    samples=100,
    motions=("lissajous", "jumps"),
    seeds=(0,),
    duration=4.0,
    plants=("kinematic",),
    solvers=("ipopt", "ipopt-ms", "fatrop", "sqp-hpipm", "rti-hpipm"),
    tols=(1e-8,),
    survey_duration=1.0,
    survey_budget_s=10.0,
)


def options_for(space: str, quick: bool = False) -> BenchOptions:
    """The preset of a task space (``"cartesian"`` or ``"joint"``): full, or the quick one of ``rhnc bench --quick``."""
    if space == "joint":
        return JOINT_QUICK if quick else JOINT_FULL
    return QUICK if quick else FULL
