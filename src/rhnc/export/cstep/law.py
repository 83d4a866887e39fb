"""The damped-least-squares law of a residual controller in C (``policy.residual = "dls"``, :mod:`rhnc.policy.residual`).

A residual controller's command is ``clip(u_law(x) + rho g(e) U tanh(net(x)), -U, U)``: the network alone is not
the controller. :func:`law_source` writes its calls around the network (``<name>_network``): ``<name>_control(x, u)``
computes the position Jacobian at ``q`` (the C step's own kinematics,
:func:`rhnc.export.cstep.kinematics.jacobian_source`: for the iCub the seven angles' cosines and sines in one
vectorised loop, :mod:`rhnc.export.c_trig`, and the serial chain's products, constants folded) and calls
``<name>_control_jac(x, J, u)``, which the whole step of :mod:`rhnc.export.cstep` calls with the Jacobian it has from
the walk along the chain that gives it the end effector (one walk per step). Both return the residual's command as
:class:`rhnc.policy.residual.ResidualOutput` does. The law: ``J J^T + lambda^2 I`` (``nc x nc``, SPD since
``lambda > 0``) solved in closed form, its adjugate over its determinant (one division, no square root:
:func:`_adjugate_solve`), ``J^T y``, the gate and the two clips, before the network in program order so that the
processor overlaps the law's chain of dependent operations with the network's independent ones. In float the
solve amplifies rounding by the conditioning of ``J J^T + lambda^2 I``, as the Cholesky solve it replaced did.

What the law costs (``-O3 -march=native``, float, the iCub, random weights, one harness timing each piece in turn,
medians of 3000 passes of 32 calls): the network alone 0.29 us, with the law 0.39 us (before: 0.31 and 0.46 us;
the two generators' calls interleaved in one harness: 451 -> 388 ns, the Panda's 446 -> 359 ns, in double
816 -> 783 and 800 -> 739 ns; at ``-O2`` unchanged, 887 -> 886 ns).
The Jacobian (the cosines and sines, then the walk along the chain) 44 ns, was 72 ns: 16 of it the cosines and
sines read in place (:mod:`rhnc.export.c_trig`), 7 the fixed rotations' near-zero and near-one entries made exact
(:mod:`rhnc.export.cstep.chain`); the solve and the clips 32 ns, was 40 ns with the Cholesky factor's three square
roots and divisions in a row. Tried and not kept: the network's cosines shared with the Jacobian's (394 against
388 ns), the network first in program order (407 ns), ``J J^T`` summed in two interleaved chains with the
division moved after ``J^T y`` (385 ns: within noise). ``bench_c_floor.py`` (``with law``) measures the call
itself.

:func:`network_sources` and :func:`export_network` are :func:`rhnc.export.c.c_sources` and
:func:`rhnc.export.c.export_c` with the law when the controller has one (``rhnc.export.export_c`` is
:func:`export_network`); the generator of the network cannot import this module itself (the step package imports
it), hence the hook.
"""

from __future__ import annotations

from pathlib import Path

from rhnc.export._layout import bound
from rhnc.export.c import c_sources, write_files
from rhnc.export.cstep.kinematics import jacobian_source
from rhnc.export.cstep.literals import arr, lit
from rhnc.factory import arm_for

__all__ = ["export_network", "law_declaration", "law_source", "law_words", "network_sources"]


