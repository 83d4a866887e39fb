"""Training by the Extended Ritz Method: minimise the expected finite-horizon cost, eq. (8).

Each step draws fresh initial states, rolls the ``T`` stage networks forward
in closed loop (``lax.scan``, batched by ``vmap``: the forward phase),
differentiates the mean cost (autodiff: the backward phase of eqs. (12)-(13),
see :mod:`rhnc.adjoint` for the explicit recursion) and updates. Steps run in
compiled chunks (``lax.fori_loop``; one compilation for the whole run), each
followed by the cost on a fixed validation set, a progress callback and an
optional checkpoint. Results are reproducible from the seed: step ``k`` draws
its states from ``fold_in(key, k)``, so a resumed run repeats an uninterrupted one.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .baselines.lq import lq_from_problem
from .config import TaskConfig, TrainSection
from .costs import control_cost, quadratic_form
from .errors import InputError, TrainingError
from .policy import PARAM_NAMES, init_params, input_scale, mlp, rollout_numpy
from .problem import Problem, build_problem
from .sharding import batch_splitter

__all__ = ["Trained", "make_rollout", "make_optimizer", "train", "evaluate", "clipped_riccati_cost"]

Progress = Callable[[int, int, float, float], None]  # (step, total, train cost, validation cost)


@dataclass(frozen=True, eq=False)
class Trained:
    """A trained controller and its record.

    Attributes
    ----------
    config
        The task it was trained for.
    params, scale
        Stacked stage parameters (NumPy) and input scaling ``(T, n)``.
    history
        ``step``, ``train_cost``, ``val_cost``, ``time_s`` lists, one entry per validation.
    reference_cost
        Mean cost of the Riccati law on the validation set: the exact optimum
        when ``c`` is quadratic and the bound does not bind, else the cost of
        the linear-quadratic approximation's law (saturated at the bound).
    opt_state
        Optimiser state leaves, kept so training can resume.
    """

    config: TaskConfig
    params: dict
    scale: np.ndarray
    history: dict
    steps_done: int
    wall_time_s: float
    reference_cost: float
    opt_state: list = field(default_factory=list)

    @property
    def val_cost(self) -> float:
        return float(self.history["val_cost"][-1])


def make_rollout(problem: Problem, dtype: str = "float32"):
    """``rollout(params, scale, x0) -> (xs (T, n) = x_1..x_T, us (T, m), cost)`` for one ``x0`` (JAX)."""
    import jax
    import jax.numpy as jnp

    At, Bt = jnp.asarray(problem.A.T, dtype), jnp.asarray(problem.B.T, dtype)
    W = jnp.asarray(problem.state_weights(), dtype)
    U, kind, r, shape = problem.u_max, problem.energy, problem.r, problem.shape

    def rollout(params, scale, x0):
        def step(x, inp):
            p, s, w = inp
            u = mlp(p["W1"], p["b1"], p["W2"], p["b2"], s, x, U)
            x1 = x @ At - u @ Bt
            return x1, (x1, u, control_cost(u, kind, r, shape, U) + quadratic_form(x1, w))

        _, (xs, us, cs) = jax.lax.scan(step, x0, (params, scale, W))
        return xs, us, cs.sum()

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


def _batch_residuals(problem: Problem, rollout, scale):
    """Residuals of a batch ``(N, n)`` whose sum of squares is the mean cost (quadratic ``c`` only)."""
    import jax
    import jax.numpy as jnp

    sqrt_w, sqrt_r = jnp.sqrt(jnp.asarray(problem.state_weights(), scale.dtype)), float(np.sqrt(problem.r))

    def one(params, x0):
        xs, us, _ = rollout(params, scale, x0)
        return jnp.concatenate([sqrt_r * us.ravel(), (sqrt_w * xs).ravel()])

    def batch(params, x0s):
        return jax.vmap(one, (None, 0))(params, x0s).ravel() / np.sqrt(x0s.shape[0])

    return batch


def clipped_riccati_cost(problem: Problem, x0: np.ndarray) -> float:
    """Mean cost from ``x0`` ``(N, n)`` of the Riccati law with its commands clipped to the bound.

    The exact optimum when ``c`` is quadratic and the bound never binds; a
    reference otherwise.
    """
    lq = lq_from_problem(problem)
    xs, us = [x0], []
    for K in lq.K:
        us.append(np.clip(-xs[-1] @ K.T, -problem.u_max, problem.u_max))
        xs.append(problem.step(xs[-1], us[-1]))
    return float(np.mean(problem.rollout_cost(np.stack(us, 1), np.stack(xs, 1))))


def evaluate(problem: Problem, params: dict, scale: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """Finite-horizon cost of the stage networks from each ``x0`` ``(N, n)``, shape ``(N,)`` (float64 NumPy)."""
    xs, us = rollout_numpy(params, scale, x0, problem.step, problem.u_max)
    return problem.rollout_cost(us, xs)


def train(cfg: TaskConfig, *, progress: Progress | None = None, resume: "Trained | None" = None,
          checkpoint: Callable[["Trained"], None] | None = None) -> Trained:
    """Train the stage networks of a task.

    Parameters
    ----------
    cfg
        The task; ``cfg.train`` sets steps, batch, optimiser, seed and validation.
    progress
        Called after every chunk of ``cfg.train.eval_every`` steps.
    resume
        A checkpoint (a :class:`Trained` with its optimiser state) to continue
        from; it must come from the same task and seed.
    checkpoint
        Called with the current :class:`Trained` after every chunk (to save it).

    Returns
    -------
    Trained
    """
    import jax
    import jax.numpy as jnp
    import optax

    tc = cfg.train
    if tc.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    split = batch_splitter(tc.devices, {"batch": tc.batch, "validation": tc.validation})
    problem = build_problem(cfg)
    key = jax.random.PRNGKey(tc.seed)
    k_init, k_sample, k_val, k_scale = jax.random.split(key, 4)
    x_val = problem.sample_x0(k_val, tc.validation).astype(tc.dtype)
    scale = input_scale(lq_from_problem(problem).rollout(np.asarray(problem.sample_x0(k_scale, 4096), dtype=float))[0])
    reference = clipped_riccati_cost(problem, np.asarray(x_val, dtype=float))
    scale_j = jnp.asarray(scale, tc.dtype)

    rollout = make_rollout(problem, tc.dtype)
    batched = jax.vmap(rollout, (None, None, 0))
    gauss_newton = tc.optimizer == "gauss_newton"
    if gauss_newton:
        from .gauss_newton import GaussNewton

        opt = GaussNewton(_batch_residuals(problem, rollout, scale_j), cg_iterations=tc.cg_iterations,
                          damping=tc.lm_damping)
        k_probe = jax.random.fold_in(key, 7)
    else:
        opt = make_optimizer(tc, tc.steps)

    def loss(params, x0s):
        return jnp.mean(batched(params, scale_j, split(x0s))[2])

    if resume is None:
        params = init_params(k_init, problem.horizon, problem.n, problem.m, cfg.policy.hidden, tc.dtype)
        opt_state = opt.init(params)
        start, history, elapsed0 = 0, {"step": [], "train_cost": [], "val_cost": [], "time_s": []}, 0.0
    else:
        params = {k: jnp.asarray(resume.params[k], tc.dtype) for k in PARAM_NAMES}
        template = opt.init(params)
        shapes = [np.shape(t) for t in jax.tree_util.tree_leaves(template)]
        if [np.shape(v) for v in resume.opt_state] != shapes:
            raise InputError("the checkpoint's optimiser state does not fit this task's optimiser; train anew")
        treedef = jax.tree_util.tree_structure(template)
        leaves = [jnp.asarray(v, jnp.asarray(t).dtype) for v, t in zip(resume.opt_state, jax.tree_util.tree_leaves(template))]
        opt_state = jax.tree_util.tree_unflatten(treedef, leaves)
        start, history, elapsed0 = resume.steps_done, {k: list(v) for k, v in resume.history.items()}, resume.wall_time_s

    def one_step(k, carry):
        params, opt_state, acc = carry
        x0s = problem.sample_x0(jax.random.fold_in(k_sample, k), tc.batch).astype(tc.dtype)
        if gauss_newton:
            params, opt_state, value = opt.update(params, opt_state, x0s, jax.random.fold_in(k_probe, k))
            return params, opt_state, acc + value
        value, grads = jax.value_and_grad(loss)(params, x0s)
        updates, opt_state = opt.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, acc + value

    @jax.jit
    def run(params, opt_state, first, count):
        params, opt_state, acc = jax.lax.fori_loop(first, first + count, one_step, (params, opt_state, jnp.zeros((), tc.dtype)))
        return params, opt_state, acc / count

    val_loss = jax.jit(loss)
    t0 = time.perf_counter()
    step, trained = start, None
    while step < tc.steps or trained is None:
        count = min(tc.eval_every, tc.steps - step)
        if count > 0:
            params, opt_state, train_cost = run(params, opt_state, step, count)
            step += count
            train_cost = float(train_cost)
        else:
            train_cost = float(val_loss(params, x_val))
        val_cost = float(val_loss(params, x_val))
        if not np.isfinite(val_cost):
            raise TrainingError(f"training diverged at step {step} (validation cost {val_cost}); lower train.learning_rate")
        elapsed = elapsed0 + time.perf_counter() - t0
        for name, v in zip(("step", "train_cost", "val_cost", "time_s"), (step, train_cost, val_cost, elapsed)):
            history[name].append(v)
        trained = Trained(
            config=cfg, params={k: np.asarray(v) for k, v in params.items()}, scale=scale,
            history={k: list(v) for k, v in history.items()},
            steps_done=step, wall_time_s=elapsed, reference_cost=reference,
            opt_state=[np.asarray(v) for v in jax.tree_util.tree_leaves(opt_state)],
        )
        if progress is not None:
            progress(step, tc.steps, train_cost, val_cost)
        if checkpoint is not None:
            checkpoint(trained)
    return trained
