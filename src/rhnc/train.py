"""Training by the Extended Ritz Method: minimise the expected finite-horizon cost, eq. (8).

Each step draws fresh initial states, rolls the ``T`` stage networks forward
in closed loop (:func:`rhnc.rollout.scan_rollout`, batched by ``vmap``: the forward phase),
differentiates the mean cost (autodiff: the backward phase of eqs. (12)-(13),
see :mod:`rhnc.adjoint` for the explicit recursion) and updates. Steps run in
compiled chunks (``lax.fori_loop``; one compilation for the whole run), each
followed by the cost on a fixed validation set, a progress callback and an
optional checkpoint. Results are reproducible from the seed: step ``k`` draws
its states from ``fold_in(key, k)``, so a resumed run repeats an uninterrupted one.

Training sees the problem only through :class:`rhnc.interfaces.Problem`
(dynamics, cost, sampler, bound, and the optional reference law, scaling
states and residuals), so any problem that has them trains the same way.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable

import numpy as np

from .config import TaskConfig, TrainSection
from .errors import InputError, TrainingError
from .interfaces import Problem
from .policy import init_params, input_map, input_scale, network, param_names
from .problem import problem_for
from .rollout import scan_rollout
from .sharding import batch_splitter
from .trained import Trained, empty_history

__all__ = ["Trained", "make_rollout", "make_optimizer", "check_resume", "train"]

Progress = Callable[[int, int, float, float], None]  # (step, total, train cost, validation cost)


def make_command(problem: Problem, dtype: str = "float32", output=None):
    """``command(stage_params, stage_scale, x) -> u``: one stage's command for one state (JAX), ``output`` as
    in :func:`make_rollout`."""
    U, angles = np.asarray(problem.u_max, dtype), problem.input_angles

    def command(p, s, x):
        u = network(p, s, x, U, angles)
        return u if output is None else output(x, u)

    return command


def make_rollout(problem: Problem, dtype: str = "float32", output=None):
    """``rollout(params, scale, x0) -> (xs (T+1, n), us (T, m), cost)`` for one ``x0`` (JAX, differentiable).

    ``output(x, u_net) -> u`` (JAX, one state) maps the network's output to the command (a residual on a
    law, :mod:`rhnc.policy_residual`); default the network's output itself."""
    command = make_command(problem, dtype, output)

    def policy(stage, x):
        return command(*stage, x)

    def rollout(params, scale, x0):
        xs, us = scan_rollout(problem.step, policy, (params, scale), x0)
        return xs, us, problem.rollout_cost(xs, us).astype(x0.dtype)

    return rollout


def make_optimizer(tc: TrainSection, total_steps: int):
    """Adam with an exponentially decaying step (default), or the paper's stochastic gradient.

    ``sgd`` is eq. (10) exactly: ``w(k+1) = w(k) - alpha(k) g(k) + eta (w(k) - w(k-1))``
    with the Robbins-Monro step ``alpha(k) = alpha0 c / (c + k)``
    (``sum alpha = inf``, ``sum alpha^2 < inf``).
    """
    import optax

    if tc.optimizer == "adam":
        return optax.adam(optax.exponential_decay(tc.learning_rate, max(total_steps, 1), tc.lr_final))
    alpha0, c = tc.learning_rate, tc.rm_c
    return optax.chain(optax.scale_by_schedule(lambda k: -alpha0 * c / (c + k)), optax.trace(decay=tc.momentum))


def _batch_residuals(problem: Problem, rollout, scale, split):
    """Residuals of a batch ``(N, n)`` (laid across devices by ``split``) whose sum of squares is the mean cost
    (:meth:`Problem.rollout_residuals`)."""
    import jax

    def one(params, x0):
        xs, us, _ = rollout(params, scale, x0)
        return problem.rollout_residuals(xs, us).astype(x0.dtype)

    def batch(params, x0s):
        return jax.vmap(one, (None, 0))(params, split(x0s)).ravel() / np.sqrt(x0s.shape[0])

    return batch


def _chain_request(cfg: TaskConfig):
    """The ``[arm]`` section without the workspace ball training writes into it (``None`` without a URDF arm)."""
    return None if cfg.arm is None else dataclasses.replace(cfg.arm, workspace_center=[], workspace_radius=0.0)


def check_resume(checkpoint: Trained, cfg: TaskConfig) -> None:
    """Refuse a checkpoint that cannot continue as ``cfg``: no optimiser state, another task, seed or optimiser.

    Raises
    ------
    InputError
        Saying why (the caller adds which file).
    """
    if not checkpoint.opt_state:
        raise InputError("holds no optimiser state, so it cannot be resumed")
    old = checkpoint.config
    # the problem and controller sections (rhnc.config.PROBLEM_SECTIONS) must match; run settings may change
    if dataclasses.replace(old.problem, arm=_chain_request(old)) != dataclasses.replace(
        cfg.problem, arm=_chain_request(cfg)
    ):
        raise InputError("was trained for a different task")
    if old.train.seed != cfg.train.seed or old.train.optimizer != cfg.train.optimizer:
        raise InputError("was trained with another seed or optimiser")
    if not checkpoint.history["step"] or checkpoint.history["step"][-1] != checkpoint.steps_done:
        raise InputError("its training record is incomplete, so it cannot be resumed")


