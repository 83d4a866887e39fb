"""Shared by the benchmark scripts: machine record, result files, RESULTS.md assembly.

Each script calls :func:`write_result` with its name, a JSON-able dict and a
Markdown section; the JSON goes to ``benchmarks/results/<name>.json`` (with
the machine, versions and command) and the section to
``benchmarks/results/<name>.md``; :func:`assemble` rebuilds
``benchmarks/RESULTS.md`` from every section, in the order of ``ORDER``.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
ORDER = [
    "foundation",
    "minjerk",
    "icub",
    "nmpc",
    "scaling",
    "deploy",
    "faults",
    "joint",
    "joint_train",
    "joint_ablation",
    "robots",
    "peers",
    "track",
    "browser",
    "sweep",
    "c_floor",
    "realtime",
]


def machine() -> dict:
    """CPU, cores, Python and package versions of this run."""
    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    pkgs = {}
    for name in ("rhnc", "jax", "jaxlib", "optax", "numpy", "casadi", "mujoco", "onnx", "onnxruntime", "ray"):
        try:
            pkgs[name] = version(name)
        except PackageNotFoundError:
            pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "packages": pkgs,
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
    }


def write_result(name: str, data: dict, markdown: str) -> Path:
    """Write ``results/<name>.json`` and ``results/<name>.md``, then rebuild RESULTS.md."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    record = {
        "benchmark": name,
        "command": " ".join([Path(sys.executable).name] + sys.argv),
        "machine": machine(),
        **data,
    }
    path = RESULTS / f"{name}.json"
    path.write_text(json.dumps(record, indent=2, default=float) + "\n")
    m = record["machine"]
    (RESULTS / f"{name}.md").write_text(
        markdown.rstrip() + f"\n\n_Produced by `{record['command']}` on {m['cpu']} ({m['cores']} cores), "
        f"Python {m['python']}, jax {m['packages'].get('jax', '?')}, numpy {m['packages'].get('numpy', '?')}, "
        f"{m['date']}. Raw: `benchmarks/results/{name}.json`._\n"
    )
    assemble()
    return path


def assemble() -> Path:
    """Concatenate the sections into ``benchmarks/RESULTS.md``."""
    parts = [
        "# rhnc benchmark results\n",
        "Every figure here is written by a script in `benchmarks/` (see `benchmarks/README.md`); "
        "rerun it to reproduce. Speeds are compared as ratios measured in the same run.\n",
    ]
    names = sorted((p.stem for p in RESULTS.glob("*.md")), key=lambda s: (ORDER.index(s) if s in ORDER else 99, s))
    parts += [(RESULTS / f"{n}.md").read_text() for n in names]
    out = HERE / "RESULTS.md"
    out.write_text("\n".join(parts))
    return out
