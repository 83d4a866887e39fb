"""Training by the Extended Ritz Method: minimise the expected finite-horizon cost, eq. (8).

Each step draws fresh initial states, rolls the ``T`` stage networks forward in closed loop
(:func:`rhnc.problems.rollout.scan_rollout`, batched by ``vmap``: the forward phase), differentiates the mean cost
(autodiff: the backward phase of eqs. (12)-(13), see :mod:`rhnc.training.adjoint` for the explicit recursion) and
updates. Steps run in compiled chunks (``lax.fori_loop``; one compilation for the whole run), each followed by the
cost on a fixed validation set, a progress callback and an optional checkpoint. Results are reproducible from the
seed: step ``k`` draws its states from ``fold_in(key, k)``, so a resumed run repeats an uninterrupted one. The
networks returned are the last, or with ``train.select = "closed_loop"`` the candidate whose closed loop costs
least on held-out motions (:mod:`rhnc.training.select`).

``train.finetune_steps = N > 0`` adds a second phase (:func:`_phases`): after the ``train.steps`` steps (with the
teacher and the imitation term if set), ``N`` more steps on the ERIM objective plus
``train.finetune_closed_loop_weight`` times the closed-loop objective, imitation off, from a fresh Adam at
``train.finetune_learning_rate`` decaying over the ``N`` steps; ``train.select`` chooses among the phase's
candidates (its start among them). A list of steps (and of step sizes) makes phases one after another, each from
the networks the one before returned; phases of one structure (length and objective, any Adam step size) share
one compiled step, on-policy sampler and selection bank (:func:`_machinery`). On the iCub the whole-loop gradient
of that objective explodes from the law, but from networks already near it, and truncated
(``train.closed_loop_truncate``), it converges.
``train.tail_steps = N > 0`` ends the run with a tail phase: ``N`` steps of the ERIM objective alone (no
closed-loop term, no imitation) on stages ``1..T-1``, stage 0 put back after every step, from a fresh Adam at
``train.tail_learning_rate``; the last networks are returned. Only stage 0 acts on line, so the closed loop is
bit for bit the one before the phase, while the later stages, which only the finite-horizon cost of the whole
chain sees, are trained for the states stage 0 leads to.

Training sees the problem only through :class:`rhnc.interfaces.Problem` (dynamics, cost, sampler, bound, and the
optional reference law, scaling states and residuals), so any problem that has them trains the same way.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax

from rhnc.config import TaskConfig, TrainSection
from rhnc.errors import InputError, TrainingError
from rhnc.factory import pin_workspace
from rhnc.interfaces import Problem
from rhnc.policy.network import init_params, network, param_names
from rhnc.policy.record import Trained, empty_history
from rhnc.policy.residual import residual_output
from rhnc.problems.factory import problem_for
from rhnc.problems.rollout import scan_rollout
from rhnc.training import compile_cache
from rhnc.training._imitation import Imitation
from rhnc.training.draws import Draws, draws
from rhnc.training.gauss_newton import GaussNewton
from rhnc.training.onpolicy import OnPolicySampler, first_stage, onpolicy_count, onpolicy_pool
from rhnc.training.optimizers import make_optimizer, optimizer_for
from rhnc.training.residual import residual_jax, zero_last_layer
from rhnc.training.resume import check_resume, problem_reads
from rhnc.training.select import Selection, selection_bank
from rhnc.training.sharding import batch_splitter
from rhnc.training.teacher import teach, teacher_labels

__all__ = ["Trained", "make_command", "make_rollout", "make_optimizer", "check_resume", "problem_reads", "train"]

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
    law, :func:`rhnc.training.residual.residual_jax`); default the network's output itself."""
    command = make_command(problem, dtype, output)

    def policy(stage, x):
        return command(*stage, x)

    def rollout(params, scale, x0):
        xs, us = scan_rollout(problem.step, policy, (params, scale), x0)
        return xs, us, problem.rollout_cost(xs, us).astype(x0.dtype)

    return rollout


def _output(cfg: TaskConfig, problem: Problem):
    """The command map ``output(x, u_net) -> u`` of a residual policy (``policy.residual``; JAX), else ``None``."""
    residual = residual_output(cfg, problem, deployed=False)  # policy.deploy_gate is set after training
    return None if residual is None else residual_jax(residual)


def _fresh(cfg: TaskConfig, problem: Problem, data: Draws, command):
    """``(params, seconds, labels)``: the initial networks (output layer at zero for a residual, so that the
    untrained policy is the law), pre-trained on the teacher's optima ``labels`` when ``train.pretrain_steps > 0``
    (else ``labels`` is ``None``)."""
    tc, tic = cfg.train, time.perf_counter()
    params = init_params(data.k_init, problem.horizon, data.scale.shape[-1], problem.m, cfg.policy.hidden, tc.dtype)
    if cfg.policy.residual != "none":
        params = zero_last_layer(params)
    if tc.pretrain_steps == 0:
        return params, 0.0, None
    params, labels = teach(cfg, problem, params, jnp.asarray(data.scale, tc.dtype), command, data.key)
    return params, time.perf_counter() - tic, labels


