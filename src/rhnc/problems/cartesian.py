"""The finite-horizon problem the networks are trained on.

Notation (used throughout rhnc): task-space dimension ``nc`` (2 planar, 3 for
the 7-DOF arm), chain order ``k`` (2: position and velocity, command =
acceleration; 3: adds acceleration, command = jerk), state ``x`` shape
``(n,) = (k * nc,)`` laid out by derivative, ``x = (e_p, e_v[, e_a])`` with
``e = target - end effector`` per axis, command ``u`` shape ``(m,) = (nc,)``,
horizon ``T`` stages of ``dt`` seconds, stage index ``t = 0..T-1``, rollout
states ``(T+1, n)``, commands ``(T, m)``; a batch adds a leading axis.

Under certainty equivalence the target keeps its current state over the
horizon (``hold``: at rest; ``constant_velocity``: with its estimated
velocity), so the error dynamics are linear, ``x_{t+1} = A x_t - B u_t``,
and the predictor only decides how the state is formed from measurements and
which states training samples. ``constant_acceleration`` (order 2): the
target keeps its estimated acceleration ``a``, which drives the error like a
command of the opposite sign; it joins the state as an exogenous part that
stays constant, ``x = (e_p, e_v, a)`` (``n = 3 nc``, see
:func:`augment_target_acceleration`).

Delay-aware training (``dynamics.delay_steps = d > 0``): a command acts ``d``
steps after it is issued, so the state is augmented with the commands in
flight, ``x = (e_p, e_v[, e_a | a], w_1, ..., w_d)`` (``w_1`` acts now, ``w_d`` was
issued last; ``n = (k + d) nc``), and ``x' = A x - B u`` still holds with the
augmented ``A``, ``B`` (see :func:`augment_delay`). Cost, eq. (2) form::

    J(x_0) = sum_{t<T} c(u_t) + ||x_{t+1}||^2_{W_{t+1}},  W_t = Q (t < T), W_T = Q_f
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from rhnc._xp import array_namespace
from rhnc.config import DISCRETISATIONS, SamplingSection, TaskConfig
from rhnc.errors import ConfigError
from rhnc.factory import arm_for
from rhnc.interfaces import Arm
from rhnc.problems.costs import control_cost, quadratic_form
from rhnc.problems.layout import CartesianLayout
from rhnc.problems.riccati import lq_from_problem
from rhnc.problems.rollout import rollout
from rhnc.sampling import uniform_in_ball

__all__ = [
    "CartesianProblem",
    "chain_matrices",
    "augment_delay",
    "augment_target_acceleration",
    "build_problem",
    "cartesian_layout",
]


def chain_matrices(order: int, nc: int, dt: float, discretisation: str) -> tuple[np.ndarray, np.ndarray]:
    """Discrete ``(A, B)`` of ``nc`` integrator chains of length ``order``, ``x' = A x + B u``.

    ``exact`` is the zero-order hold (``A = expm(A_c dt)``, closed form for a
    chain: ``dt^j / j!`` on the ``j``-th superdiagonal); ``euler`` is
    ``A = I + A_c dt``, ``B = B_c dt``.
    """
    if discretisation not in DISCRETISATIONS:
        raise ValueError(f"unknown discretisation {discretisation!r}; allowed: {', '.join(DISCRETISATIONS)}")
    a = np.zeros((order, order))
    b = np.zeros((order, 1))
    for i in range(order):
        for j in range(i, order):
            if discretisation == "exact" or j - i <= 1:
                a[i, j] = dt ** (j - i) / math.factorial(j - i)
        k = order - i
        b[i, 0] = dt**k / math.factorial(k) if discretisation == "exact" else (dt if i == order - 1 else 0.0)
    eye = np.eye(nc)
    return np.kron(a, eye), np.kron(b, eye)


def augment_delay(A: np.ndarray, B: np.ndarray, delay: int) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of ``x' = A x - B u`` for the state augmented with ``delay`` commands in flight."""
    if delay == 0:
        return A, B
    n, m = B.shape
    size = n + delay * m
    Aa, Ba = np.zeros((size, size)), np.zeros((size, m))
    Aa[:n, :n] = A
    Aa[:n, n : n + m] = -B  # the oldest command in flight acts now
    for i in range(delay - 1):  # the others move one place up
        Aa[n + i * m : n + (i + 1) * m, n + (i + 1) * m : n + (i + 2) * m] = np.eye(m)
    Ba[n + (delay - 1) * m :] = -np.eye(m)  # the new command joins the end of the queue
    return Aa, Ba


