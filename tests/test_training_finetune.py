"""The fine-tune phase of a training run (train.finetune_steps, rhnc.training.trainer._phases): off by default and
at 0 steps, its first update Adam's on the gradient of the ERIM objective plus the closed-loop objective, its
checkpoints resumable."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rhnc.config import load_config, with_overrides
from rhnc.errors import ConfigError
from rhnc.policy.residual import residual_output
from rhnc.policy.runtime import Controller
from rhnc.problems.joint import build_joint_problem
from rhnc.training import trainer
from rhnc.training.onpolicy import OnPolicySampler, first_stage
from rhnc.training.residual import residual_jax
from rhnc.training.trainer import make_command, make_rollout, train

CONFIGS = __import__("pathlib").Path(__file__).resolve().parents[1] / "configs"
SMALL = {
    "policy.hidden": [16],
    "policy.residual": "dls",
    "train.steps": 20,
    "train.eval_every": 10,
    "train.batch": 32,
    "train.validation": 32,
}


@pytest.fixture(scope="module")
def base():
    return with_overrides(load_config(CONFIGS / "planar_joint.toml"), SMALL)


@pytest.fixture(scope="module")
def plain(base):
    """The run of ``base`` (no phase): what the phases start from (trained once for the file's tests)."""
    return train(base)


def _same(a, b):
    for k in a.params:
        np.testing.assert_array_equal(a.params[k], b.params[k])


def test_no_phase_changes_nothing(base, plain):
    """Off (the default) or at 0 steps, whatever its other field: the run of the same config without it."""
    assert base.train.finetune_steps == 0
    _same(train(with_overrides(base, {"train.finetune_learning_rate": 0.05})), plain)
    assert len(plain.history["step"]) == 2 and plain.steps_done == 20


def test_the_deploy_gate_leaves_training_alone(base, plain):
    """``policy.deploy_gate`` is set after training: the same networks, bit for bit; the controller's commands
    change near the target, where the gate shrinks the residual's end-effector part, and hardly far from it."""
    gated = train(with_overrides(base, {"policy.deploy_gate": 0.01}))
    _same(gated, plain)
    problem = build_joint_problem(base)
    q, qd, e, w = problem.split(np.asarray(problem.sample_x0(jax.random.PRNGKey(4), 256), float))
    unit = e / np.linalg.norm(e, axis=1, keepdims=True)
    ctrl, ctrl_gated = Controller.from_trained(plain), Controller.from_trained(gated)
    near, far = (problem.state(q, qd, d * unit, w) for d in (1e-3, 0.2))
    assert np.abs(ctrl_gated.control(near) - ctrl.control(near)).max() > 1e-3
    assert np.abs(ctrl_gated.control(far) - ctrl.control(far)).max() < 0.01 * np.max(problem.u_max)


def test_the_phases_first_step_follows_the_closed_loop_objectives_gradient(base, plain):
    """One phase step from the networks phase one ends with: Adam's first update ``-lr g / (|g| + eps)``, ``g`` the
    gradient of the log ERIM loss on step 20's batch plus ``finetune_closed_loop_weight`` times the mean log closed-loop cost
    of the on-policy bank, recomputed here; a fresh Adam (a carried-over state would not give it) and the closed
    loop's term included (the ERIM gradient alone points elsewhere)."""
    w, lr = 2.0, 1e-3
    cfg = with_overrides(
        base,
        {
            "train.finetune_closed_loop_weight": w,
            "train.closed_loop_truncate": 10,
            "train.finetune_steps": 1,
            "train.finetune_learning_rate": lr,
        },
    )
    seen = []
    first, both = plain, train(cfg, progress=lambda step, total, *_: seen.append((step, total)))
    assert both.steps_done == 21 and both.config == cfg
    assert seen == [(10, 21), (20, 21), (21, 21)]  # progress counts the whole run in both phases
    problem = build_joint_problem(cfg)
    output = residual_jax(residual_output(cfg, problem))
    rollout, command = make_rollout(problem, "float32", output), make_command(problem, "float32", output)
    sampler = OnPolicySampler(cfg, problem, command, seed=cfg.train.seed, truncate=10)
    scale = jnp.asarray(first.scale, jnp.float32)
    k_sample = jax.random.split(jax.random.PRNGKey(cfg.train.seed), 4)[1]
    x0s = problem.sample_x0(jax.random.fold_in(k_sample, 20), cfg.train.batch).astype(jnp.float32)

    def objective(params, weight):
        costs = jax.vmap(rollout, (None, None, 0))(params, scale, x0s)[2]
        erim = jnp.mean(jnp.log(costs + cfg.train.loss_eps))
        return erim + weight * jnp.mean(jnp.log(sampler.costs(*first_stage(params, scale))))

    p1 = {k: jnp.asarray(v) for k, v in first.params.items()}
    g, g_erim = jax.grad(objective)(p1, w), jax.grad(objective)(p1, 0.0)
    for k in p1:
        step = both.params[k] - first.params[k]
        gk = np.asarray(g[k], float)
        big = np.abs(gk) > 1e-3 * np.abs(gk).max()  # where float32 rounding cannot flip the sign
        np.testing.assert_allclose(step[big], (-lr * gk / (np.abs(gk) + 1e-8))[big], rtol=1e-3, atol=1e-3 * lr)
    flips = sum(int(np.sum(np.sign(g[k]) != np.sign(g_erim[k]))) for k in p1)
    assert flips > 10  # the closed loop's term changes the update


@pytest.mark.slow
def test_a_checkpoint_in_the_phase_resumes_as_the_uninterrupted_run(base):
    """Checkpoints carry the run's config; one at phase one's end and one inside the phase both continue to the
    uninterrupted run's networks and record."""
    cfg = with_overrides(base, {"train.finetune_steps": 20})
    saved = []
    whole = train(cfg, checkpoint=saved.append)
    assert [t.steps_done for t in saved] == [10, 20, 30, 40] and all(t.config == cfg for t in saved)
    for at in (1, 2):  # phase one's end (its optimiser state is not the phase's), and inside the phase
        resumed = train(cfg, resume=saved[at])
        for k in whole.params:
            np.testing.assert_allclose(resumed.params[k], whole.params[k], rtol=1e-5, atol=1e-7)
        assert resumed.history["step"] == whole.history["step"]


def test_the_phase_is_for_joint_tasks(planar_cfg):
    with pytest.raises(ConfigError, match="finetune_steps"):
        with_overrides(planar_cfg, {"train.finetune_steps": 10})


def test_phases_one_after_another(base, monkeypatch):
    """``finetune_steps = [10, 10]`` with a step size each: the first phase is the one-phase run (the checkpoint at
    its end, bit for bit), the second starts from its networks with a fresh Adam at its own step size (so the run
    is not one phase of 20 steps), and its checkpoint inside the second phase resumes to the uninterrupted run.
    The two phases, of one length, share one compiled step (built for the first, reused by the second at its own
    step size: the resumed run, which builds its own, ends at the same networks)."""
    two = with_overrides(base, {"train.finetune_steps": [10, 10], "train.finetune_learning_rate": [1e-3, 3e-2]})
    saved, built = [], []
    machinery = trainer._machinery
    monkeypatch.setattr(trainer, "_machinery", lambda *a: built.append(a[0].train.learning_rate) or machinery(*a))
    whole = train(two, checkpoint=saved.append)
    monkeypatch.undo()
    assert built == [base.train.learning_rate, 1e-3]  # the run's first steps, then both phases
    assert [t.steps_done for t in saved] == [10, 20, 30, 40] and whole.steps_done == 40
    one = train(with_overrides(base, {"train.finetune_steps": 10, "train.finetune_learning_rate": 1e-3}))
    _same(saved[2], one)
    longer = train(with_overrides(base, {"train.finetune_steps": 20, "train.finetune_learning_rate": 1e-3}))
    assert any(not np.allclose(whole.params[k], longer.params[k]) for k in whole.params)
    resumed = train(two, resume=saved[2])  # the second phase's start
    for k in whole.params:
        np.testing.assert_allclose(resumed.params[k], whole.params[k], rtol=1e-5, atol=1e-7)


def test_one_step_size_per_phase(base):
    with pytest.raises(ConfigError, match="one per phase"):
        with_overrides(base, {"train.finetune_steps": [10, 10], "train.finetune_learning_rate": [1e-3]})
    cfg = with_overrides(base, {"train.finetune_steps": [10, 0, 5], "train.finetune_learning_rate": [1e-3, 1.0, 2e-3]})
    assert cfg.train.finetune_phases == ((10, 1e-3), (5, 2e-3))  # a phase of 0 steps is none
    assert with_overrides(base, {"train.finetune_steps": [4, 6]}).train.finetune_phases == ((4, 3e-4), (6, 3e-4))
    off = {"train.finetune_steps": 0, "train.finetune_learning_rate": [1e-3, 2e-3]}  # phases off: the list unread
    assert with_overrides(base, off).train.finetune_phases == ()


def test_the_tail_phase_trains_the_later_stages_and_keeps_stage_0(base, plain):
    """``train.tail_steps``: stage 0 (the network on line) bit for bit the run's without the tail, so the closed
    loop's command is too; every later stage moved, and the whole chain's validation cost fell over the phase."""
    cfg = with_overrides(base, {"train.tail_steps": 40, "train.tail_learning_rate": 3e-3})
    seen = []
    tail = train(cfg, progress=lambda step, total, *_: seen.append((step, total)))
    assert tail.steps_done == 60 and tail.config == cfg and seen[-1] == (60, 60)
    for k in plain.params:
        np.testing.assert_array_equal(tail.params[k][0], plain.params[k][0])
        moved = np.abs(tail.params[k][1:] - plain.params[k][1:]).reshape(base.dynamics.horizon - 1, -1).max(1)
        assert np.all(moved > 0), k
    x = np.asarray(build_joint_problem(cfg).sample_x0(jax.random.PRNGKey(3), 64), float)
    np.testing.assert_array_equal(Controller.from_trained(tail).control(x), Controller.from_trained(plain).control(x))
    h = tail.history
    assert h["step"][1] == 20 and h["val_cost"][-1] < h["val_cost"][1]


@pytest.mark.slow
def test_a_checkpoint_in_the_tail_phase_resumes_as_the_uninterrupted_run(base):
    """After a fine-tune phase: the checkpoint at the tail's start (a fresh Adam) and one inside it both continue
    to the uninterrupted run."""
    cfg = with_overrides(base, {"train.finetune_steps": 10, "train.tail_steps": 20})
    saved = []
    whole = train(cfg, checkpoint=saved.append)
    assert [t.steps_done for t in saved] == [10, 20, 30, 40, 50]
    for at in (2, 3):
        resumed = train(cfg, resume=saved[at])
        for k in whole.params:
            np.testing.assert_allclose(resumed.params[k], whole.params[k], rtol=1e-5, atol=1e-7)
        assert resumed.history["step"] == whole.history["step"]
