"""Task config validation: every wrong or missing field is named, with what is allowed."""

import json
import tomllib

import numpy as np
import pytest

from conftest import PLANAR, ROOT
from rhnc.config import TaskConfig, config_from_dict, config_to_dict, load_config, with_overrides
from rhnc.config import task as _C
from rhnc.config.rules import RULES
from rhnc.errors import ConfigError
from rhnc.factory import ARM_RULES
from rhnc.problems.joint import build_joint_problem

# Every shipped joint-space task, found by its [task] space (a new file is covered without a list to update).
JOINT_TASKS = sorted(
    p for p in (ROOT / "configs").glob("*.toml") if tomllib.loads(p.read_text()).get("task", {}).get("space") == "joint"
)


def _data():
    with open(PLANAR, "rb") as fh:
        return tomllib.load(fh)


def test_shipped_config_loads_and_round_trips(planar_cfg):
    assert planar_cfg.task.arm == "planar" and planar_cfg.nc == 2
    assert config_from_dict(config_to_dict(planar_cfg)) == planar_cfg


def test_the_shipped_joint_tasks_are_all_found():
    assert {"planar_joint", "icub_joint", "panda_joint"} <= {p.stem for p in JOINT_TASKS}


@pytest.mark.parametrize("path", JOINT_TASKS, ids=lambda p: p.stem)
def test_every_shipped_joint_task_passes_its_own_config_checks(path):
    data = tomllib.loads(path.read_text())
    cfg = load_config(path)  # every field's range and choices, then the rule table with the arm's rules
    assert cfg.task.name == path.stem  # benchmarks and controller files go by the task's name
    for rule in RULES + ARM_RULES:  # each rule passes and fills in nothing the file leaves to it
        assert (rule.check(cfg, data) or cfg) == cfg, rule.name
    assert config_from_dict(json.loads(json.dumps(config_to_dict(cfg)))) == cfg  # as a controller file keeps it
    problem = build_joint_problem(cfg)  # the bounds match the arm's joints
    arm = problem.arm
    assert np.all(problem.u_max > 0)
    assert np.all(problem.u_max <= np.minimum(arm.qd_max, cfg.plant.joint_speed_max) + 1e-12)  # the plant's limits
    # home strictly inside every barrier margin: the posture term never pulls the arm into the barrier
    assert np.all(problem.A_lim @ arm.q_home < problem.b_lim - problem.d_lim)


@pytest.mark.parametrize(
    "section, key, value, message",
    [
        ("dynamics", "discretisation", "rk4", "dynamics.discretisation: must be one of 'exact', 'euler', got 'rk4'"),
        ("dynamics", "dt", -0.01, "dynamics.dt: must be > 0.0 and <= 1.0, got -0.01"),
        ("dynamics", "horizon", 2.5, "dynamics.horizon: must be a int"),
        ("cost", "r", -1, "cost.r: must be >= 0.0 and <= 1000000.0, got -1.0"),
        ("bounds", "u_max", "big", "bounds.u_max: must be a float"),
        ("train", "optimizer", "lbfgs", "train.optimizer: must be one of 'adam', 'sgd'"),
        ("train", "steps", True, "train.steps: must be a int"),
        ("dynamics", "dt", float("nan"), "dynamics.dt: must be a finite number, got nan"),
        ("bounds", "u_max", float("inf"), "bounds.u_max: must be a finite number, got inf"),
    ],
)
def test_wrong_field_is_named(section, key, value, message):
    data = _data()
    data[section][key] = value
    with pytest.raises(ConfigError) as err:
        config_from_dict(data)
    assert message in str(err.value)


