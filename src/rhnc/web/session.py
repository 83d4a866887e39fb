"""A browser tab's closed loop: the one :class:`rhnc.online.loop.Loop`, stepped one control period per call.

A :class:`Session` is what ``rhnc serve`` runs for each WebSocket (one per browser tab) and what a script
or a test drives directly: pick a controller, set the target, step, read the state. Each step does what
one row of :func:`rhnc.online.loop.simulate` does, with the same random streams (measurement noise from
``default_rng(seed)``, the loop's faults from ``seed + 1``; ``seed`` defaults to ``track.seed`` as in
``rhnc track``), so a session's rows on a target sequence are ``simulate``'s on it, to the last bit.

Settings (:data:`SETTINGS`) change the run: a scripted target motion (:data:`rhnc.online.targets.MOTIONS`)
instead of the user's, measurement noise, a camera rate (measurements only every so many steps, the others
lost), the plant model and the ``[faults]`` of the run sections. A change of controller, plant or faults
rebuilds the loop from the current joint angles (the servos start at rest), as a new run would.
"""

from __future__ import annotations

import re
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rhnc.config import PLANT_MODELS, with_overrides
from rhnc.errors import InputError, RhncError
from rhnc.export.json import load_json
from rhnc.factory import arm_for
from rhnc.online.loop import make_loop
from rhnc.online.targets import MOTIONS, generate_motion
from rhnc.policy.runtime import Controller, load
from rhnc.problems.factory import problem_for
from rhnc.web.protocol import is_number

__all__ = ["FAULTS", "SETTINGS", "Served", "Session", "load_served"]

# The [faults] fields a session may set (ranges: the config's, checked by with_overrides).
FAULTS = ("dropout", "extra_delay_steps", "servo_tau_scale", "gain_error", "jitter")
# setting: (type, what it is); numbers are checked finite, and against the ranges below or the config's.
SETTINGS: dict[str, tuple[type, str]] = {
    "controller": (str, "name of a served controller"),
    "paused": (bool, "stop stepping (the step message advances a paused session)"),
    "motion": (str, "'user' (the target set by the page) or a scripted motion: " + ", ".join(MOTIONS)),
    "noise_mm": (float, "std of the target measurement noise [mm], 0-20"),
    "camera_hz": (float, "measurement rate [Hz], 0 (every step) or 1 to the control rate"),
    "plant": (str, "simulated plant: " + ", ".join(PLANT_MODELS)),
    "plan": (bool, "stream the stage networks' predicted plan over the horizon"),
    **{f: (int if f == "extra_delay_steps" else float, f"faults.{f} (range as in the config)") for f in FAULTS},
}
PLAN_EVERY = 5  # a predicted plan is rolled out over this many steps (T/5 stages each): 10 Hz at 50 Hz
PLAN_BUDGET = 0.1  # at most this fraction of the period goes to the plan (fewer stages per step, a slower plan)
SCRIPT_S = 60.0  # length of a scripted motion before it is drawn anew [s]


@dataclass(frozen=True)
class Served:
    """A controller the server offers: its name, the NumPy controller, its arm (built once), its file."""

    name: str
    controller: Controller
    arm: Any  # an rhnc arm (rhnc.interfaces.Arm)
    path: str = ""

    @property
    def cfg(self):
        return self.controller.config


def load_served(paths: Sequence[str | Path]) -> list[Served]:
    """A :class:`Served` for each controller file (``.npz`` from ``rhnc train``, or a JSON export).

    Names are the file stems made URL-safe, numbered when repeated. Any tracking controller is taken
    (Cartesian or joint space, any depth, every arm); a minimum-jerk one is refused (it reaches, it does
    not track). Each is stepped once here, so that what its arm computes on first use (the table the
    nearest-reachable-point search starts from) is not paid by a session's first step.
    """
    out: list[Served] = []
    seen: set[str] = set()
    for path in paths:
        ctrl = Controller.from_trained(load_json(path)) if str(path).endswith(".json") else load(path)
        if ctrl.config.task.order != 2:
            raise InputError(f"{path}: a minimum-jerk controller (rhnc minjerk) reaches, it does not track a target")
        base = re.sub(r"[^A-Za-z0-9_.-]", "_", Path(path).stem) or "controller"
        name, k = base, 2
        while name in seen:
            name, k = f"{base}-{k}", k + 1
        seen.add(name)
        served = Served(name, ctrl, arm_for(ctrl.config), str(path))
        Session([served]).step()  # builds what the arm computes once (tables of the nearest-point search)
        out.append(served)
    return out