def law_words(ctrl) -> str:
    """What the generated header says of the law (its formula and numbers)."""
    p = ctrl.residual.parameters()
    gate = f"sqrt(|e|^2 / (|e|^2 + {p['gate']:g}^2))" if p["gate"] > 0 else "1"
    if p["gate"] > 0 and p["gate_space"] == "task":
        gate += ",\n *           g on u_net's task part J^T (J J^T + lambda^2 I)^-1 J u_net only (its null-space part whole)"
    return (
        f"then the residual on the damped-least-squares pseudo-inverse law (rhnc.policy.residual), with the arm's\n"
        f" * position Jacobian J at q computed here:\n"
        f" *   u_law = J^T (J J^T + {p['damping']:g}^2 I)^-1 ({p['gain']:g} e + w), clipped to the joint bounds of the next step\n"
        f" *           and to +-U_law; u = clip(u_law + {p['scale']:g} g(e) u_net, -U_law, U_law), g(e) = {gate},\n"
        f" *   U_law = {{{', '.join(repr(v) for v in p['u_max'])}}}, u_net the network's U tanh(.) above.\n"
        f" * A finite state whose law overflows (an error |e| near the type's range) is treated as non-finite"
    )


def law_declaration(ctrl, arm, name: str, T: str) -> str:
    """The header's declaration of ``<name>_control_jac``, the controller's call with the Jacobian given."""
    up = name.upper()
    return (
        f"/* the same with the position Jacobian J at q = x[0 .. {arm.n_joints - 1}] given (as <name>_jac computes "
        f"it: the C step, which\n * has it from the walk along the chain that gives the end effector) */\n"
        f"int {name}_control_jac(const {T} x[{up}_N], const {T} J[{arm.nc}][{arm.n_joints}], {T} u[{up}_M]);"
    )