def test_missing_and_unknown_fields_are_named():
    data = _data()
    del data["bounds"]["u_max"]
    with pytest.raises(ConfigError, match=r"bounds\.u_max: missing required field"):
        config_from_dict(data)
    data = _data()
    data["cost"]["weight"] = 1.0
    with pytest.raises(ConfigError, match=r"cost\.weight: unknown field; allowed: kind, energy"):
        config_from_dict(data)
    data = _data()
    del data["dynamics"]
    with pytest.raises(ConfigError, match=r"\[dynamics\]: missing required section"):
        config_from_dict(data)
    data = _data()
    data["extras"] = {}
    with pytest.raises(ConfigError, match=r"\[extras\]: unknown section"):
        config_from_dict(data)


def test_bad_files_are_refused(tmp_path):
    with pytest.raises(ConfigError, match="no such config file"):
        load_config(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[task\nname = 1")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)


def test_overrides_are_validated(planar_cfg):
    assert with_overrides(planar_cfg, {"train.steps": 7}).train.steps == 7
    with pytest.raises(ConfigError, match="train.steps: must be >= 1"):
        with_overrides(planar_cfg, {"train.steps": 0})
    with pytest.raises(ConfigError, match="nosuch: unknown field"):
        with_overrides(planar_cfg, {"nosuch": 1})


def test_defaults_fill_optional_sections():
    """A minimal file gets every optional section at its defaults, and every default passes its own check."""
    import dataclasses
    from dataclasses import MISSING, fields

    from rhnc import config as C

    data = {k: v for k, v in _data().items() if k in ("task", "dynamics", "cost", "bounds")}
    # the constant-acceleration predictor of the shipped task brings its own estimator; defaults are checked without
    assert config_from_dict(data).estimator.kind == "kalman_ca"
    data["dynamics"] = {k: v for k, v in data["dynamics"].items() if k != "predictor"}
    cfg = config_from_dict(data)
    for name in ("sampling", "policy", "train", "plant", "estimator", "track", "faults"):
        section = getattr(cfg, name)
        defaults = type(section)()
        if name == "estimator":  # its kind follows the predictor (the constant-acceleration one needs its filter)
            defaults = dataclasses.replace(defaults, kind=section.kind)
        assert section == defaults
        C._check(name, defaults)  # raises if a default broke its own range or choices
        for f in fields(section):
            assert f.default is not MISSING or f.default_factory is not MISSING
    # one registry each: the config's choices are the owning modules' tuples
    from rhnc.online.targets import MOTIONS
    from rhnc.problems.costs import ENERGY_KINDS

    meta = {f.name: f.metadata for f in fields(C.CostSection)}
    assert meta["energy"]["choices"] is ENERGY_KINDS
    assert {f.name: f.metadata for f in fields(C.TrackSection)}["target"]["choices"] is MOTIONS
    assert {f.name: f.metadata for f in fields(C.TrainSection)}["optimizer"]["choices"] is C.OPTIMIZERS


def test_lifecycle_parts_cover_every_section_once(planar_cfg):
    from rhnc.config import _SECTIONS, PROBLEM_SECTIONS, RUN_SECTIONS, TRAINING_SECTIONS

    parts = PROBLEM_SECTIONS + TRAINING_SECTIONS + RUN_SECTIONS
    assert sorted(parts) == sorted(_SECTIONS) and len(set(parts)) == len(parts)
    changed = with_overrides(planar_cfg, {"plant.servo_tau": 0.05, "track.duration": 3.0, "train.steps": 9})
    assert changed.problem == planar_cfg.problem and changed.run != planar_cfg.run
    assert with_overrides(planar_cfg, {"cost.r": 0.5}).problem != planar_cfg.problem


def _joint_data():
    from pathlib import Path

    return tomllib.loads((Path(__file__).resolve().parents[1] / "configs" / "icub_joint.toml").read_text())


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda d: d.update(cost={"kind": "energy"}), r"\[cost\]: not used with task.space = 'joint'"),
        (lambda d: d["joint"].update(u_max=[1.0, 2.0]), "joint.u_max: needs one bound per joint"),
        (lambda d: d["joint"].update(u_max=[1.0] * 6 + [0.0]), "every bound of a list must be > 0"),
        (lambda d: d["joint"].update(features="raw"), "joint.features: must be one of 'trig', 'state'"),
        (lambda d: d["policy"].update(hidden=[64, 0]), r"policy.hidden\[1\]: must be >= 1"),
        (lambda d: d["policy"].update(hidden=[]), "policy.hidden: must be a int or a non-empty list"),
        (lambda d: d["dynamics"].update(delay_steps=2), "dynamics.delay_steps: delay-aware training is for Cartesian"),
    ],
)
def test_joint_space_fields_are_checked(change, message):
    data = _joint_data()
    change(data)
    with pytest.raises(ConfigError, match=message):
        config_from_dict(data)


