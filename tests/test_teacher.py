"""The training aids of issue 19: the batch optimiser (teacher), the residual on the DLS law, on-policy states."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rhnc.analysis.bench.loops import PinvLaw, run_joint
from rhnc.analysis.bench.metrics import loop_metrics
from rhnc.config import load_config, with_overrides
from rhnc.online.targets import target_trajectory
from rhnc.policy.network import init_params, input_map, input_scale
from rhnc.policy.residual import ResidualOutput
from rhnc.policy.runtime import Controller
from rhnc.problems.joint import REFERENCE_GAIN, build_joint_problem
from rhnc.training._imitation import Imitation
from rhnc.training.onpolicy import OnPolicySampler, target_bank
from rhnc.training.residual import dls_law_jax, residual_jax, zero_last_layer
from rhnc.training.select import LAW_STEP
from rhnc.training.teacher import batch_optimum, impulse_response
from rhnc.training.trainer import make_command, make_rollout, train

CONFIGS = __import__("pathlib").Path(__file__).resolve().parents[1] / "configs"


@pytest.fixture(scope="module")
def icub():
    cfg = with_overrides(load_config(CONFIGS / "icub_joint.toml"), {"policy.hidden": [16]})
    return cfg, build_joint_problem(cfg)


def _near_states(problem, count, seed):
    """States of the tracking regime: errors of a few centimetres at most, as the closed loop meets them."""
    x = np.asarray(problem.sample_x0(jax.random.PRNGKey(seed), count), float)
    q, qd, e, w = problem.split(x)
    e = e * np.minimum(1.0, 0.03 / np.maximum(np.linalg.norm(e, axis=1, keepdims=True), 1e-9))
    return problem.state(q, qd, e, 0.3 * w)


def test_impulse_response_is_the_models(icub):
    _, P = icub
    C = impulse_response(P)
    assert C.shape == (P.horizon, P.horizon)
    assert np.allclose(np.triu(C, 1), 0.0) and np.all(np.diag(C) > 0)


def test_batch_optimum_equals_ipopt_and_never_worse_than_start(icub):
    from rhnc.baselines.nmpc.joint import JointNMPC

    _, P = icub
    x0 = _near_states(P, 6, 1)
    us0 = P.reference_rollout(x0)[1]
    j0 = P.rollout_cost(*P.reference_rollout(x0))
    bo = batch_optimum(P, x0, us0, iterations=60)
    # IPOPT (exact Hessian, tol 1e-10) from the same warm start: the same local optimum (a redundant arm has
    # several; IPOPT from zero commands may find another, see benchmarks/RESULTS.md, "Joint-space training ablation")
    nmpc = JointNMPC(P, "ipopt-ms", tol=1e-10, warm_start=False)
    ip = np.array([nmpc.solve(x, us_guess=u).cost for x, u in zip(x0, us0)])
    assert np.all(bo.cost <= j0 * (1 + 1e-5))
    # the same optimum, to float32 and Gauss-Newton's convergence: relative above a cost of 1, absolute below.
    # Known gap (README, "Joint-space control"): in 60 iterations 4 of these 6 states match IPOPT to 2e-5, two stall
    # at 0.7 % and 7.5 % (Gauss-Newton's slow convergence with the projected bound).
    gap = np.abs(bo.cost - ip) / np.maximum(ip, 1.0)
    assert np.median(gap) <= 2e-3 and np.all(gap <= 0.1), (bo.cost, ip)
    assert np.allclose(P.rollout_cost(bo.xs.astype(float), bo.us.astype(float)), bo.cost, rtol=1e-3)
    # Measured at training precision (x64 off) too: the same two stalls. More iterations narrow them (200: every
    # gap below 7e-3 on other tracking states), float64 does not (60 iterations: alike).


def test_batch_optimum_beats_a_network(icub):
    cfg, P = icub
    x0 = np.asarray(P.sample_x0(jax.random.PRNGKey(2), 32), float)
    scale = input_scale(input_map(np.asarray(P.scaling_states(x0)), P.input_angles))
    params = init_params(jax.random.PRNGKey(0), P.horizon, scale.shape[-1], P.m, (16,))
    xs, us, j = jax.vmap(make_rollout(P), (None, None, 0))(
        params, jnp.asarray(scale, jnp.float32), jnp.asarray(x0, jnp.float32)
    )
    bo = batch_optimum(P, x0, np.asarray(us), iterations=20)
    assert np.all(bo.cost <= np.asarray(j) * (1 + 1e-5))
    assert np.mean(bo.cost) < 0.9 * np.mean(np.asarray(j))


def test_dls_law_jax_equals_pinv_command(icub):
    _, P = icub
    x = np.asarray(P.sample_x0(jax.random.PRNGKey(3), 64), float)
    u = np.asarray(jax.vmap(dls_law_jax(P, REFERENCE_GAIN))(jnp.asarray(x, jnp.float32)))
    assert np.allclose(u, P.pinv_command(x, REFERENCE_GAIN), atol=2e-4 * P.u_max.max())


def test_untrained_residual_equals_the_law(icub):
    cfg, P = icub
    cfg = with_overrides(cfg, {"policy.residual": "dls"})
    x = np.asarray(P.sample_x0(jax.random.PRNGKey(4), 64), float)
    scale = input_scale(input_map(np.asarray(P.scaling_states(x)), P.input_angles))
    params = zero_last_layer(init_params(jax.random.PRNGKey(0), P.horizon, scale.shape[-1], P.m, (16,)))
    law = P.pinv_command(x, REFERENCE_GAIN)
    # NumPy runtime, batch and single-state paths
    ctrl = Controller(cfg, {k: np.asarray(v) for k, v in params.items()}, scale, P.u_max)
    assert np.allclose(ctrl.control(x), law, atol=1e-12)
    assert np.allclose(ctrl.control(x[0]), law[0], atol=1e-12)
    # the training rollout: its cost is the law's
    out = residual_jax(ResidualOutput(P, 1.0))
    _, _, j = jax.vmap(make_rollout(P, "float32", out), (None, None, 0))(
        params, jnp.asarray(scale, jnp.float32), jnp.asarray(x, jnp.float32)
    )
    j_law = P.rollout_cost(*P.reference_rollout(x))
    assert np.allclose(np.asarray(j), j_law, rtol=1e-3, atol=1e-3)
    # gradient reaches the residual where the law sits at its bound
    command = make_command(P, "float32", out)
    stage0 = jax.tree_util.tree_map(lambda v: v[0], params)
    sat = int(np.argmax(np.any(np.abs(law) >= P.u_max * (1 - 1e-9), axis=1)))
    g = jax.grad(
        lambda p: jnp.sum(command(p, jnp.asarray(scale[0], jnp.float32), jnp.asarray(x[sat], jnp.float32)) ** 2)
    )(stage0)
    last = max(k for k in g if k.startswith("b"))
    assert np.all(np.abs(np.asarray(g[last])) > 0)


def test_onpolicy_states_follow_the_networks(icub):
    cfg, P = icub
    x = np.asarray(P.sample_x0(jax.random.PRNGKey(5), 64), float)
    scale = jnp.asarray(input_scale(input_map(np.asarray(P.scaling_states(x)), P.input_angles)), jnp.float32)
    sampler = OnPolicySampler(cfg, P, make_command(P), motions=3, duration=1.0)
    a = init_params(jax.random.PRNGKey(0), P.horizon, scale.shape[-1], P.m, (16,))
    b = init_params(jax.random.PRNGKey(1), P.horizon, scale.shape[-1], P.m, (16,))
    sa, sb = np.asarray(sampler.collect(a, scale)), np.asarray(sampler.collect(b, scale))
    assert sa.shape == (3 * 51, P.n) and np.all(np.isfinite(sa))
    assert np.allclose(sa, np.asarray(sampler.collect(a, scale)))  # the same networks: the same states
    assert np.abs(sa - sb).max() > 1e-3  # other networks: other states
    q = sa[:, : P.nq]
    assert np.all(q >= P.arm.q_min - 0.05) and np.all(q <= P.arm.q_max + 0.05)


# The shipped training method: the fields configs/icub_joint.toml sets beyond the plain networks'.
SHIPPED = load_config(CONFIGS / "icub_joint.toml")
METHOD = {
    "policy.residual": SHIPPED.policy.residual,
    **{
        f"train.{k}": getattr(SHIPPED.train, k)
        for k in (
            "learning_rate",
            "pretrain_steps",
            "teacher_iterations",
            "onpolicy_fraction",
            "onpolicy_every",
            "imitation_weight",
            "onpolicy_labels",
        )
    },
}
# Small budgets (measured on the planar task: 150 ERIM steps after 300 imitation steps on 256 states solved in 15
# iterations tied with the law; these beat it by 5 %)
TINY = {
    "policy.hidden": [16],
    "train.steps": 300,
    "train.eval_every": 100,
    "train.batch": 128,
    "train.validation": 128,
    "train.pretrain_steps": 1000,
    "train.teacher_states": 512,
    "train.teacher_iterations": 40,
    "train.onpolicy_every": 100,
    "train.onpolicy_labels": 64,
    # the recipe up to DAgger: the closed-loop fine-tune phase shipped after it (train.finetune_steps) and the
    # phase's selection are left out (tested in test_training_finetune.py), so these runs cost what they did
    "train.finetune_steps": 0,
    "train.select": "last",
}


def _closed_loop_cost(ctrl, cfg, problem, seconds):
    """Summed stage cost of the joint problem over a Lissajous motion and jumps (kinematic plant)."""
    total = 0.0
    for kind in ("lissajous", "jumps"):
        _, target = target_trajectory(cfg, problem.arm, kind=kind, duration=seconds, seed=3)
        total += loop_metrics(*run_joint(ctrl, cfg, problem.arm, target, plant="kinematic", seed=3), problem)["cost"]
    return total


def test_shipped_method_at_a_small_budget_beats_the_pseudo_inverse_law_in_closed_loop():
    """The shipped recipe (residual on DLS, teacher pre-training, on-policy fine-tuning with DAgger), on the planar task
    (cheap to compile) with tiny budgets: its closed-loop cost is below the law it starts from."""
    tc = SHIPPED.train
    assert (
        SHIPPED.policy.residual == "dls" and tc.pretrain_steps > 0 and tc.onpolicy_fraction > 0 and tc.onpolicy_labels
    )
    cfg = with_overrides(load_config(CONFIGS / "planar_joint.toml"), {**METHOD, **TINY})
    problem = build_joint_problem(cfg)
    ctrl = Controller.from_trained(train(cfg))
    nn, law = _closed_loop_cost(ctrl, cfg, problem, 3.0), _closed_loop_cost(PinvLaw(problem), cfg, problem, 3.0)
    assert nn < law, (nn, law)


@pytest.fixture(scope="module")
def tiny_icub():
    """The TINY-budget recipe on the iCub with closed-loop selection: one training for the two tests below (the
    selection only scores the candidates, so its last one is the run's last networks)."""
    cfg = with_overrides(SHIPPED, {**TINY, "train.select": "closed_loop", "train.select_every": 100})
    return cfg, build_joint_problem(cfg), train(cfg)


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="measured: at the TINY budget the recipe's last networks cost 3682 on the iCub's held-out bank against the "
    "law's 3058 (it beats the law at its full budget); a known gap of issue 19, held here so that closing it shows",
)
def test_shipped_method_at_a_small_budget_beats_the_law_on_the_icub(tiny_icub):
    """The run's last networks (what ``train.select = "last"`` returns) cost less than the law on the held-out bank."""
    h = tiny_icub[2].history
    assert h["select_cost"][-1] < h["select_cost"][h["select_step"].index(LAW_STEP)], h["select_cost"]


