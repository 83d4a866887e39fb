"""A physics plant: the arm as a MuJoCo model generated from its DH table (or read from its URDF), joints
driven by velocity loops.

:func:`arm_mjcf` writes the MJCF of a DH arm (one body per link, the body
frame of link ``i`` being DH frame ``i`` turned by ``q_i``, so MuJoCo's
``qpos`` is ``q``): capsule geoms along the links with the arm's link masses
(MuJoCo derives the inertias), hinge joints with the joint limits and motor
armature, coupled joint constraints as limited fixed tendons, gravity, no
contacts, and a site at the end effector.

The robot's joint velocity servos are modelled as the controller assumes
them, a first-order lag ``tau``: ``q + tau qdot`` follows the integrated
command ``q_ref`` (kept just inside the joint limits, like the software limits
of the robot's joint controllers). A MuJoCo ``velocity`` actuator per joint
(the joint's velocity loop, time constant ``tau / 5`` at the joint's inertia
at home, its gain raised where the posture's inertia would leave the servo
under-damped: ``ZETA_MIN``) tracks the setpoint ``(q_ref - q) / tau`` against
gravity and the arm's dynamics; gravity leaves a small steady following error.
A URDF arm's motors have its torque limits (``effort``: the Panda's 87 and
12 N m): where a motor meets its limit and the command would widen the servo's
error, ``q_ref`` waits for the joint (anti-windup), so the servo's state stays
the ``q + tau qdot`` the controllers model instead of running ahead of the arm.
Without that, full-speed command reversals (an NMPC's bang-bang plans) wound
the reference up while the Panda's shoulder was torque-bound, and the joints
then caught up at several times the commanded speed (``tests/test_plant_mujoco.py``).
:class:`MujocoPlant` has the interface of :class:`rhnc.online.loop.KinematicPlant`.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from rhnc.arms.dh import dh_transform
from rhnc.errors import InputError
from rhnc.plants.mjcf import urdf_model

__all__ = ["arm_mjcf", "MujocoPlant"]

_WIDE = 1e3  # stands for an infinite bound of a one-sided tendon range [rad]
ZETA_MIN = 0.7  # the servo's damping ratio the velocity loops' gains keep at every posture (5% overshoot)


def _quat(R: np.ndarray) -> np.ndarray:
    import mujoco

    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, float).ravel())
    return q


def _fmt(v) -> str:
    return " ".join(f"{x:.12g}" for x in np.ravel(v))


def _link_offset(chain, i: int) -> np.ndarray:
    """``Rz(offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``: the fixed part of link ``i``."""
    return dh_transform(np.float64(chain.offset[i]), chain.d[i], chain.a[i], chain.alpha[i])


def _dh_model(arm):
    """``(chain, ee_links, link_masses, link_radii)`` of an arm with a DH table (its ``dh``): the iCub, and the
    planar arm as the 2-link chain ``a = (l1, l2)`` in the horizontal plane (gravity along -z loads no joint)."""
    if getattr(arm, "dh", None) is None:
        raise InputError(f"no MuJoCo model for the arm {arm.name!r}")
    return arm.dh, arm.ee_links, arm.link_masses, arm.link_radii


def arm_mjcf(arm, *, timestep: float = 0.001, armature: float = 0.01, gravity_compensation: bool = False) -> str:
    """MJCF text of an arm from its DH table (see :func:`_dh_model`), limits and ``coupled_constraints``.

    The end effector is the site ``ee`` (origin of DH frame ``ee_links``);
    every body feels gravity ``(0, 0, -9.81)`` (z up in the root frame),
    cancelled at the joints with ``gravity_compensation`` (``gravcomp``).
    """
    chain, ee_links, masses, radii = _dh_model(arm)
    n = arm.n_joints
    base = np.asarray(chain.base, float)
    lines = [
        '<mujoco model="%s">' % arm.name,
        '  <compiler angle="radian" autolimits="true"/>',
        f'  <option timestep="{timestep:.9g}" gravity="0 0 -9.81" integrator="implicitfast"/>',
        '  <default><geom contype="0" conaffinity="0" rgba="0.7 0.7 0.75 1"/></default>',
        "  <worldbody>",
    ]
    pos, quat = base[:3, 3], _quat(base[:3, :3])
    for i in range(n):
        indent = "  " * (i + 2)
        lines.append(
            f'{indent}<body name="link{i}" pos="{_fmt(pos)}" quat="{_fmt(quat)}" '
            f'gravcomp="{int(gravity_compensation)}">'
        )
        lines.append(
            f'{indent}  <joint name="j{i}" type="hinge" axis="0 0 1" range="{arm.q_min[i]:.12g} {arm.q_max[i]:.12g}" '
            f'armature="{armature:.6g}"/>'
        )
        off = _link_offset(chain, i)
        tip = off[:3, 3]
        m, r = float(masses[i]), float(radii[i])
        if np.linalg.norm(tip) > 1e-6:
            lines.append(f'{indent}  <geom type="capsule" fromto="0 0 0 {_fmt(tip)}" size="{r:.6g}" mass="{m:.6g}"/>')
        else:
            lines.append(f'{indent}  <geom type="sphere" size="{r:.6g}" mass="{m:.6g}"/>')
        if i + 1 == ee_links:
            lines.append(f'{indent}  <site name="ee" pos="{_fmt(tip)}" size="0.008" rgba="0.9 0.2 0.2 1"/>')
        pos, quat = tip, _quat(off[:3, :3])
    lines += ["  " * (i + 2 - k) + "</body>" for k in range(n)]
    lines.append("  </worldbody>")
    coupled = arm.coupled_constraints
    if coupled is not None:
        lines.append("  <tendon>")
        for k, (row, lo, hi) in enumerate(zip(*coupled)):
            lo, hi = max(lo, -_WIDE), min(hi, _WIDE)
            terms = "".join(f'<joint joint="j{j}" coef="{c:.12g}"/>' for j, c in enumerate(row) if c != 0)
            lines.append(f'    <fixed name="coupled{k}" range="{lo:.12g} {hi:.12g}">{terms}</fixed>')
        lines.append("  </tendon>")
    lines.append("  <actuator>")
    lines += [f'    <velocity name="vel{i}" joint="j{i}" kv="1"/>' for i in range(n)]
    lines += ["  </actuator>", "</mujoco>"]
    return "\n".join(lines) + "\n"


class MujocoPlant:
    """The arm simulated by MuJoCo, its joints driven by velocity loops (interface of ``KinematicPlant``).

    Parameters
    ----------
    arm
        A DH arm (see :func:`arm_mjcf`) or a URDF arm (its own file, see :func:`rhnc.plants.mjcf.urdf_model`).
    dt
        Control period [s]; the physics runs ``round(dt / timestep)`` steps per period.
    tau
        Lag of the velocity servos [s] (at least five physics steps).
    delay
        Transport delay of the commands [control steps].
    gravity_compensation
        Cancel gravity in the joint loops (MuJoCo's ``gravcomp``); off by
        default, so the loops carry the arm's weight.
    soft_limit
        The integrated reference stays this far [rad] inside the joint limits
        (the software limits of the robot's joint controllers), so that the
        loop's following error does not press a joint on its stop.

    Attributes
    ----------
    violations
        Control steps during which a joint left its limits or a coupled
        constraint was broken (checked at every physics step).
    """

    def __init__(
        self,
        arm,
        dt: float,
        tau: float,
        delay: int,
        *,
        timestep: float = 0.001,
        gravity_compensation: bool = False,
        soft_limit: float = np.radians(0.5),
    ):
        import mujoco

        self._mj = mujoco
        self.arm, self.dt, self.delay = arm, dt, delay
        self._ref_lo, self._ref_hi = arm.q_min + soft_limit, arm.q_max - soft_limit
        self.substeps = max(1, int(round(dt / timestep)))
        if arm.kind == "urdf":  # the robot's own file
            self.model, base = urdf_model(arm, timestep=dt / self.substeps, gravity_compensation=gravity_compensation)
        else:
            self.model, base = (
                mujoco.MjModel.from_xml_string(
                    arm_mjcf(arm, timestep=dt / self.substeps, gravity_compensation=gravity_compensation)
                ),
                0,
            )
        self.data = mujoco.MjData(self.model)
        mujoco.mj_kinematics(self.model, self.data)
        # the arm's base frame in MuJoCo's world (the identity but for a URDF's base link below its root)
        self._base_R, self._base_p = self.data.xmat[base].reshape(3, 3).copy(), self.data.xpos[base].copy()
        self._ee = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "ee")
        self.tau = max(tau, 5.0 * dt / self.substeps)
        self._set_gains(5.0 / self.tau)
        coupled = arm.coupled_constraints
        self._coupled = coupled if coupled is not None else (np.zeros((0, arm.n_joints)), np.zeros(0), np.zeros(0))
        self.reset(arm.q_home)

    def _set_gains(self, bandwidth: float) -> None:
        """Velocity loops ``kv = I bandwidth`` with ``I`` the joint's inertia at home (armature included)."""
        mj, m, d = self._mj, self.model, self.data
        d.qpos[:] = self.arm.q_home
        mj.mj_forward(m, d)
        self._kv_home = self._inertia() * bandwidth
        self._set_kv(self._kv_home)

    def _inertia(self) -> np.ndarray:
        """The diagonal of the joint-space inertia matrix at the state of the last ``mj_forward`` or step."""
        m, d = self.model, self.data
        inertia, e, Me = np.empty(m.nv), np.zeros(m.nv), np.zeros(m.nv)
        for i in range(m.nv):  # diag(M) by products (mj_mulM's signature is the same across MuJoCo versions)
            e[:] = 0.0
            e[i] = 1.0
            self._mj.mj_mulM(m, d, Me, e)
            inertia[i] = Me[i]
        return inertia

    def _set_kv(self, kv: np.ndarray) -> None:
        self.model.actuator_gainprm[:, 0], self.model.actuator_biasprm[:, 2] = kv, -kv

    def _schedule_gains(self) -> None:
        """Keep each loop damped at the posture's inertia: ``kv = max(kv_home, 4 zeta^2 I(q) / tau)``.

        The velocity loop (time constant ``T = I / kv``) inside the servo's ``(q_ref - q) / tau`` is a second-order
        loop of damping ratio ``zeta = sqrt(tau / T) / 2``: ``sqrt(5) / 2`` at home, below ``ZETA_MIN`` where the
        joint's inertia exceeds ``5 / (4 ZETA_MIN^2) = 2.55`` times its home value. There the gain follows the
        inertia. The iCub's inertias stay within 1.5 times home over its joint set (the home gains hold
        everywhere); the Panda's first joint's reaches 6.8 times (an under-damped servo, 20% overshoot).
        """
        self._set_kv(np.maximum(self._kv_home, 4.0 * ZETA_MIN**2 * self._inertia() / self.tau))

    def reset(self, q0: np.ndarray) -> None:
        """Start at rest at ``q0``."""
        mj = self._mj
        mj.mj_resetData(self.model, self.data)
        self.data.qpos[:] = q0
        self.q_ref = np.clip(q0, self._ref_lo, self._ref_hi)
        mj.mj_forward(self.model, self.data)
        self.queue: deque = deque(np.zeros(len(q0)) for _ in range(self.delay))
        self.violations = 0

    @property
    def q(self) -> np.ndarray:
        return self.data.qpos.copy()

    @property
    def qd(self) -> np.ndarray:
        return self.data.qvel.copy()

    def step(self, command: np.ndarray, duration: float | None = None) -> None:
        """Apply one joint velocity command (after the delay) for one period, or for ``duration`` [s] (a
        jittered period: the nearest whole number of physics steps, at least one)."""
        self.queue.append(np.asarray(command, float))
        c = self.queue.popleft()
        h = self.dt / self.substeps
        C, lo, hi = self._coupled
        broken = False
        m, d = self.model, self.data
        self._schedule_gains()
        # the loop's constants out of it (the substeps' Python dominates a MuJoCo run's time, not mj_step)
        limited, (lo_f, hi_f) = m.jnt_actfrclimited.astype(bool), m.jnt_actfrcrange.T - [[-1e-9], [1e-9]]
        q_lo, q_hi, g_lo, g_hi, hc = self.arm.q_min - 1e-9, self.arm.q_max + 1e-9, lo - 1e-9, hi + 1e-9, h * c
        for _ in range(self.substeps if duration is None else max(1, round(duration / h))):
            # anti-windup: where a joint's motor is at its torque limit (a URDF's effort) and the command would
            # widen the servo's error, the reference waits for the joint
            lag = self.q_ref - d.qpos - self.tau * d.qvel
            f = d.qfrc_actuator
            held = limited & ((f >= hi_f) | (f <= lo_f)) & (c * lag > 0)
            self.q_ref = np.minimum(np.maximum(self.q_ref + np.where(held, 0.0, hc), self._ref_lo), self._ref_hi)
            d.ctrl[:] = (self.q_ref - d.qpos) / self.tau
            self._mj.mj_step(m, d)
            q = d.qpos
            broken = broken or bool((q < q_lo).any() or (q > q_hi).any())
            if len(C) and not broken:
                g = C @ q
                broken = bool((g < g_lo).any() or (g > g_hi).any())
        self.violations += broken

    def in_flight(self) -> np.ndarray:
        """Sum of the commands issued but not yet applied."""
        return np.sum(list(self.queue), axis=0) if self.queue else np.zeros(self.arm.n_joints)

    def ee_position(self) -> np.ndarray:
        """End-effector position ``(3,)`` in the arm's base frame, as MuJoCo computes it (z = 0 for the planar arm)."""
        self._mj.mj_kinematics(self.model, self.data)
        return self._base_R.T @ (self.data.site_xpos[self._ee] - self._base_p)

    def ee_jacobian(self) -> np.ndarray:
        """Position Jacobian ``(3, n_joints)`` of the end-effector site, as MuJoCo computes it."""
        mj = self._mj
        mj.mj_kinematics(self.model, self.data)
        mj.mj_comPos(self.model, self.data)
        jacp = np.zeros((3, self.model.nv))
        mj.mj_jacSite(self.model, self.data, jacp, None, self._ee)
        return self._base_R.T @ jacp
