"""The frontier's headline figures (:mod:`rhnc.analysis.bench.realtime`) on made-up frontiers with known answers."""

import pytest

from rhnc.analysis.bench.realtime import cheapest_matching_budget, cost_at_budget, headlines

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
