"""C99 source of the whole on-line step of a tracking controller: estimator, projection, state, network, guard.

Beside the network ``<name>_control`` of :mod:`rhnc.export.c`, :func:`step_sources` generates
``<name>_step.h`` / ``<name>_step.c`` with

.. code-block:: c

    void <name>_step_init(<name>_step_state *st);
    int  <name>_step(<name>_step_state *st, const T target[NC], const T q[NJ], const T qd[NJ], T u[NJ]);
    void <name>_step_position(const T q[NJ], T p[NC]);

one control step of the loop ``rhnc track`` runs, from the measured target position (``NULL``, or a non-finite or
implausible one, counts as lost) and the measured joint angles and velocities to the joint velocity command to send.

Joint-space controllers (:class:`rhnc.online.loop.Loop` with :class:`rhnc.online.actuation.GuardedDirect`;
:mod:`~rhnc.export.cstep.joint`):

1. the target estimator of the config (``kalman``, ``kalman_ca`` or ``alpha_beta``, :mod:`rhnc.online.estimate`;
   :mod:`~rhnc.export.cstep.estimators`); before the first good measurement the arm holds still (the goal is the
   end effector, at rest);
2. the nearest reachable point of the estimate (:mod:`~rhnc.export.cstep.kinematics`): for the planar arm the
   closed form of :meth:`rhnc.arms.planar.PlanarArm.project_reachable`; for the iCub or a URDF arm the estimate
   itself inside the workspace ball, as in :func:`rhnc.arms.reach.nearest_reachable`, *and outside it too*: there
   the NumPy loop runs a numerical inverse-kinematics search, which returns the estimate whenever it is
   reachable; the C step does not search (the two differ only for an unreachable estimate outside the ball);
3. the state ``(q, qd, goal - f(q), w)`` with the forward kinematics ``f`` (the planar arm's closed form, or the
   serial chain of the iCub or a URDF arm written out by :mod:`~rhnc.export.cstep.chain`) and the network
   ``<name>_control`` (its angle features, scaling, clip and non-finite check; for a residual controller also its
   damped-least-squares law, :mod:`~rhnc.export.cstep.law`);
4. the joint-limit guard of :meth:`rhnc.online.actuation.GuardedDirect.command` (:mod:`~rhnc.export.cstep.guard`):
   the bounds of :func:`rhnc.arms.resolved_rate.constraint_velocity_bounds` (joint limits, coupled constraints, the
   last ``guard_steps`` commands sent, the speed limits), and, when the command breaks one, the nearest command
   that does not, by the identity-task :func:`rhnc.arms.resolved_rate.resolved_rate` (a one-sided Jacobi SVD
   stands for LAPACK's).

Cartesian controllers (:class:`rhnc.online.loop.Loop` with :class:`rhnc.online.actuation.ResolvedRate`;
:mod:`~rhnc.export.cstep.cartesian`): the same estimator and projection, the error state (with the clipped target
acceleration of the ``constant_acceleration`` predictor and the commands in flight of a delay-aware controller),
the network's acceleration integrated into a velocity command (the step's midpoint for the exact discretisation),
and :func:`rhnc.arms.resolved_rate.resolved_rate` with the position Jacobian, damped least squares, the
joint-limit-safe bounds and, for a redundant arm, :func:`rhnc.arms.resolved_rate.secondary_velocity` in the null
space (:mod:`~rhnc.export.cstep.resolved_rate`); the network's command is left in ``st.u``.

Everything the step remembers (the estimator, the commands sent, the guard count, the velocity command) lives in
the caller's ``<name>_step_state``: no allocation, no global or static mutable data, so it is reentrant (one state
per arm). Return value: a bit set, 0 when all went normally; 1 the network saw a non-finite state (its command
was zero); 2 the guard changed the command (joint space); 4 no target seen yet. The closed-loop example
``step_main.c`` is :mod:`~rhnc.export.cstep.example`'s.
"""

from __future__ import annotations

from pathlib import Path

from rhnc.errors import InputError
from rhnc.export._layout import check_name
from rhnc.export.c import PRECISIONS, write_files
from rhnc.export.cstep.cartesian import cartesian_step
from rhnc.export.cstep.example import with_example
from rhnc.export.cstep.joint import joint_step
from rhnc.export.cstep.kinematics import step_supported
from rhnc.export.cstep.law import network_sources
from rhnc.factory import arm_for

__all__ = ["export_c_step", "step_sources", "step_supported"]


def step_sources(ctrl, arm, name: str = "rhnc_policy", precision: str = "double", source: str = "") -> dict[str, str]:
    """``{file name: text}`` of the network (:func:`rhnc.export.c.c_sources`) and its step,
    ``<name>_step.h`` / ``<name>_step.c``, with the example ``step_main.c``, for a tracking controller ``ctrl``
    (joint space or Cartesian) on ``arm``."""
    name = check_name(name)
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    cfg = ctrl.config
    files = network_sources(ctrl, name, precision, source, arm=arm)  # with a residual controller's law
    if cfg.task.space != "joint":
        if cfg.task.order != 2:
            raise InputError("the C step is generated for tracking controllers (chain order 2), not minimum-jerk ones")
        files[f"{name}_step.h"], files[f"{name}_step.c"] = cartesian_step(ctrl, arm, name, precision, source)
    else:
        files[f"{name}_step.h"], files[f"{name}_step.c"] = joint_step(ctrl, arm, name, precision, source)
    return with_example(files, cfg, arm, name, precision)


def export_c_step(
    ctrl, out_dir: str | Path, name: str = "rhnc_policy", precision: str = "double", source: str = "", arm=None
) -> list[Path]:
    """Write the network and its step (:func:`step_sources`) into ``out_dir``; returns the paths written.

    ``arm`` defaults to the config's (:func:`rhnc.factory.arm_for`)."""
    files = step_sources(ctrl, arm_for(ctrl.config) if arm is None else arm, name, precision, source)
    return write_files(files, out_dir)
