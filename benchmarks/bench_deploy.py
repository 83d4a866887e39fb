"""Deployment back ends side by side: time per call of mu_0, a floor from the operation count, memory, accuracy.

Back ends, all timed in this one run on the same controller and states: JAX
(jitted, one state per call), the NumPy runtime (one state; a batch, per
state), ONNX Runtime (one state; a batch, per state) and the generated C in
double and float, called in a loop by a timing harness this script compiles
with ``gcc -std=c99 -O2``. The same harness measures the throughput of
``tanh``/``tanhf`` and of a multiply-add on this machine, which with the
operation count of one call (``nu + m`` tanh, ``nu n + m nu`` multiply-adds)
gives a floor for the C call. Also: the bytes of the stage-0 weights, the code
and data size of the compiled object, the file sizes of every export, the
largest difference of each back end from the NumPy runtime on 10,000 states,
and, when ``benchmarks/results/nmpc.json`` exists, the ratio of the online NMPC
step time to the C and NumPy call. Apart: the NumPy step of the shipped residual
controllers (iCub and Panda joint) against their networks alone, interleaved.

    python benchmarks/bench_deploy.py                      # full (about a minute)
    python benchmarks/bench_deploy.py --quick              # shorter training and timing
    python benchmarks/bench_deploy.py --controller c.npz   # time an existing controller
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path

# One core, as a controller runs: BLAS threads would only contend with the timing loops on a shared machine.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import RESULTS, write_result  # noqa: E402
from rhnc.export import export_c, export_json, export_onnx  # noqa: E402
from rhnc.export.c import tanh_source  # noqa: E402
from rhnc.export.c_harness import CFLAGS, evaluate_c, time_bodies  # noqa: E402
from rhnc.policy import runtime  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "planar_track.toml"
# The shipped residual controllers whose NumPy step is timed against their networks alone (benchmarks/results/)
RESIDUAL = {"icub_joint": "joint_icub_joint.npz", "panda_joint": "joint_panda_joint.npz"}

# The data of the timing harness (rhnc.export.c_harness.time_bodies): passes of K calls over states from a pool of
# NS; short passes keep a preemption on a shared machine to one pass, which the median ignores.
PRELUDE = r"""
#include "rhnc_d.h"
#include "rhnc_f.h"

TANH_SOURCES

#define NS 4096
#define K 256
static double xd[NS][RHNC_D_N], ad[NS], bd[NS], u[RHNC_D_M], s8[8];
static float xf[NS][RHNC_F_N], af[NS], uf[RHNC_F_M];
static int setup(int argc, char **argv)
{
    int k, j;
    FILE *in = argc > 2 ? fopen(argv[2], "rb") : NULL;
    if (!in || fread(xd, sizeof xd, 1, in) != 1) return 1;
    fclose(in);
    for (k = 0; k < NS; ++k) {
        for (j = 0; j < RHNC_D_N; ++j) xf[k][j] = (float)xd[k][j];
        ad[k] = xd[k][0] * 50.0; af[k] = (float)ad[k]; bd[k] = xd[k][1];
    }
    return 0;
}
"""


def _loop(body: str, float_acc: bool = False) -> tuple[str, str]:
    """A body of K iterations of ``body`` (which adds to ``a``) over the pass's slice of the pool."""
    acc = "float a = 0.0f;" if float_acc else "double a = 0.0;"
    return f"int k, o = (r % (NS / K)) * K;\n{acc}\nfor (k = o; k < o + K; ++k) {{ {body}; }}\nacc += (double)a;", "K"


BODIES = {
    "c_double_ns": _loop("rhnc_d_control(xd[k], u); a += u[0]"),
    "c_float_ns": _loop("rhnc_f_control(xf[k], uf); a += uf[0]", float_acc=True),
    "tanh_ns": _loop("a += gen_tanh(ad[k])"),
    "tanhf_ns": _loop("a += genf_tanh(af[k])", float_acc=True),
    "libm_tanh_ns": _loop("a += tanh(ad[k])"),
    "libm_tanhf_ns": _loop("a += tanhf(af[k])", float_acc=True),
    # 8 independent chains: the throughput of a multiply-add, not its latency
    "madd_ns": (
        "int k, j, o = (r % (NS / K)) * K;\n"
        "for (k = o; k < o + K; k += 8) { for (j = 0; j < 8; ++j) s8[j] += ad[k + j] * bd[k + j]; }\n"
        "acc += s8[0];",
        "K",
    ),
}


