"""Compile generated C with a small driver and evaluate it on many states (for checks and benchmarks), and the
one C timing harness of the benchmarks.

>>> u, codes = evaluate_c("out/c", "rhnc_policy", "double", X)   # doctest: +SKIP

The driver reads the states from a binary file, calls ``<name>_control`` once
per state (after filling ``u`` with a sentinel, so a command left unwritten
shows) and writes the commands and the return codes back.

:func:`time_bodies` times pieces of C (a call of the generated network, a floor kernel, a tanh) in one program:
``R`` passes, each running every body once in turn (so a change of the machine's load hits them alike), each
body's pass divided by its count of operations; the median and the best pass per body.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from rhnc.errors import InputError

__all__ = ["CFLAGS", "DRIVER", "TIMER", "compile_driver", "evaluate_c", "time_bodies"]

CFLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-O2")

DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "NAME.h"

int main(int argc, char **argv)
{
    long n, i;
    FILE *in, *out;
    TYPE x[UPPER_N], u[UPPER_M];
    int *codes;
    TYPE *us;
    if (argc != 4) return 2;
    n = atol(argv[1]);
    codes = malloc((size_t)n * sizeof *codes);
    us = malloc((size_t)n * UPPER_M * sizeof *us);
    in = fopen(argv[2], "rb");
    out = fopen(argv[3], "wb");
    if (!codes || !us || !in || !out) return 3;
    for (i = 0; i < n; ++i) {
        int j;
        if (fread(x, sizeof x[0], UPPER_N, in) != UPPER_N) return 4;
        for (j = 0; j < UPPER_M; ++j) u[j] = (TYPE)12345;
        codes[i] = NAME_control(x, u);
        for (j = 0; j < UPPER_M; ++j) us[i * UPPER_M + j] = u[j];
    }
    if (fwrite(us, sizeof *us, (size_t)(n * UPPER_M), out) != (size_t)(n * UPPER_M)) return 5;
    if (fwrite(codes, sizeof *codes, (size_t)n, out) != (size_t)n) return 5;
    fclose(in);
    fclose(out);
    free(codes);
    free(us);
    return 0;
}
"""


def compile_driver(
    src_dir: str | Path,
    name: str,
    precision: str,
    exe: str | Path,
    cc: str = "gcc",
    flags: tuple[str, ...] = CFLAGS,
    driver: str = DRIVER,
) -> Path:
    """Build ``exe`` from a driver (default :data:`DRIVER`; ``NAME``, ``UPPER`` and ``TYPE`` are filled in) and
    ``src_dir/<name>.c``; a compiler diagnostic raises ``CalledProcessError``."""
    compiler = shutil.which(cc)
    if compiler is None:
        raise InputError(f"no C compiler {cc!r} on this machine")
    src_dir, exe = Path(src_dir), Path(exe)
    source = exe.with_suffix(".driver.c")
    source.write_text(driver.replace("UPPER", name.upper()).replace("NAME", name).replace("TYPE", precision))
    subprocess.run(
        [compiler, *flags, f"-I{src_dir}", "-o", str(exe), str(source), str(src_dir / f"{name}.c"), "-lm"],
        check=True,
        capture_output=True,
        text=True,
    )
    return exe


def evaluate_c(
    src_dir: str | Path, name: str, precision: str, X: np.ndarray, exe: str | Path | None = None, **compile_kw
) -> tuple[np.ndarray, np.ndarray]:
    """Commands ``(N, m)`` (as float64) and return codes ``(N,)`` of the generated C on the states ``X`` ``(N, n)``.

    ``X`` is passed in ``precision`` (values beyond the float range become +-inf in float).
    """
    dtype = np.float64 if precision == "double" else np.float32
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        exe = compile_driver(src_dir, name, precision, exe or tmp / "driver", **compile_kw)
        header = (Path(src_dir) / f"{name}.h").read_text()
        m = int(header.split(f"#define {name.upper()}_M ")[1].split()[0])
        with np.errstate(over="ignore"):
            (tmp / "in.bin").write_bytes(np.ascontiguousarray(X, dtype).tobytes())
        subprocess.run([str(exe), str(len(X)), str(tmp / "in.bin"), str(tmp / "out.bin")], check=True, timeout=600)
        raw = (tmp / "out.bin").read_bytes()
    size = len(X) * m * np.dtype(dtype).itemsize
    u = np.frombuffer(raw[:size], dtype).reshape(len(X), m).astype(np.float64)
    return u, np.frombuffer(raw[size:], np.intc).copy()