def law_source(ctrl, arm, name: str, T: str) -> str:
    """The C definitions of a residual controller's calls (``T`` ``"double"`` or ``"float"``), after the network's
    ``static int <name>_network(const T x[N], T u[M])`` (:mod:`rhnc.export.c`):

    * ``static void <name>_law_pre(x, J, ul, &g)``: the law clipped, ``ul``, and the gate ``g`` from the state and
      the Jacobian; called before the network, so that the processor overlaps the law's chain of dependent
      operations (the solve, the divisions) with the network's independent ones;
    * ``int <name>_control_jac(x, J, u)``: the network, then ``u = clip(ul + rho g u_net, -U, U)``; 1 (and the zero
      command) for a non-finite state or command, else 0;
    * ``int <name>_control(x, u)``: the Jacobian at ``q`` (:func:`rhnc.export.cstep.kinematics.jacobian_source`),
      then ``<name>_control_jac``."""
    res, up = ctrl.residual, name.upper()
    p = res.parameters()
    f = "f" if T == "float" else ""
    nq, nc = arm.n_joints, arm.nc
    n = ctrl.n
    e0, w0 = n - 2 * nc, n - nc  # rhnc.problems.layout.JointLayout.split
    z = f"x[j] + {lit(p['lag_qd'], T)} * x[NJ + j]" if p["lag_qd"] else "x[j]"
    gate = (
        f"""
    *gate = sqrt{f}(e2 / (e2 + {lit(p["gate"] ** 2, T)}));"""
        if p["gate"] > 0
        else f"""
    *gate = {lit(1.0, T)};
    (void)e2;"""
    )
    zero = lit(0.0, T)
    task = p["gate"] > 0 and p["gate_space"] == "task"
    keep_arg, keep_decl, keep_pass, project = "", "", "", ""
    if task:  # only the part J^# J u_net of the residual that moves the end effector is gated
        keep_arg, keep_decl, keep_pass = f", {T} Ai[NC][NC]", ", Ai[NC][NC]", ", Ai"
        project = f"""
    {{ /* u_net -= (1 - g) J^T A^-1 J u_net, then g = 1: the gate on the task-space part only */
        {T} t[NC], r[NC];
        int i, k;
        for (i = 0; i < NC; ++i) {{
            t[i] = {zero};
            for (j = 0; j < NJ; ++j) {{
                t[i] += J[i][j] * u[j];
            }}
        }}
        for (i = 0; i < NC; ++i) {{
            r[i] = {zero};
            for (k = 0; k < NC; ++k) {{
                r[i] += Ai[i][k] * t[k];
            }}
            r[i] *= {lit(1.0, T)} - g;
        }}
        for (j = 0; j < NJ; ++j) {{
            for (i = 0; i < NC; ++i) {{
                u[j] -= J[i][j] * r[i];
            }}
        }}
        g = {lit(1.0, T)};
    }}"""
    return f"""/* The residual's damped-least-squares law (rhnc.policy.residual.ResidualOutput) and the arm's kinematics. */
#define NJ {nq}
#define NC {nc}
/* the Jacobian and the law inlined into their caller, no call and no J through memory between them (the iCub's
 * call in float, -march=native: 387 -> 380 ns timing the pieces in turn; within noise in bench_c_floor.py) */
#ifdef __GNUC__
#define {up}_INLINE inline __attribute__((always_inline))
#else
#define {up}_INLINE inline
#endif

{jacobian_source(arm, name, T, f"static {up}_INLINE")}

/* the law's joint bounds q_max - margin, q_min + margin [rad] and command bounds U_law [rad/s] */
static const {T} {name}_QHI[NJ] = {arr(p["q_hi"], T)};
static const {T} {name}_QLO[NJ] = {arr(p["q_lo"], T)};
static const {T} {name}_UL[NJ] = {arr(bound(p["u_max"], T), T)};

/* the law u_law(x), clipped, and the gate g(e), from x and the Jacobian J at q */
static {up}_INLINE void {name}_law_pre(const {T} x[{up}_N], const {T} J[NC][NJ], {T} ul[NJ], {T} *gate{keep_arg})
{{
    {T} A[NC][NC], y[NC], e2 = {zero}, s;
    int i, j, k;
    for (i = 0; i < NC; ++i) {{ /* y = k e + w, A = J J^T + lambda^2 I (lower triangle) */
        const {T} e = x[{e0} + i];
        y[i] = {lit(p["gain"], T)} * e + x[{w0} + i];
        e2 += e * e;
        for (k = 0; k <= i; ++k) {{
            s = i == k ? {lit(p["damping"] ** 2, T)} : {zero};
            for (j = 0; j < NJ; ++j) {{
                s += J[i][j] * J[k][j];
            }}
            A[i][k] = s;
        }}
    }}
{_adjugate_solve(nc, T, task)}{gate}
    for (j = 0; j < NJ; ++j) {{
        const {T} z = {z}; /* where the servo's lag carries joint j on its own */
        const {T} hi = ({name}_QHI[j] - z) * {lit(1.0 / p["gain_u"], T)}; /* / gain_u */
        {T} lo = ({name}_QLO[j] - z) * {lit(1.0 / p["gain_u"], T)}, v = {zero};
        for (i = 0; i < NC; ++i) {{
            v += J[i][j] * y[i];
        }}
        lo = lo < hi ? lo : hi;
        v = v < lo ? lo : (v > hi ? hi : v);
        ul[j] = v < -{name}_UL[j] ? -{name}_UL[j] : (v > {name}_UL[j] ? {name}_UL[j] : v);
    }}
}}

int {name}_control_jac(const {T} x[{up}_N], const {T} J[NC][NJ], {T} u[{up}_M])
{{
    {T} ul[NJ], g{keep_decl};
    int j, bad = 0;
    {name}_law_pre(x, J, ul, &g{keep_pass});
    if ({name}_network(x, u)) {{
        return 1;
    }}{project}
    for (j = 0; j < NJ; ++j) {{ /* u = clip(u_law + rho g u_net, -U_law, U_law) */
        const {T} v = ul[j] + {lit(p["scale"], T)} * g * u[j];
        u[j] = v < -{name}_UL[j] ? -{name}_UL[j] : (v > {name}_UL[j] ? {name}_UL[j] : v);
        bad |= !isfinite(u[j]);
    }}
    if (bad) {{ /* a finite state whose law overflows */
        for (j = 0; j < NJ; ++j) {{
            u[j] = {zero};
        }}
        return 1;
    }}
    return 0;
}}

int {name}_control(const {T} x[{up}_N], {T} u[{up}_M])
{{
    {T} J[NC][NJ], p[NC];
    {name}_jac(x, J, p); /* at q = x[0 .. NJ-1]; the end effector p is not needed */
    return {name}_control_jac(x, (const {T}(*)[NJ])J, u);
}}
#undef NJ
#undef NC
#undef {up}_INLINE"""


