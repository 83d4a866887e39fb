"""The frontier's headline figures (:mod:`rhnc.analysis.bench.realtime`) on made-up frontiers with known answers,
and the priming of a run under a deadline (on stand-in controllers); the choice of a controller file that fits the
config."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from rhnc.analysis.bench.realtime import (
    Primed,
    cheapest_matching_budget,
    cost_at_budget,
    fitting_controller,
    headlines,
)
from rhnc.config import load_config, with_overrides
from rhnc.policy.files import load_controller, save_controller

ROOT = Path(__file__).resolve().parent.parent

# Closed-loop cost relative to unlimited NMPC, per optimiser and budget [s].
FRONTIER = {
    "ipopt": {1e-4: 9.0, 1e-3: 3.0, 1e-2: 1.2, 2e-2: 1.0},
    "sqp": {1e-4: 5.0, 1e-3: 1.5, 1e-2: 1.0, 2e-2: 1.0},
    "rti": {1e-4: 8.0, 1e-3: 1.3, 1e-2: 1.3, 2e-2: 1.3},
}


def test_cheapest_matching_budget_is_the_smallest_budget_any_optimiser_matches():
    assert cheapest_matching_budget(FRONTIER, 1.4) == (1e-3, "rti")
    assert cheapest_matching_budget(FRONTIER, 1.5) == (1e-3, "rti")  # a tie at one budget: the cheaper cost
    assert cheapest_matching_budget(FRONTIER, 1.1) == (1e-2, "sqp")
    assert cheapest_matching_budget(FRONTIER, 0.9) is None


def test_cost_at_budget_leaves_out_optimisers_without_that_point():
    assert cost_at_budget(FRONTIER, 1e-4) == {"ipopt": 9.0, "sqp": 5.0, "rti": 8.0}
    assert cost_at_budget({**FRONTIER, "other": {1.0: 2.0}}, 1e-4) == {"ipopt": 9.0, "sqp": 5.0, "rti": 8.0}


def test_headlines_ratios():
    frontier = {n: {**pts, 5e-6: 20.0} for n, pts in FRONTIER.items()}
    h = headlines(frontier, 1.25, {"c": 5e-6, "numpy": 2e-5})
    assert h["matching_budget_s"] == 1e-2 and h["matching_optimiser"] == "sqp"
    assert h["time_ratio_at_equal_cost"] == pytest.approx(1e-2 / 5e-6)
    assert h["time_ratio_basis"] == "c"
    at_c = h["cost_ratio_at_equal_time"]["c"]
    assert at_c == {"budget_s": 5e-6, "ipopt": 16.0, "sqp": 16.0, "rti": 16.0}
    assert h["cost_ratio_at_equal_time"]["numpy"] == {"budget_s": 2e-5}  # no optimiser run at that budget


def test_headlines_without_c_timing_or_match():
    h = headlines(FRONTIER, 0.5, {"c": None, "numpy": 1e-4})
    assert h["matching_budget_s"] is None and h["time_ratio_at_equal_cost"] is None
    assert h["time_ratio_basis"] == "numpy"
    assert h["cost_ratio_at_equal_time"] == {"numpy": {"budget_s": 1e-4, "ipopt": 18.0, "sqp": 10.0, "rti": 16.0}}


class _Solution:
    def __init__(self, us):
        self.us = us


class _Timed:
    """A stand-in for a controller under a deadline: every call is a miss; it records how it was primed."""

    def __init__(self):
        self.reset()

    def reset(self, plan=None):
        self.plan, self.guesses = plan, []
        self.failures = self.solves = self.deadline_misses = self.fallbacks = 0

    def solve(self, x, us_guess=None):
        self.guesses.append(us_guess)
        self.solves += 1
        self.deadline_misses += 1
        return _Solution(us_guess)

    def control(self, x, stage=0):
        self.solves += 1
        self.deadline_misses += 1
        return self.plan[stage]


class _Primer:
    def __init__(self):
        self.calls = 0

    def solve(self, x, warm=True):
        self.calls += 1
        return _Solution(np.full((3, 1), float(x[0])))


def test_primed_runs_start_from_the_primer_plan_with_fresh_counters():
    timed, primer = _Timed(), _Primer()
    ctrl = Primed(timed, primer)
    for run in range(2):
        ctrl.reset()
        x0 = np.array([run + 1.0])
        assert ctrl.control(x0) == pytest.approx([run + 1.0])  # the primer's plan is the fallback
        ctrl.control(x0)
        assert primer.calls == run + 1  # once per run, at its first step
        assert np.array_equal(timed.guesses[-1], np.full((3, 1), run + 1.0))  # and the warm start
        assert ctrl.deadline_misses == 2 and ctrl.solves == 2  # the priming solve is not counted


def test_fitting_controller_refuses_a_file_trained_with_other_settings(tmp_path):
    cfg = load_config(ROOT / "configs" / "icub_joint.toml")
    shipped = load_controller(ROOT / "benchmarks" / "results" / "joint_icub_joint.npz")
    other = with_overrides(cfg, {"train.steps": cfg.train.steps + 1, "policy.residual_scale": 0.5})
    stale = save_controller(tmp_path / "stale.npz", dataclasses.replace(shipped, config=other))
    fits = save_controller(tmp_path / "fits.npz", shipped)
    said: list[str] = []
    ctrl = fitting_controller((tmp_path / "absent.npz", stale, fits), cfg, log=said.append)
    assert ctrl is not None and ctrl.config == cfg
    assert len(said) == 1 and "stale.npz refused" in said[0] and "[policy], [train]" in said[0]
    assert fitting_controller((stale,), cfg, log=said.append) is None
