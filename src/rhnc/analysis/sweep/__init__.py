"""Sweeps: many controllers trained and compared, each point a Ray task.

A sweep file (TOML) names a base task file and the points to train: a grid
(every combination of the listed values) and/or an explicit list of
overrides, each a dotted config field (``dynamics.horizon``, ``policy.hidden``,
``cost.r``, ``train.seed``, ...; ``base`` picks another task file, to compare
robots). For every point the training's validation cost is reported against
the reference law's cost (:meth:`rhnc.interfaces.Problem.reference_rollout`: the clipped Riccati law); optionally
the point is tracked in closed loop (:func:`rhnc.online.loop.simulate`) on
generated motions and target CSVs, and compared with online NMPC
(:func:`rhnc.analysis.bench.bench_task`, the ``rhnc bench --quick`` options)::

    [sweep]
    base = "planar_track.toml"        # relative to the sweep file
    objective = "rms_error_m"         # the progress bar's running best (lower is better)

    [set]                             # applied to every point
    "train.steps" = 1000

    [grid]                            # every combination
    "dynamics.horizon" = [10, 25]
    "policy.hidden" = [16, 32]

    [[points]]                        # explicit points, after the grid's
    "cost.r" = 0.01

    [evaluate]
    motions = ["lissajous"]           # generated target motions (rhnc.online.targets.MOTIONS)
    targets = []                      # target CSV files (t,x,y[,z]), relative to the sweep file
    seeds = [0]                       # every motion and CSV is run with every seed
    duration = 10.0                   # [s]; default track.duration (a CSV: its own length)
    nmpc = false                      # the quick comparison with online NMPC (needs CasADi)

    [resources]                       # what Ray reserves for each point
    cpus = 1.0
    gpus = 0.0
    max_retries = 3                   # reruns of a point whose worker process was lost

A malformed sweep file (an unknown table or key, a field no config has, a grid
entry that is not a list of values, a missing base or target file) is refused
by :func:`load_sweep` with a :class:`~rhnc.errors.ConfigError` naming it.
A point whose values the config refuses (``policy.hidden = 0``) is not: it is
recorded as failed with the config's message, like a point whose training
diverges or whose worker is lost beyond its retries, and the others go on.

:func:`run_sweep` writes, in the output directory, ``points/<key>/controller.npz``
and ``points/<key>/result.json`` for every finished point (``key`` hashes the
point's whole config and evaluation, so ``resume=True`` skips exactly the points
already done), ``sweep.csv`` and ``sweep.json`` after every point, and at the
end the figures of :func:`rhnc.analysis.plots.plot_sweep_fields` and
:func:`rhnc.analysis.plots.plot_tradeoff`. Ray is imported only when a sweep runs.

Modules: ``schema`` (the dataclasses), ``parse`` (:func:`load_sweep`), ``point`` (:func:`run_point`),
``files`` (tables, point directories, Pareto front, figures) and ``driver`` (:func:`run_sweep` on Ray).
"""

from rhnc.analysis.sweep.driver import run_sweep
from rhnc.analysis.sweep.files import pareto_front
from rhnc.analysis.sweep.parse import load_sweep
from rhnc.analysis.sweep.point import run_point
from rhnc.analysis.sweep.schema import (
    NMPC_FIGURES,
    TRACKING_FIGURES,
    VALIDATION_FIGURES,
    Evaluation,
    Point,
    Resources,
    Sweep,
)

__all__ = [
    "Evaluation",
    "Resources",
    "Point",
    "Sweep",
    "load_sweep",
    "run_point",
    "run_sweep",
    "pareto_front",
    "VALIDATION_FIGURES",
    "TRACKING_FIGURES",
    "NMPC_FIGURES",
]
