"""The state a problem's networks see: its components, their units and slices, and how the loop forms it.

A problem owns its state layout (:attr:`rhnc.problems.cartesian.CartesianProblem.layout`,
:attr:`rhnc.problems.joint.JointProblem.layout`, or :func:`rhnc.problems.factory.layout_for` from a config):
the loop forms the observation with :meth:`StateLayout.observe`, the exports document the state with
:meth:`StateLayout.entries` and :meth:`StateLayout.describe`, the benchmarks and the NMPC cut states with
:meth:`StateLayout.slice`.

- Cartesian (:mod:`rhnc.problems.cartesian`): ``x = (e_p, e_v[, e_a][, a_T][, w])``, the error target minus
  end effector by derivative, the target's acceleration (``constant_acceleration`` predictor), the ``d``
  commands in flight (delay-aware training).
- Joint space (:mod:`rhnc.problems.joint`): ``x = (q[, qd], e, w)``, the joints (their velocities only with a
  servo lag), the error of the end effector to the target and the target's velocity.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rhnc._xp import array_namespace

__all__ = ["Component", "TargetEstimate", "LoopMemory", "StateLayout", "CartesianLayout", "JointLayout"]

_DERIVATIVES = (
    ("p", "position", "positions", "m"),
    ("v", "velocity", "velocities", "m/s"),
    ("a", "acceleration", "accelerations", "m/s^2"),
)
_COMMAND_UNITS = {2: "m/s^2", 3: "m/s^3"}
_EE_ERROR = "target minus end effector, arm base frame"


@dataclass(frozen=True)
class Component:
    """One part of the state: ``name``, ``unit``, one ``label`` and ``meaning`` per entry, a ``phrase`` for text."""

    name: str
    unit: str
    labels: tuple[str, ...]
    meanings: tuple[str, ...]
    phrase: str


@dataclass(frozen=True)
class TargetEstimate:
    """The target as the loop knows it: the reachable ``goal`` ``(nc,)``, its estimated velocity and acceleration."""

    goal: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray | None


@dataclass(frozen=True)
class LoopMemory:
    """What the loop remembers of its commands: ``ramp``, the end-effector velocity the last command adds
    within the step beyond what the joints show ``(nc,)``, and the commands in flight (oldest first)."""

    ramp: np.ndarray | float = 0.0
    in_flight: tuple[np.ndarray, ...] = ()


@dataclass(frozen=True)
class StateLayout:
    """The components of a state ``x`` ``(n,)``, in order."""

    components: tuple[Component, ...]

    @property
    def n(self) -> int:
        return sum(len(c.labels) for c in self.components)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.components)

    def slice(self, name: str) -> slice:
        """Where the component ``name`` lies in ``x``."""
        start = 0
        for c in self.components:
            if c.name == name:
                return slice(start, start + len(c.labels))
            start += len(c.labels)
        raise KeyError(f"no state component {name!r}; the state is ({', '.join(self.names)})")

    def entries(self) -> list[dict]:
        """One entry per state entry: ``index``, ``name``, ``unit``, ``meaning`` (what every export documents)."""
        rows = [(label, c.unit, meaning) for c in self.components for label, meaning in zip(c.labels, c.meanings)]
        return [{"index": i, "name": a, "unit": u, "meaning": m} for i, (a, u, m) in enumerate(rows)]

    def describe(self) -> str:
        """The state in words (for the comments of generated code)."""
        raise NotImplementedError

    def observe(self, arm, q: np.ndarray, qd: np.ndarray, target: TargetEstimate, memory: LoopMemory) -> np.ndarray:
        """The state ``x`` ``(n,)`` the loop hands the controller, from the measured joints, the target estimate
        and the loop's memory of its commands."""
        raise NotImplementedError


def _per_axis(name: str, unit: str, axes: str, meaning: str, phrase: str) -> Component:
    return Component(name, unit, tuple(f"{name}_{ax}" for ax in axes), tuple(meaning % ax for ax in axes), phrase)


