"""The generated C's step time (rhnc.analysis.bench.ctiming): the harness's figures, and of several runs the one
of least median."""

import types

import numpy as np

from rhnc.analysis.bench import ctiming
from rhnc.analysis.bench.suboptimality import held_out_states
from rhnc.policy.runtime import load
from rhnc.problems.joint import build_joint_problem


def test_the_harness_times_the_generated_c(panda_joint_file):
    """Compiled and run for real (the joint Panda with its law): per-call figures in microseconds, ordered."""
    ctrl = load(panda_joint_file)
    states = held_out_states(build_joint_problem(ctrl.config), 32, 0)
    for runs in (1, 2):
        t = ctiming.c_step_time_us(ctrl, states, repeat=50, runs=runs)
        assert t is not None and 0 < t["median"] <= t["p99"] <= t["max"] < 1e6, t


def test_several_runs_return_the_run_of_least_median(panda_joint_file, monkeypatch):
    """The figures of one run, the one whose median is least (not the least of each figure over the runs)."""
    outputs = iter(["3000 4000 5000\n", "2000 9000 9500\n", "2500 3000 3100\n"])  # [ns], one per run

    def run(cmd, **kw):  # the compiled harness's runs (the compiler is called from rhnc.export.c_harness)
        assert str(cmd[0]).endswith("timing")
        return types.SimpleNamespace(stdout=next(outputs))

    monkeypatch.setattr(ctiming, "subprocess", types.SimpleNamespace(run=run))
    ctrl = load(panda_joint_file)
    t = ctiming.c_step_time_us(ctrl, np.zeros((4, ctrl.n)), repeat=10, runs=3)
    assert t == {"median": 2.0, "p99": 9.0, "max": 9.5}
