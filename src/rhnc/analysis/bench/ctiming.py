"""Step time of the generated C (:mod:`rhnc.export`), called in a loop by a timing harness compiled with the
export's flags: for ``step_time_ratio_c`` (NMPC over C, medians of the same run)."""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from rhnc.export import export_c
from rhnc.export.c_harness import compile_driver

__all__ = ["c_step_time_us"]

_TIMING_DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "NAME.h"

#define K 64
static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec * 1e9 + t.tv_nsec; }
static int cmp(const void *a, const void *b) { double d = *(const double *)a - *(const double *)b; return (d > 0) - (d < 0); }

int main(int argc, char **argv)
{
    long ns, r, k, R;
    TYPE *x, u[UPPER_M];
    double *t;
    volatile TYPE sink = 0;
    FILE *in;
    if (argc != 4) return 2;
    ns = atol(argv[1]);
    R = atol(argv[2]);
    x = malloc((size_t)(ns * UPPER_N) * sizeof *x);
    t = malloc((size_t)R * sizeof *t);
    in = fopen(argv[3], "rb");
    if (!x || !t || !in || fread(x, sizeof *x, (size_t)(ns * UPPER_N), in) != (size_t)(ns * UPPER_N)) return 3;
    fclose(in);
    for (r = 0; r < R; ++r) {
        double t0 = now();
        for (k = 0; k < K; ++k) {
            NAME_control(x + ((r * K + k) % ns) * UPPER_N, u);
            sink += u[0];
        }
        t[r] = (now() - t0) / K;
    }
    qsort(t, (size_t)R, sizeof *t, cmp);
    printf("%.4f %.4f %.4f\n", t[R / 2], t[(R * 99) / 100], t[R - 1]);
    free(x);
    free(t);
    return 0;
}
"""


def c_step_time_us(controller, states: np.ndarray, *, repeat: int = 2000, runs: int = 1) -> dict | None:
    """Per-call time [us] of the generated C (double) on ``states`` ``(S, n)``: median, p99 and max over
    ``repeat`` passes of 64 calls (per-call means of a pass), a residual controller's with its law
    (:mod:`rhnc.policy.residual`); ``None`` without a C compiler. ``runs`` > 1 runs the compiled harness that
    many times and returns the figures of the run of least median (a shared host's speed can move one run's
    median by 2x)."""
    if shutil.which("gcc") is None:
        return None
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        export_c(controller, tmp, name="rhnc_joint", precision="double")
        exe = compile_driver(tmp, "rhnc_joint", "double", tmp / "timing", driver=_TIMING_DRIVER)
        X = np.ascontiguousarray(states, np.float64)
        (tmp / "states.bin").write_bytes(X.tobytes())
        figures = [
            [
                1e-3 * float(v)
                for v in subprocess.run(
                    [str(exe), str(len(X)), str(repeat), str(tmp / "states.bin")],
                    check=True,
                    capture_output=True,
                    text=True,
                    timeout=600,
                ).stdout.split()
            ]
            for _ in range(runs)
        ]
    med, p99, worst = min(figures)
    return {"median": med, "p99": p99, "max": worst}