# PRELUDE defines the data and ``static int setup(int argc, char **argv)`` (0 when ready: it reads its inputs from
# argv[2:]); each body runs in a block that sees the pass index r and the accumulator acc (add a result to it, so
# the compiler keeps the work).
TIMER = r"""
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

PRELUDE

#define TIMER_RMAX 20000
static double timer_ns[NBODIES][TIMER_RMAX];
static volatile double timer_sink;
static double timer_now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec * 1e9 + t.tv_nsec; }
static int timer_cmp(const void *a, const void *b) { double d = *(const double *)a - *(const double *)b; return (d > 0) - (d < 0); }

int main(int argc, char **argv)
{
    int r, b, R = argc > 1 ? atoi(argv[1]) : 0;
    double acc = 0.0;
    if (R < 1 || R > TIMER_RMAX || setup(argc, argv) != 0) return 2;
    for (r = 0; r < R; ++r) {
        double t0;
BODIES
    }
    printf("{");
    for (b = 0; b < NBODIES; ++b) {
        qsort(timer_ns[b], (size_t)R, sizeof timer_ns[b][0], timer_cmp);
        printf("%s[%.6g, %.6g]", b ? ", " : "", timer_ns[b][R / 2], timer_ns[b][0]);
    }
    printf("}\n");
    timer_sink = acc;
    return 0;
}
"""


def time_bodies(
    out: str | Path,
    prelude: str,
    bodies: dict[str, tuple[str, str]],
    passes: int,
    *,
    sources: tuple[Path, ...] = (),
    flags: tuple[str, ...] = CFLAGS,
    args: tuple[str, ...] = (),
    cc: str = "gcc",
) -> dict[str, dict[str, float]]:
    """Time C ``bodies`` ``{name: (code, count)}`` in one harness (:data:`TIMER`): ``passes`` passes, each running
    every body once in turn, a pass of a body divided by its ``count`` (a C expression: the calls or operations
    it does). ``prelude``: the data, the helpers and ``setup``; ``sources``: C files linked in (the generated
    network), ``args``: the program's arguments after the pass count. Returns ``{name: {"median_ns", "best_ns"}}``,
    per counted operation."""
    compiler = shutil.which(cc)
    if compiler is None:
        raise InputError(f"no C compiler {cc!r} on this machine")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    blocks = "\n".join(
        f"        t0 = timer_now();\n        {{\n{code}\n        }}\n"
        f"        timer_ns[{i}][r] = (timer_now() - t0) / (double)({count});"
        for i, (code, count) in enumerate(bodies.values())
    )
    text = TIMER.replace("PRELUDE", prelude).replace("NBODIES", str(len(bodies))).replace("BODIES", blocks)
    (out / "timer.c").write_text(text)
    exe = out / "timer"
    built = subprocess.run(
        [compiler, *flags, f"-I{out}", "-o", str(exe), str(out / "timer.c"), *map(str, sources), "-lm"],
        capture_output=True,
        text=True,
    )
    if built.returncode:
        raise RuntimeError(f"the timing harness {out / 'timer.c'} does not compile:\n{built.stderr}")
    res = subprocess.run([str(exe), str(passes), *args], check=True, capture_output=True, text=True, timeout=3600)
    values = json.loads(res.stdout.replace("{", "[").replace("}", "]"))
    return {name: {"median_ns": v[0], "best_ns": v[1]} for name, v in zip(bodies, values)}
