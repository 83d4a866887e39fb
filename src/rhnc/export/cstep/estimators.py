"""The target estimators of the C step, as :mod:`rhnc.online.estimate`: the Kalman filters (``kalman``,
``kalman_ca``) and the alpha-beta filter.
"""

from __future__ import annotations

from rhnc.export.cstep.literals import arr, lit
from rhnc.online.estimate import MAX_POSITION, make_estimator

__all__ = ["estimator_source"]


def estimator_source(cfg, name: str, T: str, nc: int) -> tuple[str, int]:
    """``static int <name>_estimate(<name>_step_state *st, const T *z, T pg[NC], T vg[NC])`` (1: an estimate) and
    the number of estimator rows (2 or 3)."""
    dt = cfg.dynamics.dt
    est = make_estimator(cfg.estimator, dt)
    f = "f" if T == "float" else ""
    usable = f"""    int good = z != 0, i, a, b, c;
    if (good) {{
        for (i = 0; i < NC; ++i) {{
            if (!isfinite(z[i]) || fabs{f}(z[i]) > {lit(MAX_POSITION, T)}) {{
                good = 0;
            }}
        }}
    }}"""
    if cfg.estimator.kind == "alpha_beta":
        return (
            f"""/* rhnc.online.estimate.AlphaBetaFilter: rows s[0] position, s[1] velocity */
static int {name}_estimate({name}_step_state *st, const {T} *z, {T} pg[NC], {T} vg[NC])
{{
{usable}
    (void)a;
    (void)b;
    (void)c;
    if (!st->started) {{
        if (!good) {{
            return 0;
        }}
        st->started = 1;
        for (i = 0; i < NC; ++i) {{
            st->s[0][i] = z[i];
            st->s[1][i] = {lit(0.0, T)};
        }}
    }} else {{
        for (i = 0; i < NC; ++i) {{
            st->s[0][i] = st->s[0][i] + {lit(dt, T)} * st->s[1][i];
            if (good) {{
                const {T} res = z[i] - st->s[0][i];
                st->s[0][i] = st->s[0][i] + {lit(est.alpha, T)} * res;
                st->s[1][i] = st->s[1][i] + {lit(est.beta / dt, T)} * res;
            }}
        }}
    }}
    for (i = 0; i < NC; ++i) {{
        pg[i] = st->s[0][i];
        vg[i] = st->s[1][i];
    }}
    return 1;
}}""",
            2,
        )
    k = len(est.F)
    return (
        f"""/* rhnc.online.estimate.{type(est).__name__}: rows s[0..{k - 1}] (position, velocity{", acceleration" if k == 3 else ""})
 * per axis, one covariance P shared by the axes */
static const {T} {name}_F[{k}][{k}] = {arr(est.F, T)};
static const {T} {name}_Q[{k}][{k}] = {arr(est.Q, T)};
static const {T} {name}_P0[{k}][{k}] = {arr(est.P0, T)};

static int {name}_estimate({name}_step_state *st, const {T} *z, {T} pg[NC], {T} vg[NC])
{{
{usable}
    {T} s[{k}][NC], FP[{k}][{k}], P[{k}][{k}], g[{k}], row0[{k}];
    if (!st->started) {{
        if (!good) {{
            return 0;
        }}
        st->started = 1;
        for (i = 0; i < NC; ++i) {{
            st->s[0][i] = z[i];
            for (a = 1; a < {k}; ++a) {{
                st->s[a][i] = {lit(0.0, T)};
            }}
        }}
        for (a = 0; a < {k}; ++a) {{
            for (b = 0; b < {k}; ++b) {{
                st->P[a][b] = {name}_P0[a][b];
            }}
        }}
    }} else {{
        for (a = 0; a < {k}; ++a) {{ /* s = F s */
            for (i = 0; i < NC; ++i) {{
                {T} acc = {lit(0.0, T)};
                for (b = 0; b < {k}; ++b) {{
                    acc += {name}_F[a][b] * st->s[b][i];
                }}
                s[a][i] = acc;
            }}
        }}
        for (a = 0; a < {k}; ++a) {{ /* P = (F P) F' + Q */
            for (b = 0; b < {k}; ++b) {{
                {T} acc = {lit(0.0, T)};
                for (c = 0; c < {k}; ++c) {{
                    acc += {name}_F[a][c] * st->P[c][b];
                }}
                FP[a][b] = acc;
            }}
        }}
        for (a = 0; a < {k}; ++a) {{
            for (b = 0; b < {k}; ++b) {{
                {T} acc = {lit(0.0, T)};
                for (c = 0; c < {k}; ++c) {{
                    acc += FP[a][c] * {name}_F[b][c];
                }}
                P[a][b] = acc + {name}_Q[a][b];
            }}
        }}
        if (good) {{ /* gain g = P[:, 0] / (P[0][0] + r); s += g (z - s[0]); P -= g P[0] */
            const {T} den = P[0][0] + {lit(est.r, T)};
            for (a = 0; a < {k}; ++a) {{
                g[a] = P[a][0] / den;
                row0[a] = P[0][a];
            }}
            for (i = 0; i < NC; ++i) {{
                const {T} res = z[i] - s[0][i];
                for (a = 0; a < {k}; ++a) {{
                    s[a][i] = s[a][i] + g[a] * res;
                }}
            }}
            for (a = 0; a < {k}; ++a) {{
                for (b = 0; b < {k}; ++b) {{
                    P[a][b] = P[a][b] - g[a] * row0[b];
                }}
            }}
        }}
        for (a = 0; a < {k}; ++a) {{
            for (i = 0; i < NC; ++i) {{
                st->s[a][i] = s[a][i];
            }}
            for (b = 0; b < {k}; ++b) {{
                st->P[a][b] = P[a][b];
            }}
        }}
    }}
    for (i = 0; i < NC; ++i) {{
        pg[i] = st->s[0][i];
        vg[i] = st->s[1][i];
    }}
    return 1;
}}""",
        k,
    )
