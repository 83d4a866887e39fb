"""Compile generated C with a small driver and evaluate it on many states (for checks and benchmarks).

>>> u, codes = evaluate_c("out/c", "rhnc_policy", "double", X)   # doctest: +SKIP

The driver reads the states from a binary file, calls ``<name>_control`` once
per state (after filling ``u`` with a sentinel, so a command left unwritten
shows) and writes the commands and the return codes back.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from rhnc.errors import InputError

__all__ = ["CFLAGS", "DRIVER", "compile_driver", "evaluate_c"]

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
