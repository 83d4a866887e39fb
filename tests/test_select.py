"""Closed-loop model selection (rhnc.training.select): training returns the best-scoring candidate (the score
itself, the benchmark's metric of the NumPy loop, is tested in test_onpolicy.py)."""

import jax.numpy as jnp
import numpy as np
import pytest

from rhnc.config import load_config, with_overrides
from rhnc.policy.files import load_controller, save_controller
from rhnc.policy.record import SELECTION_KEYS
from rhnc.policy.residual import residual_output
from rhnc.problems.joint import build_joint_problem
from rhnc.training.onpolicy import OnPolicySampler
from rhnc.training.residual import residual_jax
from rhnc.training.select import HELD_OUT, LAW_STEP
from rhnc.training.trainer import make_command, train

CONFIGS = __import__("pathlib").Path(__file__).resolve().parents[1] / "configs"
RESIDUAL = {"policy.hidden": [16], "policy.residual": "dls"}


@pytest.mark.parametrize("residual", ["dls", "none"])
def test_selection_returns_the_best_recorded_candidate(residual):
    """Short runs with selection: the candidates are recorded, the returned networks score the minimum of the
    recorded scores on the held-out bank. A residual's first candidate is its law, equal to the untrained start
    (without pre-training) and never beaten by the returned networks; plain networks improve from their random
    start, so a later candidate is returned."""
    cfg = with_overrides(
        load_config(CONFIGS / "planar_joint.toml"),
        {
            **RESIDUAL,
            "policy.residual": residual,
            "train.steps": 60,
            "train.eval_every": 20,
            "train.batch": 64,
            "train.validation": 64,
            "train.learning_rate": 0.01,  # large: the candidates differ
            "train.select": "closed_loop",
            "train.select_every": 20,
            "train.select_motions": 3,
        },
    )
    problem = build_joint_problem(cfg)
    trained = train(cfg, problem=problem)
    h = trained.history
    out = None if residual == "none" else residual_jax(residual_output(cfg, problem))
    sampler = OnPolicySampler(
        cfg, problem, make_command(problem, "float32", out), motions=3, duration=6.0, seed=HELD_OUT
    )
    params = {k: jnp.asarray(v) for k, v in trained.params.items()}
    score = float(np.sum(np.asarray(sampler.closed_loop_costs(params, jnp.asarray(trained.scale, jnp.float32)))))
    assert score == pytest.approx(min(h["select_cost"]), rel=1e-6)
    best = int(np.argmin(h["select_cost"]))
    assert h["select_kept"][best] == 1 and sum(h["select_kept"]) >= 1
    if residual == "dls":
        assert h["select_step"] == [LAW_STEP, 0, 20, 40, 60]
        assert h["select_cost"][0] == pytest.approx(h["select_cost"][1], rel=1e-6)  # the untrained residual: the law
        assert score <= h["select_cost"][0]  # never worse than the law on the bank
    else:
        assert h["select_step"] == [0, 20, 40, 60]
        assert h["select_step"][best] > 0 and score < h["select_cost"][0]
    assert len(set(h["select_cost"][-4:])) == 4  # the candidates do differ


def test_default_returns_the_last_networks_and_records_no_selection():
    cfg = with_overrides(
        load_config(CONFIGS / "planar_joint.toml"),
        {**RESIDUAL, "train.steps": 20, "train.eval_every": 20, "train.batch": 32, "train.validation": 32},
    )
    trained = train(cfg)
    assert cfg.train.select == "last" and "select_cost" not in trained.history


def test_selection_is_for_joint_tasks():
    with pytest.raises(Exception, match="train.select"):
        with_overrides(load_config(CONFIGS / "planar_track.toml"), {"train.select": "closed_loop"})


def test_every_phases_candidates_are_recorded_and_kept_in_the_file(tmp_path):
    """Two selecting phases: the history lists the first phase's candidates (the law, its start, its end), then
    the second's, and the controller file keeps them as they are."""
    cfg = with_overrides(
        load_config(CONFIGS / "planar_joint.toml"),
        {
            **RESIDUAL,
            "train.steps": 20,
            "train.eval_every": 10,
            "train.batch": 32,
            "train.validation": 32,
            "train.finetune_steps": [10, 10],
            "train.select": "closed_loop",
            "train.select_every": 10,
            "train.select_motions": 2,
        },
    )
    trained = train(cfg)
    h = trained.history
    assert h["select_step"] == [LAW_STEP, 20, 30, LAW_STEP, 30, 40]
    assert h["select_cost"][0] == pytest.approx(h["select_cost"][3], rel=1e-6)  # the same law, the same bank
    assert h["select_cost"][4] == pytest.approx(min(h["select_cost"][:3]), rel=1e-6)  # phase 2 starts from the pick
    save_controller(tmp_path / "c.npz", trained)
    loaded = load_controller(tmp_path / "c.npz").history
    assert {k: loaded[k] for k in SELECTION_KEYS} == {k: [float(v) for v in h[k]] for k in SELECTION_KEYS}
