"""Kinematics of the C step: forward kinematics, position Jacobian and the nearest reachable point.

The planar arm in closed form, any other (the iCub's DH chain, a URDF arm) from its serial chain ``arm.chain``
written out by :mod:`rhnc.export.cstep.chain`.
"""

from __future__ import annotations

import math

import numpy as np

from rhnc.arms.chain import SerialChain
from rhnc.errors import InputError
from rhnc.export.cstep.chain import chain_fk_source, chain_jacobian_source
from rhnc.export.cstep.literals import lit

__all__ = ["fk_source", "jacobian_source", "project_source", "step_supported"]


def step_supported(arm) -> bool:
    """Whether the C step covers ``arm``'s kinematics: the planar arm, or an arm with a serial chain whose end
    effector is a point in 3-D (the iCub, a URDF arm)."""
    return arm.kind == "planar" or (isinstance(getattr(arm, "chain", None), SerialChain) and arm.nc == 3)


def fk_source(arm, name: str, T: str) -> str:
    """``static void <name>_fk(const T q[NJ], T p[NC])``: the end-effector position."""
    f = "f" if T == "float" else ""
    if arm.kind == "planar":
        return f"""static void {name}_fk(const {T} q[NJ], {T} p[NC])
{{
    const {T} a = q[0], b = q[0] + q[1];
    p[0] = {lit(arm.l1, T)} * cos{f}(a) + {lit(arm.l2, T)} * cos{f}(b);
    p[1] = {lit(arm.l1, T)} * sin{f}(a) + {lit(arm.l2, T)} * sin{f}(b);
}}"""
    if not step_supported(arm):
        raise InputError(
            f"the C step supports the planar arm and serial chains in 3-D (the iCub, URDF arms); arm "
            f"{getattr(arm, 'name', arm.kind)!r} is none of them"
        )
    return chain_fk_source(arm, name, T)


def jacobian_source(arm, name: str, T: str, storage: str = "static") -> str:
    """``static void <name>_jac(const T q[NJ], T J[NC][NJ], T p[NC])``: the position Jacobian (``arm.jacob0``) and,
    from the same walk along the chain, the end-effector position (what ``<name>_fk`` computes); ``storage``
    replaces ``static`` (a caller that wants it inlined)."""
    f = "f" if T == "float" else ""
    if arm.kind == "planar":
        l1, l2 = lit(arm.l1, T), lit(arm.l2, T)
        return f"""{storage} void {name}_jac(const {T} q[NJ], {T} J[NC][NJ], {T} p[NC])
{{
    const {T} a = q[0], b = q[0] + q[1];
    const {T} s1 = sin{f}(a), c1 = cos{f}(a), s12 = sin{f}(b), c12 = cos{f}(b);
    p[0] = {l1} * c1 + {l2} * c12;
    p[1] = {l1} * s1 + {l2} * s12;
    J[0][0] = -{l1} * s1 - {l2} * s12;
    J[0][1] = -{l2} * s12;
    J[1][0] = {l1} * c1 + {l2} * c12;
    J[1][1] = {l2} * c12;
}}"""
    return chain_jacobian_source(arm, name, T, storage)


