"""Figures, by theme: closed-loop runs and training (:mod:`~rhnc.analysis.plots.runs`), minimum-jerk reaching
(:mod:`~rhnc.analysis.plots.reach_figure`), the NMPC comparison (:mod:`~rhnc.analysis.plots.bench_figures`)
and sweeps (:mod:`~rhnc.analysis.plots.sweep_figures`). Every figure is written by :func:`save_figure`.

Matplotlib (the ``cli`` extra) is imported when a figure is drawn, with the non-interactive Agg back end
(:func:`pyplot`).
"""

from rhnc.analysis.plots.bench_figures import plot_bench, suboptimality_cdf
from rhnc.analysis.plots.canvas import pyplot, save_figure, workspace_outline
from rhnc.analysis.plots.reach_figure import plot_reach
from rhnc.analysis.plots.runs import animate_arm, plot_joints, plot_tracking, plot_training
from rhnc.analysis.plots.sweep_figures import plot_sweep_fields, plot_tradeoff

__all__ = [
    "pyplot",
    "save_figure",
    "plot_tracking",
    "animate_arm",
    "plot_training",
    "workspace_outline",
    "plot_joints",
    "plot_reach",
    "plot_bench",
    "suboptimality_cdf",
    "plot_sweep_fields",
    "plot_tradeoff",
]
