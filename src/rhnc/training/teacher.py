"""Exact per-state optima of the joint-space problem in batch: projected Levenberg-Marquardt on the open-loop
command sequence (JAX, ``vmap`` over thousands of states), and imitation pre-training on them.

For one initial state ``x0`` the finite-horizon problem of :class:`rhnc.problems.joint.JointProblem` is

    min_{u_0..u_{T-1}}  J(x0, u) = sum_i r_i(u)^2     s.t.  |u_tj| <= U_j

(the open-loop sequence ``u`` ``(T, nq)``, states by the model). Its structure makes the Gauss-Newton matrix
cheap: the joints are *linear* in the commands (velocity servos with a lag: ``q_{t+1} = z_{t+1}(x0) + sum_s
c_{t-s} u_s``, one scalar impulse response ``C (T, T)`` for every joint, :func:`impulse_response`), the
Cartesian error is ``e_{t+1} = e_0 + (t+1) dt w - f(q_{t+1}) + f(q_0)``, so with ``F_t = df/dq (q_{t+1})``::

    J^T J = sum_t S_t^T M_t S_t + diag(r / U^2),     S_t = C[t, :] (x) I_nq
    M_t   = q_e F_t^T F_t  (+ terminal_e F_T^T F_T at t = T-1)  + q_post I  + q_lim A^T diag(active_t / d^2) A

assembled as ``H[s, s'] = sum_t C[t, s] C[t, s'] M_t`` (7x7 blocks) without forming the residual Jacobian;
the gradient is ``jax.grad`` of the cost. The bound is kept by projection (Bertsekas' projected Newton): the
commands at a bound whose gradient pushes outwards are held, the step solves the damped system on the
others, and the result is clipped; a step is kept only if it lowers the cost, the damping ``lambda`` (a
multiple of the diagonal, Marquardt's scaling) shrinking after a kept step and growing after a refused one.
Every state runs the same number of iterations (one compiled loop); a state whose steps are all refused
keeps its start, so the result is never worse than the start (the networks' or the law's own rollout:
warm-starting there keeps a redundant arm's optimum on the branch the policy is on).

:func:`pretrain` fits the stage networks to the optimal commands along the optimal trajectories (stage ``t``
learns ``u*_t`` at ``x*_t``, which by the principle of optimality is the ``T - t`` stage optimum there), the
imitation that :func:`rhnc.training.trainer.train` runs for ``train.pretrain_steps`` before the ERIM objective.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
import optax

from rhnc.config import TaskConfig

__all__ = [
    "impulse_response",
    "BatchOptimum",
    "batch_optimum",
    "make_batch_optimizer",
    "imitation_loss",
    "pretrain",
    "teacher_labels",
    "teach",
]


def impulse_response(problem) -> np.ndarray:
    """``C (T, T)``: ``dq_{t+1, j} / du_{s, j}`` of the model (the same for every joint ``j``; zero for ``s > t``).

    Taken from :meth:`JointProblem.step` itself (unit impulses from rest), and checked to be linear and
    decoupled across joints (raises ``ValueError`` otherwise: the teacher's Hessian relies on it).
    """
    T, nq = problem.horizon, problem.nq
    rng = np.random.default_rng(0)
    q0 = np.asarray(problem.arm.q_home, float)
    x0 = problem.state(q0, np.zeros(nq), np.zeros(problem.nc), np.zeros(problem.nc))

    def qtraj(us):
        x, out = x0, []
        for t in range(T):
            x = problem.step(x, us[t])
            out.append(problem.split(x)[0])
        return np.stack(out)  # (T, nq)

    base = qtraj(np.zeros((T, nq)))
    C = np.zeros((T, T))
    for s in range(T):
        us = np.zeros((T, nq))
        us[s, 0] = 1.0
        C[:, s] = qtraj(us)[:, 0] - base[:, 0]
    us = rng.normal(size=(T, nq))
    if not np.allclose(qtraj(us) - base, C @ us, atol=1e-9):
        raise ValueError("teacher: the model's joints are not linear and decoupled in the commands")
    return C


@dataclass(frozen=True)
class BatchOptimum:
    """Result of :func:`batch_optimum`: commands ``us (N, T, nq)``, states ``xs (N, T+1, n)``, costs ``cost (N,)``,
    the start's costs ``start_cost (N,)``, the last damping ``damping (N,)`` and the wall time [s]."""

    us: np.ndarray
    xs: np.ndarray
    cost: np.ndarray
    start_cost: np.ndarray
    damping: np.ndarray
    wall_time_s: float


def make_batch_optimizer(problem, iterations: int = 30, damping0: float = 1e-3):
    """``solve(x0s (N, n), us0 (N, T, nq)) -> (us, xs, cost, start_cost, damping)`` (JAX, jitted, batched)."""

    T, nq = problem.horizon, problem.nq
    C = impulse_response(problem)
    A, b, d = problem.A_lim, problem.b_lim, problem.d_lim
    U0 = np.asarray(problem.u_max, float)
    jac = jax.vmap(jax.jacfwd(problem.arm.position))

    def one(x0, u0):
        dt_ = x0.dtype
        U = jnp.asarray(U0, dt_)
        Cj, Aj = jnp.asarray(C, dt_), jnp.asarray(A, dt_)
        lo_b, inv_d2 = jnp.asarray(b - d, dt_), jnp.asarray(1.0 / d**2, dt_)
        eye = jnp.eye(nq, dtype=dt_)
        rdiag = jnp.tile(problem.r / U**2, T)

        def traj(u):
            def body(x, ut):
                x1 = problem.step(x, ut).astype(dt_)
                return x1, x1

            _, xs = jax.lax.scan(body, x0, u)
            return jnp.concatenate([x0[None], xs], 0)

        def cost(u):
            return problem.rollout_cost(traj(u), u)

        def hessian(u):
            xs = traj(u)
            q1 = xs[1:, :nq]
            F = jac(q1)  # (T, nc, nq)
            M = problem.q_e * jnp.einsum("tci,tcj->tij", F, F)
            M = M.at[-1].add(problem.terminal_e * F[-1].T @ F[-1])
            if problem.redundant:
                M = M + problem.q_post * eye[None]
            active = (q1 @ Aj.T - lo_b[None] > 0).astype(dt_) * inv_d2[None]  # (T, k)
            M = M + problem.q_lim * jnp.einsum("ki,tk,kj->tij", Aj, active, Aj)
            H = jnp.einsum("ts,tu,tij->siuj", Cj, Cj, M).reshape(T * nq, T * nq)
            return H + jnp.diag(rdiag)

        value_grad = jax.value_and_grad(cost)

        def iterate(_, carry):
            u, j, lam = carry
            _, g = value_grad(u)
            g = g.reshape(-1)
            H = hessian(u)
            uf = u.reshape(-1)
            Uf = jnp.tile(U, T)
            held = ((uf >= Uf * (1 - 1e-7)) & (g < 0)) | ((uf <= -Uf * (1 - 1e-7)) & (g > 0))
            free = 1.0 - held.astype(dt_)
            Hd = jnp.diag(H)
            Hf = H * free[:, None] * free[None, :] + jnp.diag(1.0 - free) + jnp.diag(free * lam * (Hd + 1e-9))
            step = -jnp.linalg.solve(Hf, 0.5 * g * free)
            u_new = jnp.clip(uf + step, -Uf, Uf).reshape(T, nq).astype(dt_)
            j_new = cost(u_new).astype(dt_)
            ok = j_new < j
            return (
                jnp.where(ok, u_new, u),
                jnp.where(ok, j_new, j),
                jnp.clip(jnp.where(ok, lam / 3.0, lam * 4.0), 1e-9, 1e6).astype(dt_),
            )

        u0 = jnp.clip(u0, -U[None], U[None]).astype(dt_)
        j0 = cost(u0).astype(dt_)
        u, j, lam = jax.lax.fori_loop(0, iterations, iterate, (u0, j0, jnp.asarray(damping0, dt_)))
        return u, traj(u), j, j0, lam

    return jax.jit(jax.vmap(one))


def batch_optimum(
    problem, x0s, us0, *, iterations: int = 30, chunk: int = 1024, dtype=None, solve=None
) -> BatchOptimum:
    """The per-state optimum from each ``x0s`` ``(N, n)``, warm-started from ``us0`` ``(N, T, nq)``
    (:func:`make_batch_optimizer`, or ``solve``, one made before: a repeated call then compiles nothing anew),
    solved ``chunk`` states at a time. ``dtype="float64"`` solves in JAX's 64-bit mode (for the call only)."""

    dtype = dtype or jnp.asarray(np.zeros(1, np.float32)).dtype
    x64 = jax.enable_x64(True) if np.dtype(dtype) == np.float64 else contextlib.nullcontext()
    with x64:
        solve = solve or make_batch_optimizer(problem, iterations)
        x0s, us0 = np.asarray(x0s), np.asarray(us0)
        parts, tic = [], time.perf_counter()
        for i in range(0, len(x0s), chunk):
            x_i, u_i = jnp.asarray(x0s[i : i + chunk], dtype), jnp.asarray(us0[i : i + chunk], dtype)
            parts.append([np.asarray(v) for v in solve(x_i, u_i)])
    us, xs, cost, j0, lam = (np.concatenate([p[k] for p in parts]) for k in range(5))
    return BatchOptimum(us=us, xs=xs, cost=cost, start_cost=j0, damping=lam, wall_time_s=time.perf_counter() - tic)


def imitation_loss(command, u_max, params):
    """``loss(p, scale, X (T, B, n), Y (T, B, m)) -> mean_t,i ||(mu_t(x_ti) - y_ti) / U||^2`` (JAX): the stage
    networks' distance from the optimal commands, ``command`` as in :func:`pretrain`; ``params`` only for the
    structure of the stacked parameters."""
    inv_u = 1.0 / np.asarray(u_max, float)
    stage_axes = jax.tree_util.tree_map(lambda _: 0, params)

    def per_stage(p, s, x, y):  # one stage: x (B, n), y (B, m)
        u = jax.vmap(lambda xi: command(p, s, xi))(x)
        return jnp.mean(jnp.sum(((u - y) * inv_u.astype(u.dtype)[None]) ** 2, axis=-1))

    def loss(p, scale, x, y):
        return jnp.mean(jax.vmap(per_stage, (stage_axes, 0, 0, 0))(p, scale, x, y))

    return loss


def pretrain(rollout_policy, params, scale, xs, us, u_max, *, steps: int, batch: int, learning_rate: float, key):
    """Fit the stage networks to the optimal commands: minimise ``mean_t,i ||(mu_t(x*_ti) - u*_ti) / U||^2``.

    ``rollout_policy(stage_params, scale_t, x) -> u`` one stage's command (the residual's output included);
    ``xs (N, T+1, n)``, ``us (N, T, m)`` the optimal trajectories. Adam, ``steps`` steps of ``batch`` states
    (every stage of each). Returns the parameters and the last imitation loss.
    """

    X = jnp.asarray(xs[:, :-1, :], scale.dtype)  # (N, T, n)
    Y = jnp.asarray(us, scale.dtype)
    N = X.shape[0]
    opt = optax.adam(optax.exponential_decay(learning_rate, max(steps, 1), 0.1))
    imitation = imitation_loss(rollout_policy, u_max, params)

    def loss(p, idx):
        return imitation(p, scale, jnp.swapaxes(X[idx], 0, 1), jnp.swapaxes(Y[idx], 0, 1))  # (T, B, .)

    @jax.jit
    def run(p, state):
        def body(k, carry):
            p, state, _ = carry
            idx = jax.random.randint(jax.random.fold_in(key, k), (batch,), 0, N)
            value, g = jax.value_and_grad(loss)(p, idx)
            upd, state = opt.update(g, state, p)
            return optax.apply_updates(p, upd), state, value

        return jax.lax.fori_loop(0, steps, body, (p, state, jnp.zeros((), scale.dtype)))

    params, _, value = run(params, opt.init(params))
    return params, float(value)


def teacher_labels(cfg: TaskConfig, problem, key) -> BatchOptimum:
    """The optima of ``train.teacher_states`` sampler states (drawn from ``fold_in(key, 11)``), solved by
    :func:`batch_optimum` in float64 if ``train.teacher_dtype`` or ``train.dtype`` is, warm-started from the reference law's rollout."""
    tc = cfg.train
    x0 = np.asarray(problem.sample_x0(jax.random.fold_in(key, 11), tc.teacher_states), dtype=float)
    us0 = problem.reference_rollout(x0)[1]
    dtype = "float64" if "float64" in (tc.dtype, tc.teacher_dtype) else "float32"
    return batch_optimum(problem, x0, us0, iterations=tc.teacher_iterations, dtype=dtype)


def teach(cfg: TaskConfig, problem, params, scale, command, key):
    """The pre-training of :func:`rhnc.training.trainer.train` (``train.pretrain_steps > 0``): imitation
    (:func:`pretrain`) of :func:`teacher_labels`. Returns the parameters and the labels."""
    tc = cfg.train
    best = teacher_labels(cfg, problem, key)
    params, _ = pretrain(
        command,
        params,
        scale,
        best.xs,
        best.us,
        problem.u_max,
        steps=tc.pretrain_steps,
        batch=min(tc.batch, tc.teacher_states),
        learning_rate=tc.pretrain_learning_rate,
        key=jax.random.fold_in(key, 12),
    )
    return params, best
