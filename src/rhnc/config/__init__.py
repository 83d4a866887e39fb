"""Task configuration: a TOML file validated into frozen dataclasses.

A task file has the sections below; ``[task]``, ``[dynamics]``, ``[cost]`` and
``[bounds]`` are required, the others fall back to the defaults documented on
each field. Every field is checked for type and range, and an unknown or
missing field is refused with a :class:`~rhnc.errors.ConfigError` naming it
(``cost.r: must be >= 0, got -1``). Units are SI: metres, seconds, radians.

The package: :mod:`~rhnc.config.fields` (a field's range and the check of a value),
:mod:`~rhnc.config.sections` (one frozen dataclass per section; ``[policy]`` and ``[train]`` in
:mod:`~rhnc.config.training`), :mod:`~rhnc.config.rules` (the rules
across sections, a table) and :mod:`~rhnc.config.task` (the whole config, TOML in and out, overrides).
The rules that need the arm are added by :mod:`rhnc.factory` (imported by ``import rhnc``).
"""

# _check, _f and _SECTIONS are private but read by rhnc.analysis.sweep (its own schema) and the tests
from rhnc.config.fields import DISCRETISATIONS, OPTIMIZERS, PLANT_MODELS, _check, _f  # noqa: F401
from rhnc.config.sections import (  # noqa: F401
    _SECTIONS,
    ArmSection,
    BoundsSection,
    CostSection,
    DynamicsSection,
    EstimatorSection,
    FaultsSection,
    JointSection,
    PlantSection,
    PolicySection,
    SamplingSection,
    TaskSection,
    TrackSection,
    TrainSection,
    VisionSection,
)
from rhnc.config.task import (
    PROBLEM_SECTIONS,
    RUN_SECTIONS,
    TRAINING_SECTIONS,
    ProblemConfig,
    RunConfig,
    TaskConfig,
    check_field,
    config_from_dict,
    config_to_dict,
    load_config,
    read_toml,
    with_overrides,
)

__all__ = [
    "TaskSection",
    "DynamicsSection",
    "CostSection",
    "BoundsSection",
    "SamplingSection",
    "JointSection",
    "PolicySection",
    "TrainSection",
    "PlantSection",
    "EstimatorSection",
    "TrackSection",
    "FaultsSection",
    "VisionSection",
    "ArmSection",
    "TaskConfig",
    "ProblemConfig",
    "RunConfig",
    "PROBLEM_SECTIONS",
    "TRAINING_SECTIONS",
    "RUN_SECTIONS",
    "DISCRETISATIONS",
    "OPTIMIZERS",
    "PLANT_MODELS",
    "load_config",
    "config_from_dict",
    "config_to_dict",
    "check_field",
    "read_toml",
    "with_overrides",
]