def project_source(arm, name: str, T: str) -> str:
    """``static void <name>_project(const T p[NC], T out[NC])``: the nearest reachable point (see the module)."""
    f = "f" if T == "float" else ""
    pi, two_pi = lit(math.pi, T), lit(2 * math.pi, T)
    if arm.kind != "planar":
        return f"""/* a 3-D chain: the estimate itself (inside the workspace ball the NumPy loop returns it too; outside it searches,
 * returning it whenever it is reachable: see {name}_step.h). */
static void {name}_project(const {T} p[NC], {T} out[NC])
{{
    int i;
    for (i = 0; i < NC; ++i) {{
        out[i] = p[i];
    }}
}}"""
    l1, l2 = float(arm.l1), float(arm.l2)
    (a_lo, e_lo), (a_hi, e_hi) = np.asarray(arm.q_min, float), np.asarray(arm.q_max, float)
    beta = [float(arm._beta(e)) for e in (e_lo, e_hi)]
    reach = [float(arm._reach(e)) for e in (e_lo, e_hi)]
    return f"""/* Python's float modulo (the result has the divisor's sign) */
static {T} {name}_pymod({T} x, {T} y)
{{
    {T} r = fmod{f}(x, y);
    if (r != {lit(0.0, T)}) {{
        if ((y < {lit(0.0, T)}) != (r < {lit(0.0, T)})) {{
            r += y;
        }}
    }} else {{
        r = copysign{f}({lit(0.0, T)}, y);
    }}
    return r;
}}

/* nearest point to p on the arc of angles [lo, hi] of the circle (c, radius); its squared distance to p */
static {T} {name}_arc(const {T} p[2], {T} c0, {T} c1, {T} radius, {T} lo, {T} hi, {T} out[2])
{{
    const {T} mid = {lit(0.5, T)} * (lo + hi);
    {T} ang = atan2{f}(p[1] - c1, p[0] - c0);
    ang = mid + {name}_pymod(ang - mid + {pi}, {two_pi}) - {pi};
    if (ang < lo || ang > hi) {{
        const {T} e0 = c0 + radius * cos{f}(lo), e1 = c1 + radius * sin{f}(lo);
        const {T} f0 = c0 + radius * cos{f}(hi), f1 = c1 + radius * sin{f}(hi);
        const {T} de = (e0 - p[0]) * (e0 - p[0]) + (e1 - p[1]) * (e1 - p[1]);
        const {T} df = (f0 - p[0]) * (f0 - p[0]) + (f1 - p[1]) * (f1 - p[1]);
        if (df < de) {{
            out[0] = f0;
            out[1] = f1;
            return df;
        }}
        out[0] = e0;
        out[1] = e1;
        return de;
    }}
    out[0] = c0 + radius * cos{f}(ang);
    out[1] = c1 + radius * sin{f}(ang);
    return (out[0] - p[0]) * (out[0] - p[0]) + (out[1] - p[1]) * (out[1] - p[1]);
}}

/* rhnc.arms.planar.PlanarArm.project_reachable: p when the elbow-up solution is within the limits, else the
 * nearest of the four boundary arcs (images of the joint box's edges) */
static void {name}_project(const {T} p[NC], {T} out[NC])
{{
    const {T} r2 = p[0] * p[0] + p[1] * p[1];
    const {T} c2 = (r2 - {lit(l1 * l1, T)} - {lit(l2 * l2, T)}) / {lit(2 * l1 * l2, T)};
    {T} best = {lit(0.0, T)}, cand[2], d;
    int k;
    out[0] = p[0];
    out[1] = p[1];
    if (c2 >= {lit(-1.0, T)} && c2 <= {lit(1.0, T)}) {{
        const {T} q2 = acos{f}(c2);
        {T} q1 = atan2{f}(p[1], p[0]) - atan2{f}({lit(l2, T)} * sin{f}(q2), {lit(l1, T)} + {lit(l2, T)} * cos{f}(q2));
        q1 = {name}_pymod(q1 + {pi}, {two_pi}) - {pi};
        if (q1 >= {lit(a_lo - 1e-12, T)} && q1 <= {lit(a_hi + 1e-12, T)} && q2 >= {lit(e_lo - 1e-12, T)}
            && q2 <= {lit(e_hi + 1e-12, T)}) {{
            out[0] = p[0];
            out[1] = p[1];
            return;
        }}
    }}
    for (k = 0; k < 4; ++k) {{
        switch (k) {{
        case 0: /* shoulder at its lower limit: the hand circles the elbow */
            d = {name}_arc(p, {lit(l1 * math.cos(a_lo), T)}, {lit(l1 * math.sin(a_lo), T)}, {lit(l2, T)},
                           {lit(a_lo + e_lo, T)}, {lit(a_lo + e_hi, T)}, cand);
            break;
        case 1:
            d = {name}_arc(p, {lit(l1 * math.cos(a_hi), T)}, {lit(l1 * math.sin(a_hi), T)}, {lit(l2, T)},
                           {lit(a_hi + e_lo, T)}, {lit(a_hi + e_hi, T)}, cand);
            break;
        case 2: /* elbow at its lower limit: the hand circles the base */
            d = {name}_arc(p, {lit(0.0, T)}, {lit(0.0, T)}, {lit(reach[0], T)}, {lit(a_lo + beta[0], T)},
                           {lit(a_hi + beta[0], T)}, cand);
            break;
        default:
            d = {name}_arc(p, {lit(0.0, T)}, {lit(0.0, T)}, {lit(reach[1], T)}, {lit(a_lo + beta[1], T)},
                           {lit(a_hi + beta[1], T)}, cand);
            break;
        }}
        if (k == 0 || d < best) {{
            best = d;
            out[0] = cand[0];
            out[1] = cand[1];
        }}
    }}
}}"""