def _adjugate_solve(nc: int, T: str, keep: bool = False) -> str:
    """C that overwrites ``y`` with ``A^-1 y`` for the ``nc x nc`` (2 or 3) symmetric ``A`` given by its lower
    triangle: the adjugate (the cofactors, each a difference of two products) over the determinant, one division
    and no square root, so the law's chain of dependent operations is short (the Cholesky factor it replaced took a
    square root and a division per row, one after the other). ``keep``: also ``Ai = A^-1`` (whole), for the
    residual's projection."""
    if nc not in (2, 3):
        raise ValueError(f"the law's closed-form solve is written for 2 or 3 task coordinates, got {nc}")

    def a(i: int, j: int) -> str:
        return f"A[{max(i, j)}][{min(i, j)}]"

    if nc == 2:
        cof = {(0, 0): a(1, 1), (1, 0): f"-{a(1, 0)}", (1, 1): a(0, 0)}
    else:  # cofactor (i, j) of a symmetric 3 x 3: the minor without row i and column j, signed
        cof = {}
        for i in range(3):
            for j in range(i + 1):
                r, c = [k for k in range(3) if k != i], [k for k in range(3) if k != j]
                first, second = f"{a(r[0], c[0])} * {a(r[1], c[1])}", f"{a(r[0], c[1])} * {a(r[1], c[0])}"
                cof[i, j] = f"{first} - {second}" if (i + j) % 2 == 0 else f"{second} - {first}"
    det = " + ".join(f"{a(0, j)} * c{j}0" if j else "A[0][0] * c00" for j in range(nc))
    v = ", ".join(f"v{i} = y[{i}]" for i in range(nc))
    rows = "\n".join(
        f"        y[{i}] = ({' + '.join(f'c{max(i, j)}{min(i, j)} * v{j}' for j in range(nc))}) * r;" for i in range(nc)
    )
    cofs = "\n".join(f"        const {T} c{i}{j} = {e};" for (i, j), e in cof.items())
    kept = (
        "".join(f"\n        Ai[{i}][{j}] = c{max(i, j)}{min(i, j)} * r;" for i in range(nc) for j in range(nc))
        if keep
        else ""
    )
    return f"""    {{ /* y = A^-1 v = adj(A) v / det(A): the cofactors c, one division */
{cofs}
        const {T} r = {lit(1.0, T)} / ({det});
        const {T} {v};
{rows}{kept}
    }}"""


def network_sources(
    ctrl, name: str = "rhnc_policy", precision: str = "double", source: str = "", arm=None
) -> dict[str, str]:
    """:func:`rhnc.export.c.c_sources` of ``ctrl``, with the law of a residual controller (``arm`` defaults to the
    config's, :func:`rhnc.factory.arm_for`)."""
    if ctrl.residual is None:
        return c_sources(ctrl, name, precision, source)
    arm = arm_for(ctrl.config) if arm is None else arm
    law = (law_source(ctrl, arm, name, precision), law_words(ctrl), law_declaration(ctrl, arm, name, precision))
    return c_sources(ctrl, name, precision, source, law=law)


def export_network(
    ctrl, out_dir: str | Path, name: str = "rhnc_policy", precision: str = "double", source: str = ""
) -> list[Path]:
    """Write ``out_dir/<name>.h``, ``<name>.c``, ``main.c`` and ``Makefile`` (:func:`network_sources`)."""
    return write_files(network_sources(ctrl, name, precision, source), out_dir)
