"""The generated C network against the floor of its arithmetic on this CPU (issue 20, item 4).

For the network shape of every shipped config (random weights: no branch of the generated code depends on their
values, so the time does not either) and both precisions, one timing harness per compiler flag set holds

* ``new``: ``<name>_control`` as :mod:`rhnc.export.c` generates it now (transposed, padded, register-blocked
  vector layers, branch-free vectorised tanh);
* ``law``: for a residual controller (``policy.residual = "dls"``, the shipped iCub joint task), ``<name>_control``
  with its damped-least-squares law (:mod:`rhnc.export.cstep.law`: the arm's Jacobian, the solve, the clips);
  ``new`` is then the network alone, so ``law - new`` is what the law adds per call;
* ``old``: the generator before issue 20 (row dot products, Cephes tanh with branches), taken from git, when
  the checkout has that commit;
* ``floor``: a hand-written kernel doing the same arithmetic with nothing else: the network's multiply-adds as
  one contiguous stream of vectors (the same number of weight bytes, read once, 8 accumulators, one broadcast
  per 8 vector multiply-adds), then the network's tanh count through the generated tanh over a vector-aligned
  array. It has no layers, no padding, no input features, no clipping, no checks;
* ``peak``: the multiply-add throughput of the vector units with every operand in registers (10 independent
  chains of the widest vectors the flags allow), which times the multiply-add count gives the arithmetic-only
  bound (no weight traffic, no tanh).

Each is timed as a median (and best) of ``R`` passes of ``K`` calls over a pool of states, per call; the ratios are
of medians. The flag sets: ``O2`` (``-std=c99 -O2``, what the tests compile with: SSE2 only on x86-64),
``v3`` (``-O3 -march=x86-64-v3 -ffp-contract=fast``: AVX2 and FMA, any x86 since 2013) and ``native``
(``-O3 -march=native -ffp-contract=fast``: here AVX-512).

    python benchmarks/bench_c_floor.py            # every shipped config (about two minutes)
    python benchmarks/bench_c_floor.py --quick    # iCub and planar joint only, fewer passes
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_result  # noqa: E402
from rhnc.config import with_overrides  # noqa: E402
from rhnc.export import export_c as export_network  # noqa: E402
from rhnc.export.c import TANH_MAX_ERROR, export_c, tanh_source  # noqa: E402
from rhnc.export.c_harness import time_bodies  # noqa: E402
from rhnc.policy import runtime  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
BEFORE = "fe26757"  # the last commit before issue 20's generator
FLAGS = {
    "O2": ["-std=c99", "-O2"],
    "v3": ["-std=c99", "-O3", "-march=x86-64-v3", "-ffp-contract=fast"],
    "native": ["-std=c99", "-O3", "-march=native", "-ffp-contract=fast"],
}
CONFIGS = [
    "icub_joint",
    "panda_joint",
    "planar_joint",
    "planar_track",
    "icub_track",
    "panda_track",
    "ur5_track",
    "so101_track",
]
# The issue's goals: these joint networks' calls within 2x of the floor; the iCub joint controller's call (with its
# law: it is a residual controller) under 0.4 us in float, with the fastest flags
GOAL_2X = ("icub_joint", "panda_joint")
GOAL_NS = ("icub_joint", "float", "native", 400.0)
# The trained controllers the whole step is also timed with (benchmarks/results/), by config
TRAINED = {
    "icub_joint": "benchmarks/results/realtime_icub_joint.npz",
    "icub_track": "benchmarks/results/icub_controller.npz",
    "panda_track": "benchmarks/results/robots_panda_track.npz",
}
STEP_CASES = [
    "icub_joint",
    "panda_joint",
    "planar_joint",
    "icub_track",
    "planar_track",
    "panda_track",
    "icub_joint trained",
    "icub_track trained",
    "panda_track trained",
]

# The data and kernels of the timing harness (rhnc.export.c_harness.time_bodies): the states, the floor's weight
# stream and tanh array, the peak's registers.
PRELUDE = r"""
#include "net.h"
#ifdef WITH_OLD
#include "old.h"
#endif
#ifdef WITH_LAW
#include "law.h"
#endif