class _Recording:
    """The controller, remembering the last state it was asked about (for the predicted plan)."""

    def __init__(self, controller):
        self.inner, self.x = controller, None

    def control(self, x):
        self.x = x
        return self.inner.control(x)


def _finite(a) -> list:
    return [float(v) for v in np.asarray(a, float).ravel()]


class Session:
    """One closed loop driven step by step: the state of a browser tab, or of a script.

    Parameters
    ----------
    served
        The controllers on offer (:func:`load_served`).
    controller
        The name of the one to start with (default the first).
    seed
        Seed of the measurement noise (and, plus one, of the loop's faults); default ``track.seed``.
    """

    def __init__(self, served: Sequence[Served], controller: str | None = None, *, seed: int | None = None):
        if not served:
            raise InputError("a session needs at least one controller")
        self.served = {s.name: s for s in served}
        self.seed_given = seed
        self.settings: dict = {"paused": False, "motion": "user", "noise_mm": 0.0, "camera_hz": 0.0, "plan": True}
        self.settings.update({f: None for f in FAULTS} | {"plant": None})
        self.target: Any = None  # the user's target (nc,), the end effector until one is set
        self.plan: list | None = None  # the last predicted plan, end-effector positions (T+1, nc)
        self.plan_step = -1  # the step it was completed at
        self._planning: _Plan | None = None
        self.stage_s = 0.0  # the time a plan stage took [s] (0: not yet measured)
        self.plan_held = False  # no plan work (the server holds it while the session is overloaded)
        self._start(controller or served[0].name, q0=None)

    # ---- building the loop ----

    def _start(self, name: str, q0) -> None:
        if name not in self.served:
            raise InputError(f"no controller {name!r}; served: {', '.join(self.served)}")
        self.current = self.served[name]
        base = self.current.cfg
        over = {f"faults.{f}": self.settings[f] for f in FAULTS} | {"plant.model": self.settings["plant"]}
        self.cfg = with_overrides(base, over)
        self.arm, self.dt = self.current.arm, self.cfg.dynamics.dt
        self.seed = self.cfg.track.seed if self.seed_given is None else self.seed_given
        self.rng = np.random.default_rng(self.seed)
        self._rec = _Recording(self.current.controller)
        self.loop = make_loop(self._rec, self.arm, self.cfg, q0=q0, seed=self.seed + 1)
        self.problem = problem_for(self.cfg, self.arm)
        self.steps = 0
        self.plan, self.plan_step, self._planning = None, -1, None
        self.target = self._fit(self.target)
        self._script: Any = None
        self._script_t0 = 0.0
        self.last: dict | None = None

    def _fit(self, p) -> Any:
        """``p`` if it is a target of this arm's dimension, else the end effector (the start, or a switch
        between a 2-D and a 3-D arm)."""
        if p is not None and np.shape(p) == (self.arm.nc,):
            return p
        return np.asarray(self.arm.position(self.loop.plant.q), float)

    def reset(self) -> None:
        """Start the loop anew from the arm's home posture (same seeds: the run repeats)."""
        self._start(self.current.name, q0=None)

    def set_target(self, p) -> None:
        """Put the user's target at ``p`` ``(nc,)`` [m, arm base frame] (used while ``motion`` is ``'user'``)."""
        p = np.asarray(p, dtype=float)
        if p.shape != (self.arm.nc,) or not np.all(np.isfinite(p)):
            raise InputError(f"target: expected {self.arm.nc} finite coordinates [m], got {np.array2string(p)}")
        if np.linalg.norm(p - self.arm.workspace_center) > 10.0 * self.arm.workspace_radius + 1.0:
            raise InputError("target: farther than 10 workspace radii (+1 m) from the workspace centre")
        self.target = p

    def configure(self, **changes) -> None:
        """Change settings (:data:`SETTINGS`); a bad value raises :class:`~rhnc.errors.InputError` (or
        :class:`~rhnc.errors.ConfigError`, a fault out of the config's range) and changes nothing."""
        if "controller" in changes and changes["controller"] not in self.served:
            raise InputError(f"controller: no controller {changes['controller']!r}; served: {', '.join(self.served)}")
        new = dict(self.settings)
        for key, value in changes.items():
            new[key] = _check_setting(key, value)
        rebuild = any(new[k] != self.settings[k] for k in ("plant", *FAULTS)) or (
            "controller" in changes and changes["controller"] != self.current.name
        )
        old, self.settings = self.settings, new
        if rebuild:
            try:
                self._start(changes.get("controller", self.current.name), q0=self._q_now(changes))
            except RhncError:  # a fault out of its range (ConfigError), ...: the old loop runs on
                self.settings = old
                raise
        if new["motion"] != old["motion"]:
            self._script = None

    def _q_now(self, changes) -> np.ndarray | None:
        """The joints to carry over to a rebuilt loop (none when the controller, hence the arm, changes)."""
        if "controller" in changes and self.served[changes["controller"]].arm is not self.arm:
            return None
        return np.asarray(self.loop.plant.q, float)

    # ---- stepping ----

    def _true_target(self) -> np.ndarray:
        motion = self.settings["motion"]
        if motion == "user":
            return self.target
        k = int(round((self.loop.time - self._script_t0) / self.dt))
        if self._script is None or k >= len(self._script):
            tk = self.cfg.track
            self._script_t0, k = self.loop.time, 0
            self._script = generate_motion(
                motion, SCRIPT_S, self.dt, self.seed + self.steps, self.arm.workspace_center,
                self.arm.workspace_radius, tk.target_speed,
            )  # fmt: skip
        return self._script[k]

    def _measured(self, truth: np.ndarray):
        """The measurement of ``truth`` this step (noise drawn every step, as ``simulate`` does), or ``None``."""
        meas = truth + 1e-3 * self.settings["noise_mm"] * self.rng.normal(size=self.arm.nc)
        hz = self.settings["camera_hz"]
        if hz and self.steps % max(1, round(1.0 / (hz * self.dt))):
            return None
        return meas

    def step(self, count: int = 1) -> list[dict]:
        """Advance ``count`` control steps; returns their rows (:meth:`state` of each, oldest first)."""
        rows = []
        for _ in range(count):
            tic = time.perf_counter()
            loop, arm = self.loop, self.arm
            t, q, qd = loop.time, np.array(loop.plant.q, float), np.array(loop.plant.qd, float)
            truth = np.array(self._true_target(), float)
            meas = self._measured(truth)
            start_plan = self.settings["plan"] and not self.plan_held and self._planning is None
            v_ee = arm.jacob0(q) @ qd + loop.actuation.memory().ramp if start_plan else 0.0
            s = loop.step(meas)
            if start_plan and self._rec.x is not None and np.all(np.isfinite(self._rec.x)):
                self._planning = _Plan(self, self._rec.x, s.goal, v_ee)
            if self._planning is not None and not self.plan_held and self._planning.advance():
                self.plan, self.plan_step, self._planning = self._planning.points(), self.steps, None
            self.steps += 1
            row = {
                "t": t, "step": self.steps - 1, "target": _finite(truth),
                "measured": None if meas is None else _finite(meas), "estimate": _finite(s.goal),
                "ee": _finite(s.ee), "q": _finite(q), "qd": _finite(qd), "u": _finite(s.u),
                "error_m": float(np.linalg.norm(truth - s.ee)), "control_us": 1e6 * s.control_time_s,
            }  # fmt: skip
            row["step_ms"] = 1e3 * (time.perf_counter() - tic)
            rows.append(row)
        self.last = rows[-1] if rows else self.last
        return rows

    def state(self) -> dict:
        """The last row (before any step: the start), the settings and the arm's joint-speed limits."""
        row = self.last
        if row is None:
            q = np.asarray(self.loop.plant.q, float)
            ee = _finite(self.arm.position(q))
            row = {"t": 0.0, "step": -1, "target": _finite(self.target), "measured": None, "estimate": ee, "ee": ee,
                   "q": _finite(q), "qd": [0.0] * len(q), "u": None, "error_m": float(np.linalg.norm(self.target - ee)),
                   "control_us": 0.0, "step_ms": 0.0}  # fmt: skip
        return {**row, "controller": self.current.name, "settings": dict(self.settings), "plan": self.plan}