@pytest.mark.slow
def test_with_closed_loop_selection_the_small_budget_recipe_is_never_worse_than_the_law_on_the_icub(tiny_icub):
    """With train.select = "closed_loop" the TINY-budget recipe returns its best candidate on the held-out bank, the
    law among them: never worse than the law there, nor (the generalisation this checks) in the test's closed loop."""
    cfg, problem, trained = tiny_icub
    h = trained.history
    assert h["select_step"] == [LAW_STEP, 0, 100, 200, 300], h["select_step"]
    assert min(h["select_cost"]) <= h["select_cost"][0]
    ctrl = Controller.from_trained(trained)
    nn, law = _closed_loop_cost(ctrl, cfg, problem, 3.0), _closed_loop_cost(PinvLaw(problem), cfg, problem, 3.0)
    assert nn <= law * (1 + 1e-9), (nn, law, h["select_step"], h["select_cost"])


def test_dagger_labels_are_the_optima_at_the_policys_own_states(icub):
    """The imitation set grows by the optima of on-policy states, warm-started from the networks' rollouts (so
    never worse than them), and the imitation weight decays from w0 to w0 * imitation_final."""
    cfg, P = icub
    cfg = with_overrides(
        cfg,
        {
            "train.onpolicy_labels": 8,
            "train.imitation_weight": 2.0,
            "train.onpolicy_fraction": 0.3,
            "train.teacher_iterations": 5,
        },
    )
    x = np.asarray(P.sample_x0(jax.random.PRNGKey(6), 64), float)
    scale = jnp.asarray(input_scale(input_map(np.asarray(P.scaling_states(x)), P.input_angles)), jnp.float32)
    params = init_params(jax.random.PRNGKey(0), P.horizon, scale.shape[-1], P.m, (16,))
    rollout, command = make_rollout(P), make_command(P)
    im = Imitation(cfg, P, rollout, command, params, None, collections=2)
    pool = np.asarray(OnPolicySampler(cfg, P, command, motions=2, duration=1.0).collect(params, scale))
    im.label(pool, params, scale, jax.random.PRNGKey(1))
    assert im.count == 8 and len(im.X) == 16
    rows = [np.argmin(np.abs(pool - xi).sum(1)) for xi in im.X[:8, 0]]
    np.testing.assert_allclose(im.X[:8, 0], pool[rows], atol=1e-6)  # the labelled states are the pool's
    _, _, j_nn = jax.vmap(rollout, (None, None, 0))(params, scale, jnp.asarray(pool[rows], jnp.float32))
    xs = np.concatenate([im.X[:8], P.step(im.X[:8, -1].astype(float), im.Y[:8, -1].astype(float))[:, None]], 1)
    j_label = P.rollout_cost(xs.astype(float), im.Y[:8].astype(float))
    assert np.all(j_label <= np.asarray(j_nn) * (1 + 1e-4)) and np.mean(j_label) < np.mean(np.asarray(j_nn))
    w = [float(im.weight(k)) for k in (0, cfg.train.steps)]
    assert w == pytest.approx([2.0, 2.0 * cfg.train.imitation_final], rel=1e-6)


