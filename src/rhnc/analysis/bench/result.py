"""The one typed result of a benchmark, for both task spaces, and its JSON record."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

__all__ = ["BenchResult", "CARTESIAN_ONLY", "JOINT_ONLY"]

# Fields that only one space measures: the other space's record leaves them out.
CARTESIAN_ONLY = frozenset({"closed_loop_cost_ratio_pd"})
JOINT_ONLY = frozenset(
    {"closed_loop_cost_ratio_pinv", "closed_loop_cost_ratio_by_plant", "step_time_ratio_c", "c_step_time_us", "cases"}
)


@dataclass(frozen=True)
class BenchResult:
    """The comparison of one task (:func:`rhnc.analysis.bench.bench_task`); :meth:`to_dict` is its JSON record.

    Attributes
    ----------
    task, space
        Task name and its space, ``"cartesian"`` or ``"joint"``.
    nmpc_solver, nmpc_tol, nmpc_ipopt
        The fastest correct NMPC configuration, and the fastest correct IPOPT one (``{"solver", "tol"}``).
    options
        The benchmark options (:class:`~rhnc.analysis.bench.options.BenchOptions`) as a dict.
    suboptimality_median, suboptimality_p95, suboptimality_worst, suboptimality_mean_ratio
        ``J_nn / J_opt - 1`` on held-out initial states, and ``E[J_nn] / E[J_opt] - 1``.
    closed_loop_cost_ratio, closed_loop_cost_ratio_runs
        Accumulated cost neural over NMPC, summed over the runs (joint space: on the first plant); per run
        its median, min and max.
    step_time_ratio, step_time_ratio_ipopt
        NMPC (IPOPT NMPC, when it is another configuration: else ``None``) over neural, median step times.
    closed_loop, suboptimality, survey, step_times_us
        The records: per-run metrics and summaries, per-sample suboptimality, solver survey, raw step times [us].
    closed_loop_cost_ratio_pd
        Cartesian tasks: the clipped PD law's accumulated cost over NMPC's.
    closed_loop_cost_ratio_pinv
        Joint-space tasks: the pseudo-inverse law's accumulated cost over NMPC's (first plant).
    closed_loop_cost_ratio_by_plant
        Joint-space tasks: per plant, every controller's accumulated cost over NMPC's.
    step_time_ratio_c, c_step_time_us
        Joint-space tasks: NMPC over the generated C call (medians) and the C call's times [us]
        (``None`` without a C compiler).
    cases
        Joint-space tasks: the circle and the hard cases (near a singular configuration, beyond reach).
    """

    task: str
    space: str
    nmpc_solver: str
    nmpc_tol: float
    nmpc_ipopt: dict
    options: dict
    suboptimality_median: float
    suboptimality_p95: float
    suboptimality_worst: float
    suboptimality_mean_ratio: float
    closed_loop_cost_ratio: float
    closed_loop_cost_ratio_runs: dict
    step_time_ratio: float
    step_time_ratio_ipopt: float | None
    closed_loop: dict
    suboptimality: dict
    survey: dict
    step_times_us: dict
    closed_loop_cost_ratio_pd: float | None = None
    closed_loop_cost_ratio_pinv: float | None = None
    closed_loop_cost_ratio_by_plant: dict | None = None
    step_time_ratio_c: float | None = None
    c_step_time_us: dict | None = None
    cases: dict | None = None

    def __post_init__(self) -> None:
        if self.space not in ("cartesian", "joint"):
            raise ValueError(f"space must be 'cartesian' or 'joint', got {self.space!r}")

    @classmethod
    def keys(cls, space: str) -> set[str]:
        """The keys of a record of ``space`` (``step_time_ratio_ipopt`` included, written only when measured)."""
        other = JOINT_ONLY if space == "cartesian" else CARTESIAN_ONLY
        return {f.name for f in fields(cls)} - other

    def to_dict(self) -> dict:
        """Plain values, for JSON: the fields of the task's space (``step_time_ratio_ipopt`` only when there is one)."""
        keep = self.keys(self.space)
        d = {k: v for k, v in asdict(self).items() if k in keep}
        if d["step_time_ratio_ipopt"] is None:
            del d["step_time_ratio_ipopt"]
        return d