def _pretrain(cfg: TaskConfig, problem, params, scale, command, u_max, key):
    """Imitation of the batch optimiser's optima (:mod:`rhnc.training.teacher`) for ``train.pretrain_steps``:
    ``train.teacher_states`` states of the sampler, warm-started from the reference law's rollout."""
    import jax

    from .training.teacher import batch_optimum, pretrain

    tc = cfg.train
    x0 = np.asarray(problem.sample_x0(jax.random.fold_in(key, 11), tc.teacher_states), dtype=float)
    us0 = problem.reference_rollout(x0)[1]
    opt = batch_optimum(problem, x0, us0, iterations=tc.teacher_iterations, dtype=tc.dtype)
    params, _ = pretrain(
        command,
        params,
        scale,
        opt.xs,
        opt.us,
        u_max,
        steps=tc.pretrain_steps,
        batch=min(tc.batch, tc.teacher_states),
        learning_rate=tc.pretrain_learning_rate,
        key=jax.random.fold_in(key, 12),
    )
    return params


def train(
    cfg: TaskConfig,
    *,
    problem: Problem | None = None,
    progress: Progress | None = None,
    resume: Trained | None = None,
    checkpoint: Callable[[Trained], None] | None = None,
) -> Trained:
    """Train the stage networks of a task.

    Parameters
    ----------
    cfg
        The task; ``cfg.train`` sets steps, batch, optimiser, seed and validation, ``cfg.policy`` the networks.
    problem
        The problem to train on (any :class:`rhnc.interfaces.Problem`); default the one ``cfg`` describes
        (:func:`rhnc.problem.problem_for`).
    progress
        Called after every chunk of ``cfg.train.eval_every`` steps.
    resume
        A checkpoint (a :class:`Trained` with its optimiser state) to continue
        from; it must come from the same task, seed and optimiser (:func:`check_resume`).
    checkpoint
        Called with the current :class:`Trained` after every chunk (to save it).

    Returns
    -------
    Trained
    """
    import jax
    import jax.numpy as jnp
    import optax

    from .arms import pin_workspace

    cfg = pin_workspace(cfg)  # a URDF arm's target ball, computed once, is kept in the controller file
    tc = cfg.train
    if tc.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    split = batch_splitter(tc.devices, {"batch": tc.batch, "validation": tc.validation})
    if problem is None:
        problem = problem_for(cfg)
    T, n, m = problem.horizon, problem.n, problem.m
    u_max = np.broadcast_to(np.asarray(problem.u_max, dtype=float), (m,)).copy()
    key = jax.random.PRNGKey(tc.seed)
    k_init, k_sample, k_val, k_scale = jax.random.split(key, 4)
    x_val = problem.sample_x0(k_val, tc.validation).astype(tc.dtype)
    scale = input_scale(
        input_map(
            np.asarray(problem.scaling_states(np.asarray(problem.sample_x0(k_scale, 4096), dtype=float))),
            problem.input_angles,
        )
    )
    ref = problem.reference_rollout(np.asarray(x_val, dtype=float))
    reference = None if ref is None else float(np.mean(problem.rollout_cost(*ref)))
    scale_j = jnp.asarray(scale, tc.dtype)

    from .policy_residual import residual_output, zero_last_layer

    residual = residual_output(cfg, problem)
    output = None if residual is None else residual.jax()
    rollout = make_rollout(problem, tc.dtype, output)
    batched = jax.vmap(rollout, (None, None, 0))
    gauss_newton = tc.optimizer == "gauss_newton"
    if gauss_newton:
        from .gauss_newton import GaussNewton

        if problem.rollout_residuals(np.zeros((T + 1, n)), np.zeros((T, m))) is None:
            raise InputError(
                "train.optimizer: 'gauss_newton' needs a sum-of-squares cost (this problem offers no residuals)"
            )

        opt = GaussNewton(
            _batch_residuals(problem, rollout, scale_j, split), cg_iterations=tc.cg_iterations, damping=tc.lm_damping
        )
        k_probe = jax.random.fold_in(key, 7)
    else:
        opt = make_optimizer(tc, tc.steps)

    def mean_cost(params, x0s):
        return jnp.mean(batched(params, scale_j, split(x0s))[2])

    def loss(params, x0s):
        """The objective and the batch's mean cost (what the history records, whatever the objective)."""
        costs = batched(params, scale_j, split(x0s))[2]
        mean = jnp.mean(costs)
        return (jnp.mean(jnp.log(costs + tc.loss_eps)) if tc.loss == "log" else mean), mean

    if resume is None:
        params = init_params(k_init, T, scale.shape[-1], m, cfg.policy.hidden, tc.dtype)
        if residual is not None:  # the untrained residual is the law
            params = zero_last_layer(params)
        pretrain_s = 0.0
        if tc.pretrain_steps > 0:
            tic = time.perf_counter()
            params = _pretrain(cfg, problem, params, scale_j, make_command(problem, tc.dtype, output), u_max, key)
            pretrain_s = time.perf_counter() - tic
        opt_state = opt.init(params)
        start, history, elapsed0 = 0, empty_history(), pretrain_s
    else:
        check_resume(resume, cfg)
        params = {k: jnp.asarray(resume.params[k], tc.dtype) for k in param_names(len(cfg.policy.layers))}
        template = opt.init(params)
        shapes = [np.shape(t) for t in jax.tree_util.tree_leaves(template)]
        if [np.shape(v) for v in resume.opt_state] != shapes:
            raise InputError("the checkpoint's optimiser state does not fit this task's optimiser; train anew")
        treedef = jax.tree_util.tree_structure(template)
        leaves = [
            jnp.asarray(v, jnp.asarray(t).dtype) for v, t in zip(resume.opt_state, jax.tree_util.tree_leaves(template))
        ]
        opt_state = jax.tree_util.tree_unflatten(treedef, leaves)
        start, history, elapsed0 = (
            resume.steps_done,
            {k: list(v) for k, v in resume.history.items()},
            resume.wall_time_s,
        )

    onpolicy = None
    n_on = int(round(tc.onpolicy_fraction * tc.batch))
    if n_on > 0:
        from .training.onpolicy import OnPolicySampler

        onpolicy = OnPolicySampler(cfg, problem, make_command(problem, tc.dtype, output), seed=tc.seed, dtype=tc.dtype)
    k_pool = jax.random.fold_in(key, 13)

    def one_step(k, carry, pool):
        params, opt_state, acc = carry
        x0s = problem.sample_x0(jax.random.fold_in(k_sample, k), tc.batch).astype(tc.dtype)
        if n_on > 0:  # a share of the batch from the current policy's closed-loop states
            idx = jax.random.randint(jax.random.fold_in(k_pool, k), (n_on,), 0, pool.shape[0])
            x0s = x0s.at[:n_on].set(pool[idx].astype(tc.dtype))
        if gauss_newton:
            params, opt_state, value = opt.update(params, opt_state, x0s, jax.random.fold_in(k_probe, k))
            return params, opt_state, acc + value.astype(acc.dtype)
        (_, value), grads = jax.value_and_grad(loss, has_aux=True)(params, x0s)
        updates, opt_state = opt.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, acc + value.astype(acc.dtype)

    @jax.jit
    def run(params, opt_state, first, count, pool):
        params, opt_state, acc = jax.lax.fori_loop(
            first, first + count, lambda k, c: one_step(k, c, pool), (params, opt_state, jnp.zeros((), tc.dtype))
        )
        return params, opt_state, acc / count

    val_loss = jax.jit(mean_cost)
    t0 = time.perf_counter()
    step, trained = start, None
    pool, collected = jnp.zeros((1, n), tc.dtype), None
    while step < tc.steps or trained is None:
        count = min(tc.eval_every, tc.steps - step)
        if onpolicy is not None and (collected is None or step - collected >= tc.onpolicy_every):
            pool, collected = onpolicy.collect(params, scale_j), step
        if count > 0:
            params, opt_state, train_cost = run(params, opt_state, step, count, pool)
            step += count
            train_cost = float(train_cost)
        else:
            train_cost = float(val_loss(params, x_val))
        val_cost = float(val_loss(params, x_val))
        if not np.isfinite(val_cost):
            raise TrainingError(
                f"training diverged at step {step} (validation cost {val_cost}); lower train.learning_rate"
            )
        elapsed = elapsed0 + time.perf_counter() - t0
        for name, v in zip(("step", "train_cost", "val_cost", "time_s"), (step, train_cost, val_cost, elapsed)):
            history[name].append(v)
        trained = Trained(
            config=cfg,
            params={k: np.asarray(v) for k, v in params.items()},
            scale=scale,
            u_max=u_max,
            history={k: list(v) for k, v in history.items()},
            steps_done=step,
            wall_time_s=elapsed,
            reference_cost=reference,
            opt_state=[np.asarray(v) for v in jax.tree_util.tree_leaves(opt_state)],
        )
        if progress is not None:
            progress(step, tc.steps, train_cost, val_cost)
        if checkpoint is not None:
            checkpoint(trained)
    return trained