def controller(args) -> tuple[runtime.Controller, str, Path]:
    """The controller to time (with a label and its file): ``--controller``, or the planar task briefly trained."""
    if args.controller:
        return runtime.load(args.controller), str(args.controller), Path(args.controller)
    from rhnc.config import load_config, with_overrides
    from rhnc.policy.files import save_controller
    from rhnc.training.trainer import train

    steps = 100 if args.quick else 500  # the weights' values do not change the timings; sizes do
    cfg = with_overrides(
        load_config(CONFIG), {"train.steps": steps, "train.eval_every": steps, "train.validation": 256}
    )
    path = Path(tempfile.mkdtemp()) / "planar.npz"
    save_controller(path, train(cfg))
    return runtime.load(path), f"{CONFIG.name} trained {steps} steps", path


def per_call_us(fn, items, repeat: int, pass_size: int = 50) -> dict:
    """Median and best over ``20 * repeat`` passes of ``pass_size`` calls of ``fn`` (cycling through ``items``), us.

    Short passes keep a preemption on a shared machine to one pass, which the median ignores.
    """
    chunks = [items[i : i + pass_size] for i in range(0, len(items) - pass_size + 1, pass_size)]
    times = []
    for r in range(20 * repeat):
        chunk = chunks[r % len(chunks)]
        t0 = time.perf_counter()
        for it in chunk:
            fn(it)
        times.append((time.perf_counter() - t0) / len(chunk) * 1e6)
    return {"median": statistics.median(times), "min": min(times)}


def time_residual(repeat: int, pass_size: int = 50) -> dict:
    """The NumPy step of the shipped residual controllers (``RESIDUAL``), one state per call, in interleaved passes
    over sampler states: ``controller`` (the network, then its law on the straight-line short path of
    :class:`rhnc.policy.residual.ResidualOutput`), ``network`` (the same network without the law) and ``generic``
    (the network, then the law through the generic NumPy code, as a batch of one: what one state cost before the
    short path). Medians over passes [us], the ratio of the medians, and the load average when it ran."""
    import jax

    out: dict = {"load_average": list(os.getloadavg())}
    for task, file in RESIDUAL.items():
        if not (RESULTS / file).is_file():
            continue
        ctrl, plain = runtime.load(RESULTS / file), runtime.load(RESULTS / file)
        res, plain.residual = ctrl.residual, None
        x = np.array(res.problem.sample_x0(jax.random.PRNGKey(0), 1000), dtype=float)
        states = [s for s in x if float(np.linalg.norm(s)) <= ctrl._limit[0]]  # the network's own short path
        variants = {
            "controller": ctrl.control,
            "network": plain.control,
            "generic": lambda s, res=res, plain=plain: res(s[None], plain.control(s)[None])[0],
        }
        times: dict[str, list[float]] = {k: [] for k in variants}
        for r in range(20 * repeat):
            chunk = [states[(r * pass_size + i) % len(states)] for i in range(pass_size)]
            for k, fn in variants.items():
                t0 = time.perf_counter()
                for st in chunk:
                    fn(st)
                times[k].append((time.perf_counter() - t0) / pass_size * 1e6)
        med = {k: statistics.median(v) for k, v in times.items()}
        out[task] = {
            "file": file,
            "median_us": med,
            "controller_over_network": med["controller"] / med["network"],
            "generic_over_network": med["generic"] / med["network"],
        }
    out["load_average"] += list(os.getloadavg())
    return out


def batch_us(fn, X, repeat: int) -> dict:
    times = [t / len(X) * 1e6 for t in timeit.repeat(lambda: fn(X), number=1, repeat=repeat)]
    return {"median": statistics.median(times), "min": min(times), "batch": len(X)}


def time_jax(ctrl, states, repeat):
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    from rhnc.policy.network import mlp

    p = {k: jnp.asarray(ctrl.params[k][0]) for k in ("W1", "b1", "W2", "b2")}
    s, u_max = jnp.asarray(ctrl.scale[0]), ctrl.u_max
    f = jax.jit(lambda x: mlp(p["W1"], p["b1"], p["W2"], p["b2"], s, x, u_max))
    xs = [jnp.asarray(x) for x in states]
    f(xs[0]).block_until_ready()
    return per_call_us(lambda x: f(x).block_until_ready(), xs, repeat), jax.__version__


