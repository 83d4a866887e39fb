"""The functions every C step defines beside its step: the end-effector position and the state's initialisation."""

from __future__ import annotations

from rhnc.export.cstep.literals import lit

__all__ = ["init_source"]


def init_source(name: str, T: str, rows: int, counter: str, extra: str = "") -> str:
    """``<name>_step_position`` and ``<name>_step_init``: the estimator (``rows`` rows) and the ring of commands
    sent zeroed, ``st-><counter>`` (the guard count, or the ring of commands in flight's head) reset; ``extra``:
    C that zeroes the rest of the state."""
    up, z0 = name.upper(), lit(0.0, T)
    return f"""void {name}_step_position(const {T} q[NJ], {T} p[NC])
{{
    {name}_fk(q, p);
}}

void {name}_step_init({name}_step_state *st)
{{
    int a, b;
    st->started = 0;
    st->head = 0;
    st->{counter} = 0;
    for (a = 0; a < {rows}; ++a) {{
        for (b = 0; b < NC; ++b) {{
            st->s[a][b] = {z0};
        }}
        for (b = 0; b < {rows}; ++b) {{
            st->P[a][b] = {z0};
        }}
    }}
    for (a = 0; a < {up}_SENT; ++a) {{
        for (b = 0; b < NJ; ++b) {{
            st->sent[a][b] = {z0};
        }}
    }}
{extra}}}
"""