def augment_target_acceleration(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of ``x' = A x - B u`` for the order-2 error state followed by the target's acceleration ``a``.

    The error ``e = target - end effector`` is driven by ``a - u``, so ``a`` enters through ``B`` with the sign
    of a target motion, and it stays constant over the horizon: ``A' = [[A, B], [0, I]]``, ``B' = [B; 0]``.
    """
    n, m = B.shape
    Aa = np.block([[A, B], [np.zeros((m, n)), np.eye(m)]])
    return Aa, np.vstack([B, np.zeros((m, m))])


@dataclass(frozen=True, eq=False)
class CartesianProblem:
    """Linear error dynamics, bounded command, eq. (2)-form cost and the initial-state law.

    Attributes
    ----------
    A, B
        ``(n, n)`` and ``(n, m)``; the error evolves as ``x' = A x - B u``.
    q, qf
        Diagonal stage and terminal state weights ``(n,)``.
    energy, r, shape
        The control cost ``c(u)`` (see :mod:`rhnc.problems.costs`).
    u_max
        Bound ``U`` on every component of ``u``.

    It implements :class:`rhnc.interfaces.Problem`, with the Riccati law of
    its linear-quadratic approximation as the reference and the source of the
    input scaling.
    """

    order: int
    nc: int
    dt: float
    horizon: int
    discretisation: str
    predictor: str
    A: np.ndarray
    B: np.ndarray
    q: np.ndarray
    qf: np.ndarray
    energy: str
    r: float
    shape: float
    u_max: float
    arm: Arm
    sampling: SamplingSection
    delay: int = 0

    @cached_property
    def layout(self) -> CartesianLayout:
        """The state's components (:class:`rhnc.problems.layout.CartesianLayout`)."""
        return CartesianLayout.build(self.order, self.nc, self.predictor, self.delay, self.sampling.target_accel_max)

    @property
    def n(self) -> int:
        return len(self.A)

    @property
    def m(self) -> int:
        return self.nc

    @property
    def input_angles(self) -> int:
        """No state entry is an angle: the networks see the error state only."""
        return 0

    def step(self, x, u):
        """One step of the error dynamics, ``A x - B u`` (batched over leading axes)."""
        return x @ self.A.T - u @ self.B.T

    def control_cost(self, u):
        """``c(u)`` summed over axes."""
        return control_cost(u, self.energy, self.r, self.shape, self.u_max)

    def state_weights(self) -> np.ndarray:
        """``W_{t+1}`` for ``t = 0..T-1``, shape ``(T, n)``: ``q`` then ``qf`` last."""
        w = np.tile(self.q, (self.horizon, 1))
        w[-1] = self.qf
        return w

    def rollout_cost(self, xs, us):
        """Cost of a rollout, states ``(T+1, n)``, commands ``(T, m)`` (any leading batch axes)."""
        w = self.state_weights()
        return self.control_cost(us).sum(-1) + quadratic_form(xs[..., 1:, :], w).sum(-1)

    def rollout_residuals(self, xs, us):
        """Residuals ``(..., T (m + n))`` whose sum of squares is :meth:`rollout_cost`; ``None`` unless ``c`` is quadratic."""
        if self.energy != "quadratic":
            return None
        xp = array_namespace(xs, us)
        lead = xs.shape[:-2]
        sqrt_w = np.sqrt(self.state_weights())
        return xp.concatenate(
            [np.sqrt(self.r) * us.reshape(lead + (-1,)), (sqrt_w * xs[..., 1:, :]).reshape(lead + (-1,))], axis=-1
        )

    def reference_rollout(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rollouts from ``x0`` ``(N, n)`` of the Riccati law with its commands clipped to the bound.

        The exact optimum when ``c`` is quadratic and the bound never binds; a reference otherwise.
        """
        K = lq_from_problem(self).K
        return rollout(self.step, lambda t, x: np.clip(-x @ K[t].T, -self.u_max, self.u_max), x0, self.horizon)

    def scaling_states(self, x0: np.ndarray) -> np.ndarray:
        """States ``(N, T+1, n)`` of the (unclipped) Riccati law from ``x0``: where the networks' inputs lie."""
        return lq_from_problem(self).rollout(x0)[0]

    def sample_x0(self, key, batch: int):
        """Draw ``(batch, n)`` initial states (JAX, traceable).

        Order 2: end effector and target placed in the arm's reachable
        workspace by forward kinematics of joint angles drawn uniformly within
        the limits (not a box), their velocities uniform in discs of radius
        ``ee_speed_max`` and ``target_speed_max`` (the target at rest under the
        ``hold`` predictor), the target's acceleration (``constant_acceleration``)
        uniform in a disc of radius ``target_accel_max``. Order 3: a reaching movement from rest between a
        start and a goal both in the workspace, ``amplitude_min <= |goal -
        start| <= amplitude_max``. A share ``near_fraction`` of the order-2
        states has its error shrunk by ``near_scale_min ** U(0, 1)``, so that
        the small errors met when tracking in closed loop are sampled too.
        """
        import jax
        import jax.numpy as jnp

        arm, s, nc = self.arm, self.sampling, self.nc
        fk = jax.vmap(arm.position)

        def points(k, count):
            return fk(arm.sample_joints(k, count))

        k1, k2, k3, k4 = jax.random.split(key, 4)
        if self.order == 2:
            e_p = points(k1, batch) - points(k2, batch)
            v_ee = uniform_in_ball(k3, batch, nc, s.ee_speed_max)
            v_tg = uniform_in_ball(k4, batch, nc, s.target_speed_max) if self.predictor != "hold" else 0.0 * v_ee
            # commands in flight (delay-aware training): anything within the bound
            w = self.u_max * jax.random.uniform(jax.random.fold_in(key, 7), (batch, self.delay * nc), minval=-1.0)
            x = jnp.concatenate([e_p, v_tg - v_ee], axis=1)
            if s.near_fraction > 0:  # closed-loop tracking lives at small errors: draw some there too
                kn, kf = jax.random.split(jax.random.fold_in(key, 11))
                shrink = s.near_scale_min ** jax.random.uniform(kf, (batch, 1))
                x = jnp.where(jax.random.uniform(kn, (batch, 1)) < s.near_fraction, shrink * x, x)
            if self.predictor == "constant_acceleration":  # the target's own acceleration: not an error, not shrunk
                x = jnp.concatenate(
                    [x, uniform_in_ball(jax.random.fold_in(key, 13), batch, nc, s.target_accel_max)], axis=1
                )
            return jnp.concatenate([x, w], axis=1)
        # Order 3: oversample start/goal pairs and keep the first ones whose amplitude is in range.
        over = 8 * batch
        d = points(k1, over) - points(k2, over)
        amp = jnp.linalg.norm(d, axis=1)
        ok = (amp >= s.amplitude_min) & (amp <= s.amplitude_max)
        d = d[jnp.argsort(~ok, stable=True)[:batch]]
        return jnp.concatenate([d, jnp.zeros((batch, (self.order - 1 + self.delay) * nc), d.dtype)], axis=1)


def cartesian_layout(cfg: TaskConfig) -> CartesianLayout:
    """The state layout of a Cartesian task config (without building its problem)."""
    d = cfg.dynamics
    return CartesianLayout.build(cfg.task.order, cfg.nc, d.predictor, d.delay_steps, cfg.sampling.target_accel_max)


def build_problem(cfg: TaskConfig, arm: Arm | None = None) -> CartesianProblem:
    """The :class:`CartesianProblem` of a Cartesian task config (``arm`` defaults to the config's arm)."""
    if cfg.cost is None or cfg.bounds is None:
        raise ConfigError(f"task {cfg.task.name!r}: a Cartesian problem needs [cost] and [bounds]")

    if arm is None:
        arm = arm_for(cfg)
    d, c, nc, order = cfg.dynamics, cfg.cost, cfg.nc, cfg.task.order
    A, B = chain_matrices(order, nc, d.dt, d.discretisation)
    if c.kind == "minjerk":
        q = np.zeros(order * nc)
        energy, r = "quadratic", d.dt
    else:
        q = np.repeat(np.array([c.q_pos, c.q_vel, c.q_acc][:order]), nc)
        energy, r = c.energy, c.r
    qf = np.repeat(np.array([c.terminal_pos, c.terminal_vel, c.terminal_acc][:order]), nc)
    if d.predictor == "constant_acceleration":
        A, B = augment_target_acceleration(A, B)
    delay = d.delay_steps
    A, B = augment_delay(A, B, delay)
    # the target's acceleration and the commands in flight are not penalised
    q, qf = (np.concatenate([w, np.zeros(len(A) - len(w))]) for w in (q, qf))
    return CartesianProblem(
        order=order,
        nc=nc,
        dt=d.dt,
        horizon=d.horizon,
        discretisation=d.discretisation,
        predictor=d.predictor,
        A=A,
        B=B,
        q=q,
        qf=qf,
        energy=energy,
        r=r,
        shape=c.shape,
        u_max=cfg.bounds.u_max,
        arm=arm,
        sampling=cfg.sampling,
        delay=delay,
    )
