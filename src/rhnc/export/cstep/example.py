"""The closed-loop example of the C step, ``step_main.c``, and its Makefile target."""

from __future__ import annotations

from rhnc.export.cstep.literals import lit

__all__ = ["example_source", "with_example"]


def with_example(files: dict, cfg, arm, name: str, T: str) -> dict:
    """``files`` with the closed-loop example ``step_main.c`` and its Makefile target ``step_example``."""
    files["step_main.c"] = example_source(cfg, arm, name, T)
    files["Makefile"] = (
        files["Makefile"]
        .replace(
            "example: main.o",
            f"all: example step_example\n\nstep_example: step_main.o {name}_step.o {name}.o\n"
            f"\t$(CC) $(CFLAGS) -o $@ step_main.o {name}_step.o {name}.o -lm\n\n"
            f"step_main.o: step_main.c {name}_step.h {name}.h\n\t$(CC) $(CFLAGS) -c step_main.c\n\n"
            f"{name}_step.o: {name}_step.c {name}_step.h {name}.h\n\t$(CC) $(CFLAGS) -c {name}_step.c\n\n"
            "example: main.o",
        )
        .replace("rm -f example main.o", f"rm -f example step_example step_main.o {name}_step.o main.o")
        .replace(".PHONY: clean", ".PHONY: all clean")
    )
    return files


def example_source(cfg, arm, name: str, T: str) -> str:
    """``step_main.c``: a closed loop of the step against a target CSV file, on a simulated kinematic plant."""
    up = name.upper()
    axes = "xyz"[: arm.nc]
    header = "t," + ",".join(axes)
    home = ", ".join(lit(v, "double") for v in arm.q_home)
    qmin = ", ".join(lit(v, "double") for v in arm.q_min)
    qmax = ", ".join(lit(v, "double") for v in arm.q_max)
    return f"""/* Closed loop of {name}_step against a target CSV file (header {header}, times increasing), as rhnc track:
 * the target is sampled every DT by linear interpolation, the arm is a kinematic plant (velocity servos with
 * lag TAU, hard joint stops), starting at rest at the home posture. Build and run:
 *     make step_example && ./step_example target.csv > run.csv
 * Output: one line per control step: t, the joint angles, the command sent, the tracking error |target - f(q)|. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "{name}_step.h"

#define DT {lit(cfg.dynamics.dt, "double")}
#define TAU {lit(cfg.plant.servo_tau, "double")}
#define MAXROWS 100000

static double rows[MAXROWS][{up}_NC + 1];

int main(int argc, char **argv)
{{
    static const double home[{up}_NJ] = {{{home}}}, qmin[{up}_NJ] = {{{qmin}}}, qmax[{up}_NJ] = {{{qmax}}};
    {name}_step_state st;
    double q[{up}_NJ], qd[{up}_NJ], t;
    const double a = TAU > 0 ? 1.0 - exp(-DT / TAU) : 1.0;
    long n = 0, seg = 0;
    char line[512];
    int j;
    FILE *in = argc > 1 ? fopen(argv[1], "r") : NULL;
    if (!in) {{
        fprintf(stderr, "usage: %s target.csv   (header {header})\\n", argv[0]);
        return 2;
    }}
    if (!fgets(line, sizeof line, in)) return 3; /* the header */
    while (n < MAXROWS && fgets(line, sizeof line, in)) {{
        char *p = line, *end;
        for (j = 0; j <= {up}_NC; ++j) {{
            rows[n][j] = strtod(p, &end);
            if (end == p) break;
            p = end + (*end == ',');
        }}
        if (j > {up}_NC) ++n;
    }}
    fclose(in);
    if (n < 2) {{
        fprintf(stderr, "%s: fewer than two samples\\n", argv[1]);
        return 3;
    }}
    {name}_step_init(&st);
    for (j = 0; j < {up}_NJ; ++j) {{
        q[j] = home[j];
        qd[j] = 0.0;
    }}
    for (t = rows[0][0]; t <= rows[n - 1][0] + 1e-9; t += DT) {{
        {T} tq[{up}_NJ], tqd[{up}_NJ], target[{up}_NC], u[{up}_NJ], p[{up}_NC];
        double w, err = 0.0;
        int rc;
        while (seg < n - 2 && rows[seg + 1][0] < t) ++seg;
        w = (t - rows[seg][0]) / (rows[seg + 1][0] - rows[seg][0]);
        w = w < 0.0 ? 0.0 : (w > 1.0 ? 1.0 : w);
        for (j = 0; j < {up}_NC; ++j) target[j] = ({T})((1.0 - w) * rows[seg][j + 1] + w * rows[seg + 1][j + 1]);
        for (j = 0; j < {up}_NJ; ++j) {{
            tq[j] = ({T})q[j];
            tqd[j] = ({T})qd[j];
        }}
        rc = {name}_step(&st, target, tq, tqd, u);
        printf("%.4f", t);
        for (j = 0; j < {up}_NJ; ++j) printf(",%.6f", q[j]);
        for (j = 0; j < {up}_NJ; ++j) printf(",%.6f", (double)u[j]);
        {name}_step_position(tq, p);
        for (j = 0; j < {up}_NC; ++j) err += ((double)target[j] - (double)p[j]) * ((double)target[j] - (double)p[j]);
        printf(",%.6f,%d\\n", sqrt(err), rc);
        for (j = 0; j < {up}_NJ; ++j) {{ /* the plant: one period of the command */
            const double c = (double)u[j];
            double qn = q[j] + DT * c + (qd[j] - c) * TAU * a;
            qd[j] = qd[j] + a * (c - qd[j]);
            if (qn < qmin[j] || qn > qmax[j]) {{
                qn = qn < qmin[j] ? qmin[j] : qmax[j];
                qd[j] = 0.0;
            }}
            q[j] = qn;
        }}
    }}
    return 0;
}}
"""