def time_onnx(ctrl, states, X_batch, out, repeat):
    try:
        import onnxruntime as ort
    except ImportError:
        return None
    (path,) = export_onnx(ctrl, out, name="rhnc_policy", precision="double")
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    singles = [x[None, :] for x in states]
    return {
        "single": per_call_us(lambda x: sess.run(None, {"x": x}), singles, repeat),
        "batched": batch_us(lambda X: sess.run(None, {"x": X}), X_batch, repeat),
    }


def time_c(ctrl, states, out: Path, repeat: int):
    """Compile the timing harness with both exports; returns its figures and the object sizes."""
    gcc = shutil.which("gcc")
    if gcc is None:
        return None
    export_c(ctrl, out, name="rhnc_d", precision="double")
    export_c(ctrl, out, name="rhnc_f", precision="float")
    X = np.ascontiguousarray(np.resize(np.asarray(states), (4096, ctrl.n)), np.float64)  # the harness's pool NS
    (out / "states.bin").write_bytes(X.tobytes())
    sizes = {}
    for name, prec in (("rhnc_d", "double"), ("rhnc_f", "float")):
        obj = out / f"{name}.o"
        subprocess.run([gcc, *CFLAGS, "-c", "-o", str(obj), str(out / f"{name}.c")], check=True)
        if shutil.which("size"):  # Berkeley format: text data bss dec hex filename
            text, data, bss = (
                subprocess.run(["size", str(obj)], capture_output=True, text=True, check=True)
                .stdout.splitlines()[1]
                .split()[:3]
            )
            sizes[prec] = {"text": int(text), "data": int(data), "bss": int(bss)}
    prelude = PRELUDE.replace("TANH_SOURCES", tanh_source("gen", "double") + "\n\n" + tanh_source("genf", "float"))
    timed = time_bodies(
        out, prelude, BODIES, repeat, sources=(out / "rhnc_d.o", out / "rhnc_f.o"), args=(str(out / "states.bin"),)
    )
    res = {k: [v["median_ns"], v["best_ns"]] for k, v in timed.items()}
    return res, sizes, subprocess.run([gcc, "--version"], capture_output=True, text=True).stdout.split("\n")[0]


def accuracy(ctrl, out: Path, rng) -> dict:
    """Largest |u - u_numpy| / U of C (double, float) and ONNX (double, float) on 10,000 typical states."""
    X = rng.normal(size=(10_000, ctrl.n)) / ctrl.scale[0]
    res = {}
    if shutil.which("gcc"):
        for prec, dtype in (("double", np.float64), ("float", np.float32)):
            d = out / f"acc_{prec}"
            export_c(ctrl, d, name="acc", precision=prec)
            Xp = X.astype(dtype).astype(np.float64)
            u, _ = evaluate_c(d, "acc", prec, Xp)
            res[f"c_{prec}"] = float(np.max(np.abs(u - ctrl.control(Xp)) / ctrl.u_max))
    try:
        import onnxruntime as ort
    except ImportError:
        return res
    for prec, dtype in (("double", np.float64), ("float", np.float32)):
        (path,) = export_onnx(ctrl, out / f"onnx_{prec}", precision=prec)
        Xp = X.astype(dtype)
        u, _ = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).run(None, {"x": Xp})
        res[f"onnx_{prec}"] = float(np.max(np.abs(u - ctrl.control(Xp.astype(np.float64))) / ctrl.u_max))
    return res


def op_count(ctrl) -> dict:
    n, m, nu = ctrl.n, ctrl.m, ctrl.hidden
    return {"tanh": nu + m, "multiply_adds": nu * n + m * nu, "other_flops": n + nu + m + m, "compares": 2 * n + n}


def nmpc_step_times() -> dict | None:
    """Closed-loop median step times (us) recorded by bench_nmpc.py: per task, the NMPC solvers and the neural step
    of that same run; None if it has not run."""
    path = RESULTS / "nmpc.json"
    if not path.is_file():
        return None
    out = {}
    for task, r in (json.loads(path.read_text()).get("tasks") or {}).items():
        summary = (r.get("closed_loop") or {}).get("summary") or {}
        labels = {"nmpc": r.get("nmpc_solver"), "nmpc_ipopt": (r.get("nmpc_ipopt") or {}).get("solver")}
        solvers = {
            solver or key: {"step_time_us_median": float(summary[key]["step_time_us_median"])}
            for key, solver in labels.items()
            if "step_time_us_median" in summary.get(key, {})
        }
        if solvers:
            out[task] = {
                "neural_step_time_us_median": (summary.get("neural") or {}).get("step_time_us_median"),
                "solvers": solvers,
            }
    return out or None