@pytest.mark.parametrize("path", sorted(CONFIGS.glob("*_joint.toml")), ids=lambda p: p.stem)
def test_every_shipped_joint_task_passes_its_own_checks(path):
    """Each shipped joint task loads under the config rules, and what its training uses holds for it: the
    teacher's linear, decoupled servo model (``impulse_response`` raises otherwise), an untrained residual equal to
    the law (and a teacher or closed-loop selection beside it: a residual trained alone loses the law's precision near
    the target), the on-policy target bank."""
    cfg = load_config(path)
    problem = build_joint_problem(cfg)
    tc = cfg.train
    if tc.pretrain_steps > 0 or tc.imitation_weight > 0:
        C = impulse_response(problem)
        assert np.all(np.diag(C) > 0)
    if cfg.policy.residual != "none":
        x = np.asarray(problem.sample_x0(jax.random.PRNGKey(0), 16), float)
        scale = input_scale(input_map(np.asarray(problem.scaling_states(x)), problem.input_angles))
        params = zero_last_layer(
            init_params(jax.random.PRNGKey(0), problem.horizon, scale.shape[-1], problem.m, cfg.policy.layers)
        )
        ctrl = Controller(cfg, {k: np.asarray(v) for k, v in params.items()}, scale, problem.u_max)
        np.testing.assert_allclose(ctrl.control(x), problem.pinv_command(x, REFERENCE_GAIN), atol=1e-12)
        # a residual trained by ERIM alone lost the law's precision near the target (iCub): a teacher beside it, or
        # closed-loop selection, which keeps the law unless a candidate beats it in closed loop
        assert tc.pretrain_steps > 0 or tc.select == "closed_loop"
    if tc.onpolicy_fraction > 0:
        goals, vels, _ = target_bank(cfg, problem.arm, 3, 1.0)
        assert np.all(np.isfinite(goals)) and np.all(np.isfinite(vels))