class _Plan:
    """The stage networks' plan from one state, rolled out by the problem's model a few stages per control
    step, so that no step pays the whole horizon at once: :data:`PLAN_EVERY` steps for the horizon, or
    fewer stages per step when a stage costs more than :data:`PLAN_BUDGET` of the period allows (a URDF
    arm's joint-space model: its forward kinematics twice a stage)."""

    def __init__(self, session: Session, x: np.ndarray, goal: np.ndarray, v_ee):
        self.s, self.goal, self.v_ee = session, goal, v_ee
        self.xs = [np.asarray(x, float)]
        stages = session.current.controller.stages
        most = -(-stages // PLAN_EVERY)
        afford = int(PLAN_BUDGET * session.dt / session.stage_s) if session.stage_s > 0 else most
        self.chunk = min(most, max(1, afford))

    def advance(self) -> bool:
        """Roll out the next stages; whether the horizon is complete."""
        ctrl, step = self.s.current.controller, self.s.problem.step
        tic, done = time.perf_counter(), 0
        for _ in range(self.chunk):
            t = len(self.xs) - 1
            if t == ctrl.stages:
                break
            self.xs.append(step(self.xs[-1], ctrl.control(self.xs[-1], stage=t)))
            done += 1
        if done:  # what a stage costs, remembered for the next plan's pace
            self.s.stage_s = (time.perf_counter() - tic) / done
        return len(self.xs) == ctrl.stages + 1

    def points(self) -> list[list[float]]:
        """End-effector positions ``(T+1, nc)`` of the plan: joint space ``f(q_t)``; Cartesian the predicted
        target (estimate, velocity, acceleration as the predictor holds them) minus ``e_p``."""
        s, xs = self.s, np.array(self.xs)
        if s.cfg.task.space == "joint":
            return np.asarray(s.arm.position(xs[:, : s.arm.n_joints]), float).tolist()
        nc, x, tau = s.arm.nc, xs[0], s.dt * np.arange(len(xs))[:, None]
        predictor = s.cfg.dynamics.predictor
        v_t = x[nc : 2 * nc] + self.v_ee if predictor != "hold" else 0.0  # e_v = v_T - v
        a_t = x[2 * nc : 3 * nc] if predictor == "constant_acceleration" else 0.0
        return (self.goal + tau * v_t + 0.5 * tau**2 * a_t - xs[:, :nc]).tolist()


def _check_setting(key: str, value):
    """``value`` of setting ``key`` checked (type, finiteness, choices, range); :class:`InputError` otherwise."""
    if key not in SETTINGS:
        raise InputError(f"unknown setting {key!r}; known: {', '.join(SETTINGS)}")
    kind, what = SETTINGS[key]
    if value is None and key in (*FAULTS, "plant"):
        return None  # back to the controller's config
    if kind is bool:
        if not isinstance(value, bool):
            raise InputError(f"{key}: expected true or false, got {value!r}")
        return value
    if kind is str:
        if not isinstance(value, str) or len(value) > 200:
            raise InputError(f"{key}: expected a string ({what})")
        if key == "motion" and value not in ("user", *MOTIONS):
            raise InputError(f"motion: expected 'user' or one of {', '.join(MOTIONS)}, got {value!r}")
        if key == "plant" and value not in PLANT_MODELS:
            raise InputError(f"plant: expected one of {', '.join(PLANT_MODELS)}, got {value!r}")
        return value
    if not is_number(value):
        raise InputError(f"{key}: expected a finite number ({what}), got {value!r}")
    if kind is int and value != int(value):
        raise InputError(f"{key}: expected a whole number, got {value!r}")
    value = kind(value)
    if key == "noise_mm" and not 0.0 <= value <= 20.0:
        raise InputError(f"noise_mm: expected 0-20 mm, got {value}")
    if key == "camera_hz" and value != 0.0 and not 1.0 <= value <= 1000.0:
        raise InputError(f"camera_hz: expected 0 (every step) or 1-1000 Hz, got {value}")
    return value
