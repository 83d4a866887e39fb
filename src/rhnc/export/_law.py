"""What the exports need of a residual controller's law (``policy.residual = "dls"``): the arm's kinematics as
data, and the JSON description a consumer evaluates the law from (:mod:`rhnc.policy.residual`)."""

from __future__ import annotations

import numpy as np

from rhnc.arms.dh import dh_transform
from rhnc.factory import arm_for
from rhnc.problems.factory import layout_for

__all__ = ["KINEMATICS_FORMULA", "LAW_FORMULA", "kinematic_links", "law_document"]

KINEMATICS_FORMULA = (
    "T = base; for each joint i: F_i = T pre_i (joint i's frame: its axis z_i = F_i[:3, :3] axis_i, its origin "
    "o_i = F_i[:3, 3]); T = F_i M_i(q_i + offset_i) post_i with M_i the rotation by that angle about axis_i "
    "(revolute) or the translation by it along axis_i (prismatic); p = (T tool)[:3, 3], the end effector; column i "
    "of the position Jacobian J = z_i x (p - o_i) (revolute) or z_i (prismatic), zero for the joints past the "
    "list; p and J keep their first nc rows"
)
LAW_FORMULA = (
    "v = gain e + w; u_law = J^T (J J^T + damping^2 I)^-1 v (J at q); z = q + lag_qd qd (qd = 0 without a servo "
    "lag); hi = (q_hi - z) / gain_u; lo = min((q_lo - z) / gain_u, hi); u_law = clip(clip(u_law, lo, hi), -u_max, "
    "u_max); g = sqrt(|e|^2 / (|e|^2 + gate^2)) (1 when gate = 0); with gate_space 'task' and gate > 0, u_net = u_net "
    "- (1 - g) J^T (J J^T + damping^2 I)^-1 J u_net, then g = 1 (the gate on u_net's task-space part only); u = "
    "clip(u_law + scale g u_net, -u_max, u_max) with u_net the network's output U tanh(.) (see formula); q, qd, e, "
    "w the slices of the state given in 'state'"
)


def kinematic_links(arm) -> tuple[np.ndarray, list, np.ndarray, np.ndarray]:
    """The arm's kinematics as the runtime evaluates them (``arm.jacob0``): ``(base, links, offsets, tool)``, each
    link ``(pre, kind, axis, post)`` (see :data:`KINEMATICS_FORMULA`). A DH arm from its DH table
    (``Rz(q_i + offset_i)``, then ``Tz(d) Tx(a) Rx(alpha)``: the angle summed as the table does, which a serial
    chain's constant ``Rz(offset_i)`` rounds differently for huge ``q_i``), any other from its serial chain."""
    eye = np.eye(4)
    if hasattr(arm, "dh"):
        dh, k = arm.dh, arm.ee_links
        post = [dh_transform(np.float64(0.0), dh.d[i], dh.a[i], dh.alpha[i]) for i in range(k)]
        links = [(eye, "revolute", np.array([0.0, 0.0, 1.0]), post[i]) for i in range(k)]
        offsets = np.zeros(arm.n_joints)
        offsets[:k] = dh.offset[:k]
        return np.asarray(dh.base, float), links, offsets, eye
    ch = arm.chain
    links = [(ch.origins[i], ch.kinds[i], ch.axes[i], eye) for i in range(ch.n)]
    return np.asarray(ch.base, float), links, np.zeros(arm.n_joints), np.asarray(ch.tool, float)


def law_document(ctrl, arm=None) -> dict | None:
    """The ``residual`` entry of the JSON export (``None`` for a plain controller): the law's numbers
    (:meth:`rhnc.policy.residual.ResidualOutput.parameters`), the state slices it reads, the arm's kinematics and
    both formulas, enough to evaluate the command without rhnc (``arm`` defaults to the config's)."""
    if ctrl.residual is None:
        return None
    arm = arm_for(ctrl.config) if arm is None else arm
    layout = layout_for(ctrl.config)
    base, links, offsets, tool = kinematic_links(arm)
    slices = {k: layout.slice(k) for k in layout.names}
    return {
        "kind": ctrl.config.policy.residual,
        "formula": LAW_FORMULA,
        **ctrl.residual.parameters(),
        "state": {k: [sl.start, sl.stop] for k, sl in slices.items()},
        "kinematics": {
            "formula": KINEMATICS_FORMULA,
            "nc": arm.nc,
            "base": base.tolist(),
            "joints": [
                {
                    "pre": pre.tolist(),
                    "kind": kind,
                    "axis": np.asarray(axis, float).tolist(),
                    "offset": float(off),
                    "post": post.tolist(),
                }
                for (pre, kind, axis, post), off in zip(links, offsets)
            ],
            "tool": tool.tolist(),
        },
    }