#if defined(__AVX512F__)
#define VB 64
#elif defined(__AVX__)
#define VB 32
#else
#define VB 16
#endif
typedef TYPE fv __attribute__((vector_size(VB)));
#define LN (VB / (int)sizeof(TYPE))
#define NVEC ((((MACS) + LN - 1) / LN + 7) / 8 * 8)
#define NT (((NTANH) + 15) / 16 * 16)

TANH_SOURCE

static fv FW[NVEC];
static void fl_tanh_n(TYPE *v)
{
    int b, k;
    for (b = 0; b < NT; b += 16) {
        TYPE *w = v + b;
        for (k = 0; k < 16; ++k) w[k] = fl_tanh(w[k]);
    }
}
static TYPE FT[NT] __attribute__((aligned(64)));
static void floor_call(const TYPE *x, TYPE *u)
{
    fv a0 = {0}, a1 = {0}, a2 = {0}, a3 = {0}, a4 = {0}, a5 = {0}, a6 = {0}, a7 = {0};
    int t, i;
    for (t = 0; t < NVEC; t += 8) {
        const TYPE s = x[(t >> 3) % NET_N];
        a0 += FW[t] * s; a1 += FW[t + 1] * s; a2 += FW[t + 2] * s; a3 += FW[t + 3] * s;
        a4 += FW[t + 4] * s; a5 += FW[t + 5] * s; a6 += FW[t + 6] * s; a7 += FW[t + 7] * s;
    }
    a0 = ((a0 + a1) + (a2 + a3)) + ((a4 + a5) + (a6 + a7));
    for (i = 0; i < LN; ++i) FT[i] = a0[i];
    fl_tanh_n(FT);
    u[0] = FT[0];
    u[1 % NET_M] = FT[NT - 1];
}

#define NS 1024
#define K 32
static TYPE xs[NS][NET_N], u[NET_M + 1];
static fv pk[10], pm, pc;
static int setup(int argc, char **argv)
{
    int k, j;
    FILE *in = argc > 2 ? fopen(argv[2], "rb") : NULL;
    if (!in || fread(xs, sizeof xs, 1, in) != 1) return 1;
    fclose(in);
    for (k = 0; k < NVEC; ++k) for (j = 0; j < LN; ++j) FW[k][j] = (TYPE)(((k * 7 + j * 3) % 17) - 8) * (TYPE)0.01;
    for (k = 0; k < NT; ++k) FT[k] = (TYPE)((k % 13) - 6) * (TYPE)0.2;
    for (j = 0; j < LN; ++j) { pm[j] = (TYPE)0.999; pc[j] = (TYPE)1e-6; }
    for (k = 0; k < 10; ++k) pk[k] = pc * (TYPE)k;
    return 0;
}
"""


def _pass(call: str) -> tuple[str, str]:
    """A body of K calls of ``call`` over the pass's slice of the state pool."""
    return (
        f"int k, o = (r % (NS / K)) * K;\nfor (k = o; k < o + K; ++k) {{ {call}(xs[k], u); acc += (double)u[0]; }}",
        "K",
    )


# 10 chains of vector multiply-adds in registers, K * 100 per pass: per scalar multiply-add
PEAK = (
    """int k;
for (k = 0; k < K * 10; ++k) {
    pk[0] = pk[0] * pm + pc; pk[1] = pk[1] * pm + pc; pk[2] = pk[2] * pm + pc; pk[3] = pk[3] * pm + pc;
    pk[4] = pk[4] * pm + pc; pk[5] = pk[5] * pm + pc; pk[6] = pk[6] * pm + pc; pk[7] = pk[7] * pm + pc;
    pk[8] = pk[8] * pm + pc; pk[9] = pk[9] * pm + pc;
}
acc += (double)pk[0][0];""",
    "100.0 * K * LN",
)