@dataclass(frozen=True)
class CartesianLayout(StateLayout):
    """``x = (e_p, e_v[, e_a][, a_T][, w])`` of :mod:`rhnc.problems.cartesian`.

    ``use_velocity``: the target's estimated velocity enters ``e_v`` (zero under the ``hold`` predictor);
    ``accel_max``: the norm the target's acceleration ``a_T`` is clipped to (``None``: no ``a_T``), so that a
    jump, which the filter first reads as a huge acceleration, stays within what the networks were trained on.
    """

    use_velocity: bool = True
    accel_max: float | None = None

    @classmethod
    def build(cls, order: int, nc: int, predictor: str, delay: int, accel_max: float) -> CartesianLayout:
        axes = "xyz"[:nc]
        parts = [
            _per_axis(f"e_{sym}", unit, axes, f"{word} error along %s: {_EE_ERROR}", f"all {words}")
            for sym, word, words, unit in _DERIVATIVES[:order]
        ]
        accel = predictor == "constant_acceleration"
        if accel:
            meaning = "target's estimated acceleration along %s, held over the horizon"
            parts.append(_per_axis("a_T", "m/s^2", axes, meaning, "the target's acceleration"))
        if delay:
            labels = tuple(f"w{i}_{ax}" for i in range(1, delay + 1) for ax in axes)
            meanings = tuple(
                f"command in flight {i} of {delay} along {ax} (w1 acts now, w{delay} was issued last)"
                for i in range(1, delay + 1)
                for ax in axes
            )
            parts.append(Component("w", _COMMAND_UNITS[order], labels, meanings, "the commands in flight"))
        return cls(tuple(parts), use_velocity=predictor != "hold", accel_max=accel_max if accel else None)

    def describe(self) -> str:
        words = ", then ".join(c.phrase for c in self.components)
        return f"the error target minus end effector, laid out by derivative ({words})"

    def observe(self, arm, q, qd, target, memory):
        p = arm.position(q)
        # The joints held the last command through the step; the model's velocity is that plus the rest of u's ramp.
        v = arm.jacob0(q) @ qd + memory.ramp
        parts = [target.goal - p, (target.velocity if self.use_velocity else 0.0) - v]
        if self.accel_max is not None:
            a = np.zeros_like(p) if target.acceleration is None else target.acceleration
            parts.append(a * min(1.0, self.accel_max / max(float(np.linalg.norm(a)), 1e-300)))
        return np.concatenate([*parts, *memory.in_flight])


@dataclass(frozen=True)
class JointLayout(StateLayout):
    """``x = (q[, qd], e, w)`` of :mod:`rhnc.problems.joint` (``qd`` only with a servo lag).

    ``use_velocity``: the target's estimated velocity is ``w`` (zero under the ``hold`` predictor).
    """

    use_velocity: bool = True

    @classmethod
    def build(cls, joint_names, nc: int, servo_lag: bool, predictor: str = "constant_velocity") -> JointLayout:
        names, axes = tuple(joint_names), "xyz"[:nc]
        parts = [
            Component(
                "q", "rad", tuple(f"q_{j}" for j in names), tuple(f"joint angle {j}, measured" for j in names),
                "the joint angles",
            )
        ]  # fmt: skip
        if servo_lag:
            labels, meanings = tuple(f"qd_{j}" for j in names), tuple(f"velocity of joint {j}, measured" for j in names)
            parts.append(Component("qd", "rad/s", labels, meanings, "their velocities"))
        meaning = "target (nearest reachable point of the estimate) minus end effector f(q) along %s, arm base frame"
        parts.append(_per_axis("e", "m", axes, meaning, "the target minus the end effector f(q)"))
        parts.append(_per_axis("w", "m/s", axes, "estimated target velocity along %s", "the target's velocity"))
        return cls(tuple(parts), use_velocity=predictor != "hold")

    @property
    def nq(self) -> int:
        return len(self.components[0].labels)

    @property
    def servo_lag(self) -> bool:
        return self.components[1].name == "qd"

    def split(self, x):
        """``(q, qd, e, w)`` of ``x`` ``(..., n)`` (``qd`` is ``None`` without a servo lag)."""
        nq, n, nc = self.nq, self.n, len(self.components[-1].labels)
        qd = x[..., nq : 2 * nq] if self.servo_lag else None
        return x[..., :nq], qd, x[..., n - 2 * nc : n - nc], x[..., n - nc :]

    def state(self, q, qd, e, w):
        """The state ``x`` ``(..., n)`` from its parts (``qd`` ignored without a servo lag)."""
        xp = array_namespace(q, e)
        parts = [q, qd, e, w] if self.servo_lag else [q, e, w]
        return xp.concatenate([xp.asarray(p) for p in parts], axis=-1)

    def describe(self) -> str:
        phrases = [c.phrase for c in self.components]
        return ", ".join(phrases[:-1]) + ", and " + phrases[-1]

    def observe(self, arm, q, qd, target, memory):
        w = target.velocity if self.use_velocity else np.zeros_like(target.goal)
        return self.state(q, qd, target.goal - arm.position(q), w)
