"""The neural receding horizon against online NMPC, for Cartesian and joint-space tasks: one pipeline
(:func:`bench_task`, :mod:`~rhnc.analysis.bench.pipeline`), one typed result (:class:`BenchResult`).

Used by ``rhnc bench``, ``rhnc sweep`` (``evaluate.nmpc``) and ``benchmarks/bench_nmpc.py`` /
``benchmarks/bench_joint.py``. Modules: ``options`` (what a run covers), ``survey`` (NMPC solver surveys),
``suboptimality``, ``loops`` (closed-loop comparisons), ``cases`` (joint-space hard cases), ``ctiming``
(the generated C's step time), ``metrics``, ``result`` and ``pipeline``; ``realtime`` (optimisers under a
per-step deadline against the networks: ``benchmarks/bench_realtime.py``).
"""

from rhnc.analysis.bench.metrics import closed_loop_cost, joint_closed_loop_cost
from rhnc.analysis.bench.options import (
    FULL,
    JOINT_FULL,
    JOINT_QUICK,
    QUICK,
    BenchOptions,
    JointBenchOptions,
    options_for,
)
from rhnc.analysis.bench.pipeline import bench_task
from rhnc.analysis.bench.result import BenchResult
from rhnc.analysis.bench.suboptimality import held_out_states

__all__ = [
    "BenchOptions",
    "JointBenchOptions",
    "FULL",
    "QUICK",
    "JOINT_FULL",
    "JOINT_QUICK",
    "options_for",
    "bench_task",
    "BenchResult",
    "held_out_states",
    "closed_loop_cost",
    "joint_closed_loop_cost",
]
