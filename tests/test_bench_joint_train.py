"""The joint-space ablation's variants (``benchmarks/bench_joint_train.py``): each mean the same training on
every joint task, whatever aids its shipped config turns on."""

import dataclasses
import sys
from pathlib import Path

import pytest

from rhnc.config import load_config, with_overrides

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))
from bench_joint_train import ICUB_SHIPPED, NO_PHASE, PANDA, PLAIN, UNGATED, VARIANTS  # noqa: E402

TASKS = ("icub_joint", "panda_joint")


@pytest.fixture(scope="module")
def shipped():
    return {t: load_config(ROOT / "configs" / f"{t}.toml") for t in TASKS}


def _training(cfg) -> dict:
    return {"policy": dataclasses.asdict(cfg.policy), "train": dataclasses.asdict(cfg.train)}


@pytest.mark.parametrize("task", TASKS)
def test_plain_undoes_every_training_aid(shipped, task):
    t = with_overrides(shipped[task], PLAIN)
    assert t.policy.residual == "none" and t.train.pretrain_steps == 0 and t.train.onpolicy_fraction == 0
    assert t.train.closed_loop_weight == 0 and t.train.select == "last" and t.train.imitation_weight == 0


@pytest.mark.parametrize("name", [n for n, v in VARIANTS.items() if set(PLAIN) <= set(v)])
def test_variants_built_on_plain_mean_the_same_on_both_tasks(shipped, name):
    """The training and policy sections a variant sets are the same on the iCub and the Panda task but for the
    fields neither it nor PLAIN sets (the tasks' own batch, teacher states, ...)."""
    a, b = (_training(with_overrides(shipped[t], VARIANTS[name])) for t in TASKS)
    set_by = {k.split(".", 1)[1] for k in VARIANTS[name]} | {k.split(".", 1)[1] for k in PLAIN}
    for section in ("policy", "train"):
        for key in set_by & a[section].keys():
            assert a[section][key] == b[section][key], (name, key)


def test_shipped_recipes_are_their_variants(shipped):
    """configs/panda_joint.toml is the PANDA recipe; the iCub's "residual + teacher + on-policy" is its shipped
    config without DAgger's imitation, the fine-tune phase and the gate set after training (what the row meant
    before they were spelled out)."""
    assert with_overrides(shipped["panda_joint"], PANDA) == shipped["panda_joint"]
    assert with_overrides(shipped["icub_joint"], VARIANTS[ICUB_SHIPPED]) == shipped["icub_joint"]
    no_dagger = {**NO_PHASE, **UNGATED, "train.imitation_weight": 0.0, "train.onpolicy_labels": 0}
    assert with_overrides(shipped["icub_joint"], VARIANTS["residual + teacher + on-policy"]) == with_overrides(
        shipped["icub_joint"], no_dagger
    )
    assert with_overrides(shipped["panda_joint"], VARIANTS["Panda recipe without selection"]).train.select == "last"