def test_joint_section_is_refused_on_cartesian_tasks_and_lists_round_trip(planar_cfg):
    data = config_to_dict(planar_cfg)
    data["joint"] = {"q_e": 1.0}
    with pytest.raises(ConfigError, match=r"\[joint\]: only used with task.space = 'joint'"):
        config_from_dict(data)
    cfg = config_from_dict(_joint_data())
    assert cfg.policy.layers == (64, 64) and cfg.cost is None and cfg.bounds is None
    assert config_from_dict(json.loads(json.dumps(config_to_dict(cfg)))) == cfg


def _planar_data():
    return tomllib.loads(open(PLANAR).read())


def _minjerk_data():
    from pathlib import Path

    return tomllib.loads((Path(PLANAR).parent / "planar_minjerk.toml").read_text())


# One case per rule of the table: the data that breaks it and the message it gives.
RULE_CASES = {
    "joint tasks are of order 2": (_joint_data, lambda d: d["task"].update(order=3), "task.order: must be 2 with"),
    "joint tasks have no delay-aware training": (
        _joint_data,
        lambda d: d["dynamics"].update(delay_steps=1),
        "dynamics.delay_steps: delay-aware training is for Cartesian",
    ),
    "a list of joint bounds is positive": (
        _joint_data,
        lambda d: d["joint"].update(u_max=[1.0] * 6 + [0.0]),
        "joint.u_max: every bound of a list must be > 0",
    ),
    "[joint] only with task.space = 'joint'": (
        _planar_data,
        lambda d: d.update(joint={"q_e": 1.0}),
        r"\[joint\]: only used with task.space = 'joint'",
    ),
    "minjerk takes no energy-cost field": (
        _minjerk_data,
        lambda d: d["cost"].update(r=0.1),
        "cost.r: not used with cost.kind = 'minjerk'",
    ),
    "minjerk is of order 3": (
        _minjerk_data,
        lambda d: d["task"].update(order=2),
        "task.order: must be 3 with cost.kind = 'minjerk'",
    ),
    "[arm] exactly with task.arm = 'urdf'": (
        _planar_data,
        lambda d: d.update(arm={"urdf": "example-robot-data:panda"}),
        r"\[arm\]: only used with task.arm = 'urdf' \(task.arm is 'planar'\)",
    ),
    "arm.tool_offset is a point": (
        _planar_data,
        lambda d: (d["task"].update(arm="urdf"), d.update(arm={"urdf": "x.urdf", "tool_offset": [0.0]})),
        r"arm.tool_offset: must be \[x, y, z\]",
    ),
    "arm.workspace_center comes with a radius": (
        _planar_data,
        lambda d: (d["task"].update(arm="urdf"), d.update(arm={"urdf": "x.urdf", "workspace_radius": 0.1})),
        "arm.workspace_center: give",
    ),
    "sampling amplitudes in order": (
        _planar_data,
        lambda d: d.setdefault("sampling", {}).update(amplitude_min=0.3, amplitude_max=0.2),
        "sampling.amplitude_min: must be <= sampling.amplitude_max",
    ),
    "vision.occlusion is an interval": (
        _planar_data,
        lambda d: d.setdefault("vision", {}).update(occlusion=[1.0, -0.5]),
        "vision.occlusion: must be",
    ),
    "delay-aware vision training acts on the on-policy states": (
        _planar_data,
        lambda d: d.setdefault("vision", {}).update(training="camera"),
        "vision.training: 'camera' sees the on-policy states",
    ),
    "the acceleration predictor is for Cartesian order-2 tasks": (
        _joint_data,
        lambda d: d["dynamics"].update(predictor="constant_acceleration"),
        "dynamics.predictor: 'constant_acceleration' is for Cartesian tasks of order 2",
    ),
    "the acceleration predictor has its estimator": (
        _planar_data,
        lambda d: (d["dynamics"].update(predictor="constant_acceleration"), d.update(estimator={"kind": "kalman"})),
        "estimator.kind: the 'constant_acceleration' predictor needs",
    ),
    "gauss_newton needs a sum of squares": (
        _planar_data,
        lambda d: (d.setdefault("train", {}).update(optimizer="gauss_newton"), d["cost"].update(energy="logcosh")),
        "train.optimizer: 'gauss_newton' needs a sum-of-squares cost",
    ),
    "gauss_newton minimises the mean": (
        _minjerk_data,
        lambda d: d.setdefault("train", {}).update(optimizer="gauss_newton", loss="log"),
        "train.loss: 'gauss_newton' minimises the mean cost",
    ),
    "the residual, teacher and on-policy states are for joint tasks": (
        _planar_data,
        lambda d: d.setdefault("policy", {}).update(residual="dls"),
        "policy.residual: 'dls' needs a joint-space task",
    ),
    "one gate on the residual": (
        _joint_data,
        lambda d: d.setdefault("policy", {}).update(residual="dls", residual_gate=0.005, deploy_gate=0.01),
        "policy.deploy_gate: a gate set after training is on a residual",
    ),
    "the imitation term has labels": (
        _joint_data,
        lambda d: d.setdefault("train", {}).update(imitation_weight=1.0, pretrain_steps=0, onpolicy_labels=0),
        "train.imitation_weight: the imitation term needs labels",
    ),
    "one fine-tune step size per phase": (
        _joint_data,
        lambda d: d.setdefault("train", {}).update(finetune_steps=[10, 10], finetune_learning_rate=[1e-3]),
        "train.finetune_learning_rate: 1 step sizes for the phases",
    ),
    "the tail phase has stages to train": (
        _planar_data,
        lambda d: (d["dynamics"].update(horizon=1), d.setdefault("train", {}).update(tail_steps=10)),
        "train.tail_steps: the tail phase trains stages 1..T-1",
    ),
}


def test_every_rule_of_the_table_has_a_case():
    from rhnc.config.rules import RULES

    assert [r.name for r in RULES] == list(RULE_CASES)


@pytest.mark.parametrize("name", list(RULE_CASES))
def test_each_rule_refuses_what_it_names(name):
    from rhnc.config.rules import RULES

    make, change, message = RULE_CASES[name]
    data = make()
    config_from_dict(data)  # valid before the change
    change(data)
    with pytest.raises(ConfigError, match=message):
        config_from_dict(data)
    rule = next(r for r in RULES if r.name == name)
    cfg = TaskConfig(**{k: _C._section(k, v) for k, v in data.items()})
    with pytest.raises(ConfigError, match=message):  # the rule itself, on the config built without the rules
        rule.check(cfg, data)


def test_the_acceleration_predictor_brings_its_estimator():
    from rhnc.config.rules import apply_rules

    data = _planar_data()
    data["dynamics"]["predictor"] = "constant_acceleration"
    data.pop("estimator", None)
    cfg = TaskConfig(**{k: _C._section(k, v) for k, v in data.items()})
    assert cfg.estimator.kind == "kalman" and apply_rules(cfg, data).estimator.kind == "kalman_ca"