def _start(cfg: TaskConfig, problem: Problem, opt, data: Draws, resume: Trained | None, command):
    """``(params, opt_state, first step, history, elapsed, labels)``: fresh (:func:`_fresh`), or a checkpoint's
    (the teacher's labels solved again for the imitation term, the on-policy ones not kept)."""
    tc = cfg.train
    if resume is None:
        params, elapsed, labels = _fresh(cfg, problem, data, command)
        return params, opt.init(params), 0, empty_history(), elapsed, labels
    use_labels = tc.imitation_weight > 0 and tc.pretrain_steps > 0
    labels = teacher_labels(cfg, problem, data.key) if use_labels else None
    params = {k: jnp.asarray(resume.params[k], tc.dtype) for k in param_names(len(cfg.policy.layers))}
    template, history = jax.tree_util.tree_leaves(opt.init(params)), {k: list(v) for k, v in resume.history.items()}
    if not resume.opt_state:  # the fine-tune phase's start (_phases): a fresh optimiser
        return params, opt.init(params), resume.steps_done, history, resume.wall_time_s, labels
    if [np.shape(v) for v in resume.opt_state] != [np.shape(t) for t in template]:
        raise InputError("the checkpoint's optimiser state does not fit this task's optimiser; train anew")
    leaves = [jnp.asarray(v, jnp.asarray(t).dtype) for v, t in zip(resume.opt_state, template)]
    opt_state = jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(opt.init(params)), leaves)
    return params, opt_state, resume.steps_done, history, resume.wall_time_s, labels


def _compiled(
    problem: Problem, tc: TrainSection, opt, data: Draws, rollout, scale_j, split, imitation, sampler, frozen=False
):
    """``run(params, opt_state, first, count, pool, labels) -> (params, opt_state, mean cost)`` (one compiled
    chunk of steps; ``pool`` the on-policy states a share ``train.onpolicy_fraction`` of each batch is drawn
    from, unused at 0; ``labels`` the imitation term's ``(X, Y, count)``, unused without ``imitation``, an
    :class:`rhnc.training._imitation.Imitation`) and ``val_cost(params, x0s)``. With ``train.closed_loop_weight``
    the objective adds that weight times the mean log closed-loop cost of the on-policy ``sampler``'s motions
    (:meth:`OnPolicySampler.closed_loop_costs`, differentiated through the whole closed loop). ``frozen``: every
    step puts stage 0's parameters back (bit for bit, whatever the optimiser)."""
    batched = jax.vmap(rollout, (None, None, 0))
    n_on, k_pool = onpolicy_count(tc), jax.random.fold_in(data.key, 13)

    def mean_cost(params, x0s):
        return jnp.mean(batched(params, scale_j, split(x0s))[2])

    def loss(params, x0s, k, labels):
        """The objective and the batch's mean cost (what the history records, whatever the objective)."""
        costs = batched(params, scale_j, split(x0s))[2]
        mean = jnp.mean(costs)
        objective = jnp.mean(jnp.log(costs + tc.loss_eps)) if tc.loss == "log" else mean
        if imitation is not None:  # the decaying imitation term on a batch of labelled trajectories
            X, Y, count = labels
            idx = jax.random.randint(jax.random.fold_in(data.key, 1_000_003 + k), (tc.batch,), 0, count)
            fit = imitation.loss(params, scale_j, jnp.swapaxes(X[idx], 0, 1), jnp.swapaxes(Y[idx], 0, 1))
            objective = objective + imitation.weight(k).astype(objective.dtype) * fit
        if tc.closed_loop_weight > 0:  # the closed loops' own cost, each motion (or window) by its own scale
            window = tc.closed_loop_window
            loop_costs = sampler.window_costs(*first_stage(params, scale_j), window)
            logs = jnp.log(loop_costs) if window == 0 else jnp.log(loop_costs + tc.loss_eps)
            objective = objective + tc.closed_loop_weight * jnp.mean(logs).astype(objective.dtype)
        return objective, mean

    def one_step(k, carry, pool, labels):
        params, opt_state, acc = carry
        x0s = problem.sample_x0(jax.random.fold_in(data.k_sample, k), tc.batch).astype(tc.dtype)
        if n_on > 0:  # a share of the batch from the current policy's closed-loop states
            idx = jax.random.randint(jax.random.fold_in(k_pool, k), (n_on,), 0, pool.shape[0])
            x0s = x0s.at[:n_on].set(pool[idx].astype(tc.dtype))
        if isinstance(opt, GaussNewton):
            new, opt_state, value = opt.update(params, opt_state, x0s, jax.random.fold_in(data.k_probe, k))
        else:
            (_, value), grads = jax.value_and_grad(loss, has_aux=True)(params, x0s, k, labels)
            updates, opt_state = opt.update(grads, opt_state, params)
            new = optax.apply_updates(params, updates)
        if frozen:
            new = jax.tree_util.tree_map(lambda a, b: a.at[0].set(b[0]), new, params)
        return new, opt_state, acc + value.astype(acc.dtype)

    @jax.jit
    def run(params, opt_state, first, count, pool, labels):
        params, opt_state, acc = jax.lax.fori_loop(
            first,
            first + count,
            lambda k, c: one_step(k, c, pool, labels),
            (params, opt_state, jnp.zeros((), tc.dtype)),
        )
        return params, opt_state, acc / count

    return run, jax.jit(mean_cost)