def random_controller(config: str) -> runtime.Controller:
    """The network shape of a shipped config with random weights (the C time does not depend on their values)."""
    import jax

    from rhnc.config import load_config
    from rhnc.policy.files import expected_shapes
    from rhnc.policy.network import init_params
    from rhnc.policy.record import Trained

    jax.config.update("jax_enable_x64", True)
    cfg = load_config(ROOT / "configs" / f"{config}.toml")  # as shipped: icub_joint's and panda_joint's residual
    shapes = expected_shapes(cfg)
    T, n_in = shapes["scale"]
    m = shapes["u_max"][0]
    params = {
        k: np.asarray(v)
        for k, v in init_params(jax.random.PRNGKey(0), T, n_in, m, cfg.policy.hidden, "float64").items()
    }
    scale = np.random.default_rng(0).uniform(0.5, 4.0, (T, n_in))
    return runtime.Controller.from_trained(
        Trained(config=cfg, params=params, scale=scale, u_max=np.linspace(1.0, 2.0, m))
    )


def old_generator():
    """:func:`c_sources` of the generator before issue 20, from git (``None`` if this checkout lacks it)."""
    try:
        text = subprocess.run(
            ["git", "-C", str(ROOT), "show", f"{BEFORE}:src/rhnc/export/c.py"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    path = Path(tempfile.mkdtemp()) / "_c_before.py"
    # its imports, from the modules they live in since the re-layering into subpackages
    path.write_text(
        text.replace("from ..policy import INPUT_CLIP", "from rhnc.policy.network import INPUT_CLIP").replace(
            "from ._layout import", "from rhnc.export._layout import"
        )
    )
    spec = importlib.util.spec_from_file_location("rhnc.export._c_before", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.c_sources


STEP_HARNESS = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "net_step.h"
#define RMAX 20000
static double times[RMAX], guarded[RMAX];
static int cmp(const void *a, const void *b) { double d = *(const double *)a - *(const double *)b; return (d > 0) - (d < 0); }
static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec * 1e9 + t.tv_nsec; }
static volatile double sink;

int main(int argc, char **argv)
{
    long K = atol(argv[1]), k;
    int R = atoi(argv[3]), r, j, ng = 0;
    TYPE *in = malloc((size_t)K * (NET_NC + 2 * NET_NJ) * sizeof *in), u[NET_NJ];
    double acc = 0.0;
    net_step_state st;
    FILE *f = fopen(argv[2], "rb");
    if (!in || !f || fread(in, sizeof *in, (size_t)K * (NET_NC + 2 * NET_NJ), f) != (size_t)K * (NET_NC + 2 * NET_NJ)) return 2;
    fclose(f);
    /* R passes over the recorded run (measurement, q, qd per step), each step timed on its own */
    for (r = 0; r < R; ++r) {
        net_step_init(&st);
        for (k = 0; k < K; ++k) {
            const TYPE *row = in + k * (NET_NC + 2 * NET_NJ);
            double t0 = now();
            int rc = net_step(&st, row, row + NET_NC, row + NET_NC + NET_NJ, u);
            double t = now() - t0;
            acc += (double)u[0];
            if (r == R - 1) {
                if (rc & 2) guarded[ng++] = t; else times[k - ng] = t;
            }
        }
    }
    qsort(times, (size_t)(K - ng), sizeof *times, cmp);
    qsort(guarded, (size_t)ng, sizeof *guarded, cmp);
    printf("{\"median_ns\": %.1f, \"p99_ns\": %.1f, \"guarded_steps\": %d, \"guarded_median_ns\": %.1f, \"guarded_max_ns\": %.1f, \"state_bytes\": %d}\n",
           times[(K - ng) / 2], times[(long)(0.99 * (double)(K - ng))], ng, ng ? guarded[ng / 2] : 0.0, ng ? guarded[ng - 1] : 0.0, (int)sizeof st);
    sink = acc;
    return 0;
}
"""


def step_controller(case: str) -> runtime.Controller:
    """The controller of a step case: ``<config>`` (random weights) or ``<config> trained`` (its trained file)."""
    config, _, trained = case.partition(" ")
    return runtime.load(ROOT / TRAINED[config]) if trained else random_controller(config)


def time_step(case: str, precision: str, flags: list[str], out: Path, passes: int) -> dict:
    """The whole C step (rhnc.export.cstep) replayed over a 10 s NumPy closed loop of the case's controller
    (:func:`step_controller`): the median and p99 of the steps the joint-space guard left alone, the guarded
    steps apart (a Cartesian step always runs its resolved-rate solve, whose active-set iterations depend on how
    often the arm meets its limits: more with random weights); the state's size and the objects' sizes and stack
    use."""
    from rhnc.export.cstep import export_c_step
    from rhnc.factory import arm_for
    from rhnc.online.loop import simulate
    from rhnc.online.targets import target_trajectory

    gcc = shutil.which("gcc")
    ctrl = step_controller(case)
    arm = arm_for(ctrl.config)
    _, target = target_trajectory(ctrl.config, arm, duration=10.0, seed=5)
    run = simulate(ctrl, arm, ctrl.config, target, seed=5)
    out.mkdir(parents=True, exist_ok=True)
    export_c_step(ctrl, out, name="net", precision=precision, arm=arm)
    rows = np.hstack([run.target_measured, run.q, run.qd]).astype(np.float64 if precision == "double" else np.float32)
    (out / "run.bin").write_bytes(rows.tobytes())
    (out / "harness.c").write_text(STEP_HARNESS.replace("TYPE", precision))
    exe = out / "harness"
    cmd = [gcc, *flags, f"-I{out}", "-o", str(exe), str(out / "harness.c"), str(out / "net_step.c"), str(out / "net.c")]
    subprocess.run([*cmd, "-lm"], check=True)
    res = json.loads(
        subprocess.run(
            [str(exe), str(len(rows)), str(out / "run.bin"), str(passes)], capture_output=True, text=True, check=True
        ).stdout
    )
    res["python_guard_activations"] = run.guard_activations
    res["numpy_loop_controller_us_median"] = float(np.median(run.step_time_s) * 1e6)
    sizes = {}
    for src in ("net_step.c", "net.c"):
        obj = out / src.replace(".c", ".o")
        subprocess.run([gcc, *flags, "-fstack-usage", "-c", "-o", str(obj), str(out / src)], check=True, cwd=out)
        text, data, bss = (
            subprocess.run(["size", str(obj)], capture_output=True, text=True, check=True)
            .stdout.splitlines()[1]
            .split()[:3]
        )
        su = (out / src.replace(".c", ".su")).read_text() if (out / src.replace(".c", ".su")).exists() else ""
        stack = {ln.split("\t")[0].split(":")[-1]: int(ln.split("\t")[1]) for ln in su.splitlines() if ln.strip()}
        sizes[src] = {"text": int(text), "data": int(data), "bss": int(bss), "stack_bytes": stack}
    res["objects"] = sizes
    return res


def counts(ctrl) -> dict:
    sizes = [ctrl.n + 2 * ctrl.angles] + [ctrl.params[f"W{i}"].shape[1] for i in range(1, ctrl.depth + 2)]
    return {
        "layers": sizes,
        "multiply_adds": int(sum(a * b for a, b in zip(sizes[:-1], sizes[1:]))),
        "tanh": int(sum(sizes[1:])),
        "weight_bytes_double": int(8 * sum(a * b + b for a, b in zip(sizes[:-1], sizes[1:]))),
    }


def time_one(ctrl, precision: str, flags: list[str], old, out: Path, repeat: int) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    sources = [out / "net.c"]
    bodies = {"new": _pass("net_control")}
    extra = []
    if ctrl.residual is not None:  # "new": the network alone; "law": the controller's call, network and law
        plain = with_overrides(ctrl.config, {"policy.residual": "none", "policy.deploy_gate": 0.0})
        export_c(runtime.Controller(plain, ctrl.params, ctrl.scale, ctrl.u_max), out, name="net", precision=precision)
        export_network(ctrl, out, name="law", precision=precision)
        sources.append(out / "law.c")
        extra.append("-DWITH_LAW")
        bodies["law"] = _pass("law_control")
    else:
        export_c(ctrl, out, name="net", precision=precision)
    if old is not None:
        for fname, text in old(ctrl, "old", precision).items():
            if fname.startswith("old."):
                (out / fname).write_text(text)
        sources.append(out / "old.c")
        extra.append("-DWITH_OLD")
        bodies["old"] = _pass("old_control")
    bodies["floor"] = _pass("floor_call")
    bodies["peak"] = PEAK
    c = counts(ctrl)
    prelude = (
        PRELUDE.replace("TANH_SOURCE", tanh_source("fl", precision).replace("#include <stdint.h>", ""))
        .replace("TYPE", precision)
        .replace("MACS", str(c["multiply_adds"]))
        .replace("NTANH", str(c["tanh"]))
    )
    rng = np.random.default_rng(1)
    X = (rng.normal(size=(1024, ctrl.n)) * 0.3).astype(np.float64 if precision == "double" else np.float32)
    (out / "states.bin").write_bytes(X.tobytes())
    row = time_bodies(
        out, prelude, bodies, repeat, sources=tuple(sources), flags=(*flags, *extra), args=(str(out / "states.bin"),)
    )
    peak = row.pop("peak")
    row["peak_bound_ns"] = {k: v * c["multiply_adds"] for k, v in peak.items()}
    row["new_over_floor"] = row["new"]["median_ns"] / row["floor"]["median_ns"]
    row["new_over_peak_bound"] = row["new"]["median_ns"] / row["peak_bound_ns"]["median_ns"]
    if "old" in row:
        row["old_over_new"] = row["old"]["median_ns"] / row["new"]["median_ns"]
    if "law" in row:
        row["law_added_ns"] = row["law"]["median_ns"] - row["new"]["median_ns"]
    if shutil.which("size"):
        row["object_bytes"] = object_sizes(out / "net.c", flags)
    return row


def object_sizes(source: Path, flags) -> dict:
    """``text``, ``data``, ``bss`` bytes of ``source`` compiled with ``flags`` (``size``, Berkeley format)."""
    obj = source.with_suffix(".o")
    subprocess.run([shutil.which("gcc"), *flags, "-c", "-o", str(obj), str(source)], check=True)
    text, data, bss = (
        subprocess.run(["size", str(obj)], capture_output=True, text=True, check=True)
        .stdout.splitlines()[1]
        .split()[:3]
    )
    return {"text": int(text), "data": int(data), "bss": int(bss)}


def section(d: dict) -> str:
    lines = [
        "## The generated C network at the floor",
        "",
        "Time per call of `mu_0` as `rhnc export --format c` generates it (`new`), as it was generated before issue 20 "
        "(`old`), a hand-written kernel of the same multiply-adds and tanh count with nothing else (`floor`: the "
        "weights as one contiguous stream, 8 vector accumulators, the same tanh), and the multiply-adds alone at the "
        "vector units' register-to-register peak (`peak`: no weight traffic, no tanh); for a residual controller (the "
        "shipped iCub joint task) `new` is the network alone and `with law` the controller's call, network plus its "
        "damped-least-squares law (the arm's Jacobian, the solve, the clips). Medians of passes of "
        f"{d['calls_per_pass']} calls, ns; ratios of medians. Network shapes of the shipped configs, random weights. "
        "Flags: " + "; ".join(f"`{k}` = `{' '.join(v)}`" for k, v in FLAGS.items()) + ".",
        "",
        "| config | layers | madds | tanh | prec | flags | new [ns] | old [ns] | floor [ns] | peak [ns] | new/floor | old/new "
        "| with law [ns] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in d["controllers"].items():
        c = r["counts"]
        for prec in ("float", "double"):
            for fl in FLAGS:
                t = r[prec][fl]
                old = t.get("old", {}).get("median_ns")
                speedup = "" if old is None else f"{t['old_over_new']:.1f}"
                with_law = f"{t['law']['median_ns']:.0f}" if "law" in t else ""
                lines.append(
                    f"| {name} | {'-'.join(map(str, c['layers']))} | {c['multiply_adds']} | {c['tanh']} | {prec} | {fl} | "
                    f"{t['new']['median_ns']:.0f} | {'' if old is None else f'{old:.0f}'} | {t['floor']['median_ns']:.0f} | "
                    f"{t['peak_bound_ns']['median_ns']:.0f} | {t['new_over_floor']:.2f} | "
                    f"{speedup} | {with_law} |"
                )
    goals = [
        f"{name} {prec} {fl} {r[prec][fl]['new_over_floor']:.2f}"
        for name, r in d["controllers"].items()
        if name in GOAL_2X
        for prec in ("float", "double")
        for fl in FLAGS
    ]
    if goals:
        worst = max(float(g.split()[-1]) for g in goals)
        lines += [
            "",
            f"**Goal: within 2x of the floor** ({', '.join(n for n in GOAL_2X if n in d['controllers'])}): "
            f"new/floor {'; '.join(goals)}: the largest is {worst:.2f}, "
            + ("within the goal." if worst <= 2.0 else "beyond it."),
        ]
    config, prec, fl, ns = GOAL_NS
    if config in d["controllers"]:
        t = d["controllers"][config][prec][fl]
        call, what = (t["law"], "the call with its law") if "law" in t else (t["new"], "the call")
        lines += [
            "",
            f"**Goal: the {config} call under {ns / 1e3:g} us in {prec}** ({fl}, {what}): median "
            f"{call['median_ns']:.0f} ns, best pass {call['best_ns']:.0f} ns: "
            + ("within the goal." if call["median_ns"] < ns else "beyond it."),
        ]
    if "step" in d:
        lines += [
            "",
            "**The whole C step** (`rhnc.export.cstep`: estimator, projection, features, network, guard), replayed over "
            "a 10 s NumPy closed loop of the task, with random weights (whose commands saturate, so the arm meets its "
            "limits often and the Cartesian resolved rate iterates its active set more) or the trained controller "
            "(`trained`, benchmarks/results/), each step timed on its own: the median and p99 of "
            "the steps the guard left alone, and the guarded steps apart (the guard's Jacobi-SVD solve). Sizes from "
            "`size` (text includes the read-only weights; data and bss are 0: no writable globals) and `-fstack-usage`.",
            "",
            "| config | prec | flags | step median [ns] | p99 [ns] | guarded steps | guarded median [ns] | state [B] | "
            "step.o text [B] | network.o text [B] | stack: step + network [B] |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for config, per in d["step"].items():
            for prec, fl_ in per.items():
                for fl, r in fl_.items():
                    o = r["objects"]
                    stack = max(o["net_step.c"]["stack_bytes"].values(), default=0) + max(
                        o["net.c"]["stack_bytes"].values(), default=0
                    )
                    lines.append(
                        f"| {config} | {prec} | {fl} | {r['median_ns']:.0f} | {r['p99_ns']:.0f} | {r['guarded_steps']} | "
                        f"{r['guarded_median_ns']:.0f} | {r['state_bytes']} | {o['net_step.c']['text']} | {o['net.c']['text']} | {stack} |"
                    )
    lines += [
        "",
        f"tanh: largest error of the generated tanh against long-double tanhl: float {TANH_MAX_ERROR['float']['ulp']} ulp "
        f"(exhaustive over [0, 10]), double {TANH_MAX_ERROR['double']['ulp']} ulp (2e7 samples); `<math.h>`'s tanhf/tanh "
        "2.19/2.17 ulp measured the same way. `-D<NAME>_EXACT_TANH` uses `<math.h>`.",
        "",
        f"CPU: {d['cpu_flags']}.",
    ]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--repeat", type=int, default=None, help="passes per measurement")
    ap.add_argument(
        "--configs",
        nargs="+",
        default=None,
        metavar="CONFIG",
        help=f"network shapes to time (default: {' '.join(CONFIGS)})",
    )
    ap.add_argument(
        "--steps",
        nargs="+",
        default=STEP_CASES,
        metavar="CASE",
        help="whole C steps to time: CONFIG (random weights) or 'CONFIG trained' (its file in TRAINED)",
    )
    args = ap.parse_args()
    if shutil.which("gcc") is None:
        raise SystemExit("bench_c_floor needs gcc")
    repeat = args.repeat or (300 if args.quick else 2000)
    configs = args.configs or (CONFIGS[:2] if args.quick else CONFIGS)
    old = old_generator()
    flags_line = next((ln for ln in Path("/proc/cpuinfo").read_text().splitlines() if ln.startswith("flags")), "")
    vec = [f for f in ("sse2", "avx", "avx2", "fma", "avx512f") if f in flags_line.split()]
    mhz = next((ln.split(":")[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines() if "MHz" in ln), "?")
    data = {
        "calls_per_pass": 32,
        "passes": repeat,
        "cpu_flags": f"vector extensions {', '.join(vec)}; nominal {mhz} MHz",
        "tanh_max_error": TANH_MAX_ERROR,
        "old_generator_commit": BEFORE if old else None,
        "controllers": {},
    }
    with tempfile.TemporaryDirectory() as tmp:
        for config in configs:
            ctrl = random_controller(config)
            entry = {"counts": counts(ctrl)}
            for prec in ("float", "double"):
                entry[prec] = {}
                for fl, flags in FLAGS.items():
                    entry[prec][fl] = time_one(ctrl, prec, flags, old, Path(tmp) / f"{config}_{prec}_{fl}", repeat)
                    t = entry[prec][fl]
                    print(
                        f"{config:13s} {prec:6s} {fl:6s} new {t['new']['median_ns']:8.1f} ns  floor {t['floor']['median_ns']:7.1f}"
                        f"  peak {t['peak_bound_ns']['median_ns']:6.1f}  new/floor {t['new_over_floor']:.2f}"
                        + (f"  old {t['old']['median_ns']:8.1f}" if "old" in t else "")
                        + (f"  with law {t['law']['median_ns']:8.1f}" if "law" in t else ""),
                        flush=True,
                    )
            data["controllers"][config] = entry
        data["step"] = {}
        for config in args.steps:
            data["step"][config] = {}
            for prec in ("float", "double"):
                data["step"][config][prec] = {}
                for fl in ("O2", "native"):
                    r = time_step(
                        config, prec, FLAGS[fl], Path(tmp) / f"step_{config}_{prec}_{fl}", 20 if args.quick else 200
                    )
                    data["step"][config][prec][fl] = r
                    print(
                        f"step {config:13s} {prec:6s} {fl:6s} median {r['median_ns']:7.1f} ns  p99 {r['p99_ns']:7.1f}  "
                        f"guarded {r['guarded_steps']} steps, median {r['guarded_median_ns']:.0f} ns  state {r['state_bytes']} B",
                        flush=True,
                    )
    write_result("c_floor", data, section(data))


if __name__ == "__main__":
    main()
