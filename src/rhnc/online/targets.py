"""Target motions the controller cannot predict, and targets read from CSV files.

Every motion is sampled at the control period, ``(K+1, nc)`` positions for
``K = round(duration / dt)`` steps, from a seed, inside a ball (``center``,
``radius``) of the arm's workspace:

- ``random_accel``: bounded random acceleration, speed capped;
- ``turns``: constant speed, the heading turned at random instants;
- ``jumps``: at rest, then a sudden jump to a new point every 1-2 s;
- ``lissajous``: a Lissajous curve with seeded frequency ratio and phase;
- ``static``: one fixed random point (reaching).

A CSV target has the header ``t,x,y`` (``t,x,y,z`` in 3-D): time in seconds,
positions in metres in the arm's base frame; samples need not be evenly spaced
and are interpolated linearly at the control period (held after the last).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from rhnc.errors import InputError
from rhnc.sampling import uniform_in_ball

__all__ = ["MOTIONS", "circle_target", "generate_motion", "load_target_csv", "resample", "target_trajectory"]

MOTIONS = ("random_accel", "turns", "jumps", "lissajous", "static")
MAX_POSITION = 1.0e3  # [m]
MAX_STEPS = 10_000_000  # a run longer than this is a typing mistake (55 h at 50 Hz)


def _steps(duration: float, dt: float) -> int:
    """Control steps of a run, refused beyond :data:`MAX_STEPS`."""
    steps = duration / dt
    if not steps <= MAX_STEPS:
        raise InputError(f"a run of {duration:g} s at dt = {dt:g} s has more than {MAX_STEPS:,} steps; shorten it")
    return int(round(steps))


def _unit(rng: np.random.Generator, nc: int) -> np.ndarray:
    d = rng.normal(size=nc)
    return d / np.linalg.norm(d)


def _in_ball(rng: np.random.Generator, center: np.ndarray, radius: float) -> np.ndarray:
    return center + uniform_in_ball(rng, 1, len(center), radius)[0]


def _reflect(p: np.ndarray, v: np.ndarray, center: np.ndarray, radius: float) -> np.ndarray:
    """Turn the velocity back into the ball when the point is outside and moving out."""
    d = p - center
    dist = np.linalg.norm(d)
    if dist > radius and v @ d > 0:
        nrm = d / dist
        v = v - 2.0 * (v @ nrm) * nrm
    return v


def generate_motion(
    kind: str, duration: float, dt: float, seed: int, center, radius: float, speed: float
) -> np.ndarray:
    """Target positions ``(K+1, nc)`` of a generated motion.

    Parameters
    ----------
    kind
        One of :data:`MOTIONS`.
    duration, dt
        Length of the run and control period [s].
    seed
        Seed of the motion.
    center, radius
        The ball ``(nc,)``, ``[m]`` the motion lives in.
    speed
        Typical speed [m/s]: the cap for ``random_accel``, the speed for ``turns``,
        a bound on the path speed for ``lissajous``.
    """
    if kind not in MOTIONS:
        raise InputError(f"unknown target motion {kind!r}; allowed: {', '.join(MOTIONS)}")
    rng = np.random.default_rng(seed)
    center = np.asarray(center, float)
    nc, K = len(center), _steps(duration, dt)
    t = dt * np.arange(K + 1)
    if kind == "lissajous":
        ratios = [(1, 2), (3, 2), (3, 4), (5, 4), (2, 3)]
        a, b = ratios[rng.integers(len(ratios))]
        w = speed / radius / max(a, b) * np.array([a, b, (a + b) / 2.0][:nc])
        phase = rng.uniform(0, 2 * np.pi, nc)
        return center + radius / np.sqrt(nc) * np.sin(np.outer(t, w) + phase)
    p = _in_ball(rng, center, radius)
    out = np.empty((K + 1, nc))
    if kind == "static":
        out[:] = p
        return out
    v = speed * _unit(rng, nc) if kind == "turns" else np.zeros(nc)
    next_event = rng.uniform(1.0, 2.0) if kind == "jumps" else rng.exponential(0.8)
    for k in range(K + 1):
        out[k] = p
        if kind == "jumps":
            if t[k] >= next_event:
                p, next_event = _in_ball(rng, center, radius), t[k] + rng.uniform(1.0, 2.0)
            continue
        if kind == "turns" and t[k] >= next_event:
            v, next_event = speed * _unit(rng, nc), t[k] + rng.exponential(0.8)
        if kind == "random_accel":
            acc = rng.normal(scale=4.0 * speed, size=nc)
            v = v + dt * acc
            s = np.linalg.norm(v)
            v = v if s <= speed else v * (speed / s)
        v = _reflect(p, v, center, radius)
        p = p + dt * v
    return out


def load_target_csv(path: str | Path, nc: int) -> tuple[np.ndarray, np.ndarray]:
    """Read a target CSV: times ``(N,)`` and positions ``(N, nc)``.

    Raises
    ------
    InputError
        On a missing file, a wrong header, a non-numeric or non-finite value,
        or times that do not increase.
    """
    path = Path(path)
    want = ["t", "x", "y", "z"][: nc + 1]
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:  # -sig: files saved by spreadsheets
            rows = list(csv.reader(fh))
    except FileNotFoundError:
        raise InputError(f"{path}: no such target file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read target file ({exc})") from None
    numbered = [(i, r) for i, r in enumerate(rows, start=1) if r and any(c.strip() for c in r)]  # file line numbers
    if not numbered or [c.strip().lower() for c in numbered[0][1]] != want:
        got = ",".join(numbered[0][1]) if numbered else "an empty file"
        raise InputError(f"{path}: header must be '{','.join(want)}', got '{got}'")
    if len(numbered) < 2:
        raise InputError(f"{path}: no samples after the header")
    data = np.empty((len(numbered) - 1, nc + 1))
    for k, (i, row) in enumerate(numbered[1:]):
        if len(row) != nc + 1:
            raise InputError(f"{path}:{i}: expected {nc + 1} values, got {len(row)}")
        try:
            data[k] = [float(c) for c in row]
        except ValueError:
            raise InputError(f"{path}:{i}: not a number in {row}") from None
        if not np.all(np.isfinite(data[k])):
            raise InputError(f"{path}:{i}: non-finite value in {row}")
        if np.any(np.abs(data[k, 1:]) > MAX_POSITION):
            raise InputError(f"{path}:{i}: position beyond {MAX_POSITION:g} m in {row}: not a target for an arm")
    bad = np.diff(data[:, 0]) <= 0
    if np.any(bad):
        raise InputError(f"{path}:{numbered[int(np.argmax(bad)) + 2][0]}: times must increase strictly")
    return data[:, 0], data[:, 1:]


def resample(times: np.ndarray, positions: np.ndarray, dt: float, duration: float | None = None) -> np.ndarray:
    """Positions ``(K+1, nc)`` at ``t = t0 + k dt``, linear interpolation, held past the ends."""
    duration = times[-1] - times[0] if duration is None else duration
    K = max(_steps(duration, dt), 1)
    grid = times[0] + dt * np.arange(K + 1)
    return np.stack([np.interp(grid, times, positions[:, j]) for j in range(positions.shape[1])], axis=1)


def target_trajectory(
    cfg,
    arm,
    *,
    kind: str | None = None,
    csv_path: str | Path | None = None,
    duration: float | None = None,
    seed: int | None = None,
) -> tuple[float, np.ndarray]:
    """Start time and true target positions ``(K+1, nc)`` for a run (from a CSV file or a motion).

    Defaults come from the config's ``[track]`` section; a CSV file runs for its
    own length unless ``duration`` is given.
    """
    dt, tk = cfg.dynamics.dt, cfg.track
    if csv_path is not None:
        times, pos = load_target_csv(csv_path, arm.nc)
        return float(times[0]), resample(times, pos, dt, duration)
    motion = tk.target if kind is None else kind
    return 0.0, generate_motion(
        motion,
        tk.duration if duration is None else duration,
        dt,
        tk.seed if seed is None else seed,
        arm.workspace_center,
        arm.workspace_radius,
        tk.target_speed,
    )


def circle_target(
    arm, duration: float, dt: float, radius: float = 0.03, frequency: float = 0.25, axes: tuple[int, int] | None = None
) -> np.ndarray:
    """A circle ``(K+1, nc)`` of ``radius`` [m] at ``frequency`` [Hz] about the workspace centre, in the plane of
    ``axes`` (default: x-y in 2-D, y-z in 3-D, facing the robot)."""
    t = dt * np.arange(int(round(duration / dt)) + 1)
    c, s = np.cos(2 * np.pi * frequency * t), np.sin(2 * np.pi * frequency * t)
    plane = np.zeros((len(t), arm.nc))
    i, j = axes if axes is not None else ((0, 1) if arm.nc == 2 else (1, 2))
    plane[:, i], plane[:, j] = c, s
    return np.asarray(arm.workspace_center, float) + radius * plane
