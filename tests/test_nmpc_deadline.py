"""NMPC under a per-step deadline: the budget holds over a closed loop, a miss applies the shifted previous plan and
is counted, a generous budget changes nothing, and the real-time iteration (HPIPM) of the Cartesian problem."""

import time
from pathlib import Path

import numpy as np
import pytest

from conftest import require_module  # noqa: E402

require_module("casadi", "mpc")

from rhnc.baselines.lq import lq_from_problem  # noqa: E402
from rhnc.baselines.nmpc.cartesian import NMPC  # noqa: E402
from rhnc.baselines.nmpc.joint import JointNMPC  # noqa: E402
from rhnc.baselines.nmpc.online import Deadline  # noqa: E402
from rhnc.config import load_config, with_overrides  # noqa: E402
from rhnc.errors import InputError  # noqa: E402
from rhnc.problems.cartesian import build_problem  # noqa: E402
from rhnc.problems.joint import build_joint_problem  # noqa: E402

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
BUDGET = 1e-3  # [s]
# A step may overrun the budget by the solver call it was in when the budget ran out (IPOPT's last iteration and
# its start-up; one SQP iteration) plus CasADi's call overhead: under 1 ms on this problem. The clock is the
# thread's CPU time, so that the test holds on a machine whose cores other processes share.
MARGIN = 1e-3  # [s]


@pytest.fixture(scope="module")
def joint():
    return build_joint_problem(with_overrides(load_config(CONFIGS / "planar_joint.toml"), {"dynamics.horizon": 8}))


def _state(problem, seed: int) -> np.ndarray:
    rng, arm = np.random.default_rng(seed), problem.arm
    q = rng.uniform(arm.q_min, arm.q_max)
    qd = 0.5 * problem.u_max * rng.uniform(-1, 1, problem.nq)
    return problem.state(q, qd, rng.uniform(-0.05, 0.05, problem.nc), rng.uniform(-0.2, 0.2, problem.nc))


@pytest.mark.parametrize("solver", ["sqp-qrqp", "ipopt", "sqp-hpipm", "rti-hpipm"])
def test_budget_is_respected_over_a_closed_loop(joint, solver):
    """Every step within the budget and the margin, or counted as a miss that applied the shifted previous plan.

    The SQP method runs one iteration at a time, so with qrqp (0.1-0.3 ms an iteration here) it always meets
    the bound (a last iteration longer than the one before may still end past the budget: late, counted). IPOPT (stopped at half the budget, checked between its iterations, with its start-up) and one
    HPIPM QP (0.3-2 ms here, which cannot be stopped) can overrun it on a loaded machine: such a step applies
    the shifted previous plan and is counted.
    """
    ctrl = JointNMPC(joint, solver, deadline=Deadline(seconds=BUDGET, clock="cpu"))
    x = _state(joint, 1)
    ctrl.control(x)  # initialisation before the loop starts (untimed): CasADi's work memory, the first plan
    times, late = [], []
    for _ in range(40):
        fallbacks, plan = ctrl.fallbacks, ctrl.plan
        t0 = time.thread_time()
        u = ctrl.control(x)
        times.append(time.thread_time() - t0)
        if ctrl.fallbacks > fallbacks:
            late.append(times[-1])
            np.testing.assert_array_equal(u, plan[1])
        assert np.all(np.abs(u) <= joint.u_max)
        x = joint.step(x, u)
    on_time = [t for t in times if t not in late] or [0.0]  # every step late (a loaded machine): each checked above
    assert max(on_time) <= BUDGET + MARGIN, f"slowest step {1e3 * max(on_time):.2f} ms"
    if solver == "sqp-qrqp":  # late or not, never more than the margin over (one stall of a loaded machine aside)
        assert sorted(times)[-2] <= BUDGET + MARGIN
    assert ctrl.solves == 41 and ctrl.fallbacks <= ctrl.deadline_misses <= 41
    assert ctrl.failures == 0


@pytest.mark.parametrize("solver", ["ipopt", "sqp-hpipm", "rti-qrqp"])
def test_a_miss_applies_the_shifted_previous_plan_and_is_counted(joint, solver, rng):
    """A budget no solve can meet: every step falls back to the previous plan shifted by one stage."""
    ctrl = JointNMPC(joint, solver, deadline=Deadline(seconds=1e-7))
    plan = joint.u_max * rng.uniform(-1, 1, (joint.horizon, joint.nq))
    ctrl.reset(plan)
    x = _state(joint, 2)
    for k in range(joint.horizon + 2):
        u = ctrl.control(x)
        np.testing.assert_array_equal(u, plan[min(k + 1, joint.horizon - 1)])
        x = joint.step(x, u)
    assert ctrl.deadline_misses == ctrl.fallbacks == ctrl.solves == joint.horizon + 2
    np.testing.assert_array_equal(ctrl.plan, np.tile(plan[-1], (joint.horizon, 1)))


def test_a_generous_budget_changes_nothing(joint):
    """Solved within the budget, the deadline's controller applies the converged solution, as without it."""
    free = JointNMPC(joint, "ipopt", tol=1e-10)
    timed = JointNMPC(joint, "ipopt", tol=1e-10, deadline=Deadline(seconds=30.0))
    x = y = _state(joint, 3)
    for _ in range(5):
        u, v = free.control(x), timed.control(y)
        np.testing.assert_allclose(v, u, atol=1e-12)
        x, y = joint.step(x, u), joint.step(y, v)
    assert timed.deadline_misses == timed.fallbacks == 0


def test_an_iteration_budget_stops_the_solver_there(joint):
    ctrl = JointNMPC(joint, "ipopt", deadline=Deadline(iterations=2))
    sol = ctrl.solve(_state(joint, 4))
    assert sol.iterations == 2 and not ctrl.failures  # stopped by design, not a failure
    assert ctrl.deadline_misses == 0  # no time budget: nothing to miss


def test_real_time_iteration_with_hpipm_on_the_cartesian_problem(lq_cfg):
    """One SQP iteration with HPIPM solves the linear-quadratic problem exactly: the Riccati law in closed loop."""
    import casadi

    assert casadi.has_conic("hpipm")
    problem = build_problem(lq_cfg)
    K0 = lq_from_problem(problem).K[0]
    ctrl = NMPC(problem, "sqp-hpipm", tol=1e-10, deadline=Deadline(iterations=1))
    x = 0.01 * np.ones(problem.n)
    for _ in range(10):
        u = ctrl.control(x)
        np.testing.assert_allclose(u, -K0 @ x, atol=1e-7 * problem.u_max)
        x = problem.step(x, u)
    assert ctrl.failures == 0 and ctrl.last_solution().iterations == 1


def test_deadline_is_checked():
    with pytest.raises(InputError, match="positive"):
        Deadline(seconds=0.0)
    with pytest.raises(InputError, match="clock"):
        Deadline(seconds=1.0, clock="cycles")