def section(d: dict) -> str:
    t = d["time_per_call_us"]
    rows = [
        ("JAX, jitted, one state", t.get("jax_single")),
        ("NumPy runtime, one state", t["numpy_single"]),
        (f"NumPy runtime, batch of {t['numpy_batched']['batch']}, per state", t["numpy_batched"]),
        ("ONNX Runtime, one state", (t.get("onnx") or {}).get("single")),
        ("ONNX Runtime, batch, per state", (t.get("onnx") or {}).get("batched")),
        ("C double (gcc -O2)", t.get("c_double")),
        ("C float (gcc -O2)", t.get("c_float")),
    ]
    c_d = (t.get("c_double") or {}).get("median")
    md = [
        "## Deployment: time per call, footprint, accuracy\n",
        f"Controller: {d['controller']} (n = {d['n']}, m = {d['m']}, nu = {d['hidden']} hidden units; stage 0). "
        "Each back end evaluates `mu_0` on the same states, in one run; medians over repeated passes over "
        f"{d['states']} different states. C: the generated code called by a harness compiled with "
        f"`{' '.join(CFLAGS)}` ({d.get('gcc', 'gcc not found')}).\n",
        "| back end | median [us] | best pass [us] | / C double |",
        "|---|---|---|---|",
    ]
    for label, v in rows:
        if v:
            md.append(
                f"| {label} | {v['median']:.3g} | {v['min']:.3g} | {(v['median'] / c_d) if c_d else float('nan'):.3g} |"
            )
    f = d.get("floor")
    if f:
        md += [
            "",
            f"**Floor from the operation count**: one call is {f['ops']['tanh']} tanh and "
            f"{f['ops']['multiply_adds']} multiply-adds; at the throughput measured in the same run (the "
            f"generated code's tanh {f['tanh_ns']:.2f} ns in double, {f['tanhf_ns']:.2f} ns in float; "
            f"`<math.h>` tanh {f['libm_tanh_ns']:.2f} ns, tanhf {f['libm_tanhf_ns']:.2f} ns; one multiply-add "
            f"{f['madd_ns']:.3f} ns) the floor is {f['double_ns']:.0f} ns in double and {f['float_ns']:.0f} ns in float: the C call takes "
            f"{f['double_ratio']:.2f}x and {f['float_ratio']:.2f}x its floor.",
        ]
    mem = d["memory"]
    md += [
        "",
        f"**Footprint**: stage-0 weights {mem['weights_bytes_double']} bytes in double, "
        f"{mem['weights_bytes_float']} in float; compiled object (text + data) "
        + ", ".join(f"{k} {v['text'] + v['data']} bytes" for k, v in (mem.get("object") or {}).items())
        + f"; files: controller .npz {mem['npz_bytes']} bytes, ONNX {mem.get('onnx_bytes', '-')}, "
        f"JSON (all {d['stages']} stages) {mem['json_bytes']}.",
    ]
    acc = d.get("accuracy") or {}
    if acc:
        md += [
            "",
            "**Accuracy** (largest `|u - u_numpy| / U` on 10,000 states): "
            + ", ".join(f"{k.replace('_', ' ')} {v:.1e}" for k, v in acc.items())
            + ".",
        ]
    rs = {k: v for k, v in (d.get("residual") or {}).items() if k != "load_average"}
    if rs:
        load = d["residual"]["load_average"]
        md += [
            "",
            "**Residual controllers, NumPy, one state** (the shipped controllers whose networks correct the "
            "damped-least-squares law, `rhnc.policy.residual`; sampler states, passes of the three interleaved in "
            f"one run, load average {load[0]:.1f} at the start and {load[3]:.1f} at the end on 2 cores): "
            + "; ".join(
                f"{task} (`{r['file']}`): the controller {r['median_us']['controller']:.1f} us, its network alone "
                f"{r['median_us']['network']:.1f} us ({r['controller_over_network']:.2f}x), the law through the "
                f"generic NumPy code {r['median_us']['generic']:.0f} us ({r['generic_over_network']:.0f}x)"
                for task, r in rs.items()
            )
            + ".",
        ]
    nm = d.get("nmpc")
    if nm:
        parts = []
        for task, r in nm.items():
            same = (
                f" (neural step in that run {r['neural_step_time_us_median']:.1f} us)"
                if r["neural_step_time_us_median"]
                else ""
            )
            parts.append(
                f"{task}{same}: "
                + ", ".join(
                    f"{solver} {v['step_time_us_median']:.0f} us = {v['ratio_to_numpy_single']:.0f}x the NumPy call"
                    + (f", {v['ratio_to_c_double']:.0f}x the C call" if "ratio_to_c_double" in v else "")
                    for solver, v in r["solvers"].items()
                )
            )
        md += [
            "",
            "**Against online NMPC** (closed-loop median step time per solver, from "
            "`benchmarks/results/nmpc.json`, written by `bench_nmpc.py` in its own run; ratios to the planar "
            "controller's NumPy and C calls timed above): " + "; ".join(parts) + ".",
        ]
    else:
        md += [
            "",
            "**Against online NMPC**: `benchmarks/results/nmpc.json` was not there when this ran "
            "(run `benchmarks/bench_nmpc.py`, then this script, for the ratio).",
        ]
    return "\n".join(md)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="short training and fewer timing passes")
    ap.add_argument("--controller", type=Path, default=None, help="time this controller file instead of training one")
    args = ap.parse_args()
    repeat = 7 if args.quick else 25
    rng = np.random.default_rng(0)
    ctrl, label, npz = controller(args)
    states = list(rng.normal(size=(1000, ctrl.n)) / ctrl.scale[0])
    X = rng.normal(size=(10_000, ctrl.n)) / ctrl.scale[0]
    out = Path(tempfile.mkdtemp())
    times = {
        "numpy_single": per_call_us(ctrl.control, states, repeat),
        "numpy_batched": batch_us(ctrl.control, X, repeat),
    }
    jax_t, jax_version = time_jax(ctrl, states, repeat)
    times["jax_single"] = jax_t
    times["onnx"] = time_onnx(ctrl, states, X, out / "onnx", repeat)
    data = {
        "quick": args.quick,
        "controller": label,
        "n": ctrl.n,
        "m": ctrl.m,
        "hidden": ctrl.hidden,
        "stages": ctrl.stages,
        "states": len(states),
        "time_per_call_us": times,
    }
    c = time_c(ctrl, states, out / "c", 1000 if args.quick else 10000)
    ops = op_count(ctrl)
    w_count = ctrl.hidden * ctrl.n + ctrl.hidden + ctrl.m * ctrl.hidden + ctrl.m + ctrl.n
    memory = {"weights": w_count, "weights_bytes_double": 8 * w_count, "weights_bytes_float": 4 * w_count}
    if c:
        res, sizes, data["gcc"] = c
        med = {k: v[0] for k, v in res.items()}  # [median, best pass] per call in ns
        for prec in ("double", "float"):
            times[f"c_{prec}"] = {"median": res[f"c_{prec}_ns"][0] / 1e3, "min": res[f"c_{prec}_ns"][1] / 1e3}
        floor_d = ops["tanh"] * med["tanh_ns"] + ops["multiply_adds"] * med["madd_ns"]
        floor_f = ops["tanh"] * med["tanhf_ns"] + ops["multiply_adds"] * med["madd_ns"]
        data["floor"] = {
            "ops": ops,
            **{k: med[k] for k in ("tanh_ns", "tanhf_ns", "libm_tanh_ns", "libm_tanhf_ns", "madd_ns")},
            "double_ns": floor_d,
            "float_ns": floor_f,
            "double_ratio": med["c_double_ns"] / floor_d,
            "float_ratio": med["c_float_ns"] / floor_f,
        }
        memory["object"] = sizes
    memory["npz_bytes"] = npz.stat().st_size
    memory["json_bytes"] = export_json(ctrl, out / "json")[0].stat().st_size
    if (out / "onnx" / "rhnc_policy.onnx").exists():
        memory["onnx_bytes"] = (out / "onnx" / "rhnc_policy.onnx").stat().st_size
    data["memory"] = memory
    data["accuracy"] = accuracy(ctrl, out / "acc", rng)
    data["residual"] = time_residual(2 if args.quick else 5)
    nm = nmpc_step_times()
    for v in (s for r in (nm or {}).values() for s in r["solvers"].values()):
        v["ratio_to_numpy_single"] = v["step_time_us_median"] / times["numpy_single"]["median"]
        if "c_double" in times:
            v["ratio_to_c_double"] = v["step_time_us_median"] / times["c_double"]["median"]
    data["nmpc"] = nm
    data["jax_version"] = jax_version
    write_result("deploy", data, section(data))
    print(section(data))


if __name__ == "__main__":
    main()