def _structure(tc: TrainSection, horizon: int, frozen: bool):
    """What a phase's compiled step depends on beyond the run: its section but the steps and, for Adam, the
    step size (a value of the optimiser's state there, :func:`make_optimizer`), its decay horizon, ``frozen``."""
    lr = 0.0 if tc.optimizer == "adam" else tc.learning_rate
    return dataclasses.replace(tc, steps=0, learning_rate=lr), horizon, frozen


def _machinery(
    cfg: TaskConfig, problem: Problem, opt, data: Draws, rollout, command, scale_j, split, imitation, frozen
):
    """``(sampler, run, val_loss, bank)``: a phase's on-policy sampler (``None`` without on-policy states or the
    closed-loop objective), its compiled chunk and validation (:func:`_compiled`) and, with
    ``train.select = "closed_loop"``, the selection's held-out bank (else ``None``). Built once per structure
    (:func:`_structure`): a phase of the same structure reuses them, the programs neither traced nor compiled
    again and the banks not drawn again (the same arithmetic: the same networks)."""
    tc = cfg.train
    use_sampler = onpolicy_count(tc) or tc.closed_loop_weight > 0
    sampler = (
        OnPolicySampler(cfg, problem, command, seed=tc.seed, dtype=tc.dtype, truncate=tc.closed_loop_truncate)
        if use_sampler
        else None
    )
    run, val_loss = _compiled(problem, tc, opt, data, rollout, scale_j, split, imitation, sampler, frozen)
    bank = selection_bank(cfg, problem, command) if tc.select == "closed_loop" else None
    return sampler, run, val_loss, bank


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
        A URDF arm's workspace ball is computed once and written into the returned record's config
        (:func:`rhnc.factory.pin_workspace`), so the controller file keeps the ball it was trained in.
    problem
        The problem to train on (any :class:`rhnc.interfaces.Problem`); default the one ``cfg`` describes
        (:func:`rhnc.problems.factory.problem_for`).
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

    Notes
    -----
    ``train.dtype = "float64"`` trains with JAX's 64-bit mode on for the call only (``jax.enable_x64``).
    JAX's persistent compilation cache is turned on (:mod:`rhnc.training.compile_cache`: ``~/.cache/rhnc/jax``;
    ``RHNC_JAX_CACHE=off`` leaves it off), so a phase or a run compiled before loads its programs.
    """
    compile_cache.enable()
    cfg = pin_workspace(cfg)
    if resume is not None:
        check_resume(resume, cfg)  # before any sampling or compiling: a wrong checkpoint is refused at once
    x64 = jax.enable_x64(True) if cfg.train.dtype == "float64" else contextlib.nullcontext()
    with x64:
        return _phases(cfg, problem_for(cfg) if problem is None else problem, progress, resume, checkpoint)


def _phases(cfg: TaskConfig, problem: Problem, progress, resume, checkpoint) -> Trained:
    """The run, and with ``train.finetune_steps`` its fine-tune phases, then with ``train.tail_steps`` the tail
    phase (module docstring), one after another, numbered on from ``train.steps``: each starts from the networks
    the one before returned, with a fresh Adam; a checkpoint inside a phase resumes there (the on-policy states
    collected anew, as in any resumed run)."""
    tc = cfg.train
    phases = tc.finetune_phases
    if not phases and tc.tail_steps == 0:
        return _train(cfg, problem, progress, resume, checkpoint, tc.steps)
    keep = None if checkpoint is None else (lambda t: checkpoint(dataclasses.replace(t, config=cfg)))
    total = tc.steps + sum(n for n, _ in phases) + tc.tail_steps  # what progress reports: the whole run's steps
    report = None if progress is None else (lambda step, _, c, v: progress(step, total, c, v))
    data = draws(problem, tc)  # the phases change none of what it draws: drawn once (the law's rollouts take seconds)
    shared: dict = {}  # phases of one structure share their compiled programs and banks (_train)
    if resume is None or resume.steps_done < tc.steps:
        first = dataclasses.replace(cfg, train=dataclasses.replace(tc, select="last")) if phases else cfg
        resume = _train(first, problem, report, resume, keep, tc.steps, data=data, shared=shared)
    start = tc.steps
    # the tail phase: ERIM alone on the later stages, stage 0 frozen, so closed-loop selection could not tell its
    # candidates apart (the last networks are returned)
    tail = (tc.tail_steps, tc.tail_learning_rate, 0.0, "last", True)
    for n, lr, weight, select, frozen in (
        *((n, lr, tc.finetune_closed_loop_weight, tc.select, False) for n, lr in phases),
        tail,
    ):
        if n == 0 or resume.steps_done >= start + n:  # no tail phase, or a checkpoint past this phase
            start += n
            continue
        if resume.steps_done == start:  # the phase's start: the optimiser state before it is not the phase's
            resume = dataclasses.replace(resume, opt_state=[])
        phase = dataclasses.replace(
            tc,
            steps=start + n,
            learning_rate=lr,
            closed_loop_weight=weight,
            pretrain_steps=0,
            imitation_weight=0.0,
            onpolicy_labels=0,
            select=select,
        )
        resume = _train(dataclasses.replace(cfg, train=phase), problem, report, resume, keep, n, frozen, data, shared)
        start += n
    return dataclasses.replace(resume, config=cfg)


def _train(
    cfg: TaskConfig,
    problem: Problem,
    progress,
    resume,
    checkpoint,
    horizon: int,
    frozen: bool = False,
    data: Draws | None = None,
    shared: dict | None = None,
) -> Trained:
    """One phase: steps from ``resume``'s (or 0) to ``train.steps``, the optimiser's step decaying over
    ``horizon`` steps; ``frozen``: stage 0's parameters kept as they are (the tail phase); ``data``: the run's
    :func:`rhnc.training.draws.draws` if drawn before (the same for every phase of a run); ``shared``: the run's
    earlier phases' compiled step, validation and banks by their structure (:func:`_machinery`), added to and
    reused."""
    tc = cfg.train
    split = batch_splitter(tc.devices, {"batch": tc.batch, "validation": tc.validation})
    data = draws(problem, tc) if data is None else data
    u_max = np.broadcast_to(np.asarray(problem.u_max, dtype=float), (problem.m,)).copy()
    scale_j = jnp.asarray(data.scale, tc.dtype)
    output = _output(cfg, problem)
    rollout, command = make_rollout(problem, tc.dtype, output), make_command(problem, tc.dtype, output)
    opt = optimizer_for(problem, tc, rollout, scale_j, split, horizon)
    params, opt_state, step, history, elapsed0, labels = _start(cfg, problem, opt, data, resume, command)
    imitation = None
    if tc.imitation_weight > 0:
        collections = -(-(tc.steps - step) // tc.onpolicy_every) if onpolicy_count(tc) else 0
        imitation = Imitation(cfg, problem, rollout, command, params, labels, collections)
    built = {} if shared is None or imitation is not None else shared  # imitation's schedule is the phase's own
    key = _structure(tc, horizon, frozen)
    if key not in built:
        built[key] = _machinery(cfg, problem, opt, data, rollout, command, scale_j, split, imitation, frozen)
    sampler, run, val_loss, bank = built[key]
    select = Selection(cfg, step, params, scale_j, bank) if bank is not None else None
    t0, trained, pool, fits = time.perf_counter(), None, None, jnp.zeros(1, tc.dtype)
    while step < tc.steps or trained is None:
        count = min(tc.eval_every, tc.steps - step)
        pool = onpolicy_pool(sampler, tc.onpolicy_every, step, params, scale_j, pool)
        if imitation is not None:
            if sampler is not None and pool[1] == step and count > 0:  # DAgger: label the states just collected
                imitation.label(pool[0], params, scale_j, jax.random.fold_in(data.key, 2_000_003 + step))
            fits = imitation.arrays()
        if count > 0:
            params, opt_state, train_cost = run(params, opt_state, step, count, pool[0], fits)
            step += count
            train_cost = float(train_cost)
            if select is not None:
                select.offer(step, params, scale_j, final=step >= tc.steps)
        else:
            train_cost = float(val_loss(params, data.x_val))
        val_cost = float(val_loss(params, data.x_val))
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
            scale=data.scale,
            u_max=u_max,
            history={k: list(v) for k, v in history.items()},
            steps_done=step,
            wall_time_s=elapsed,
            reference_cost=data.reference,
            opt_state=[np.asarray(v) for v in jax.tree_util.tree_leaves(opt_state)],
        )
        if progress is not None:
            progress(step, tc.steps, train_cost, val_cost)
        if checkpoint is not None:
            checkpoint(trained)
    return trained if select is None else select.chosen(trained)
