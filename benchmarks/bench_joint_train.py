"""Joint-space tasks: training time and validation cost with the shipped settings, and closed-loop tracking.

For ``configs/planar_joint.toml`` and ``configs/icub_joint.toml``: train with the shipped settings (the
wall time includes JAX's compilation), then track, on the kinematic and the MuJoCo plants, a slow circle
(3 cm radius, 0.25 Hz, around the centre of the arm's workspace ball, in its first two axes) and the task's
Lissajous motion; and the same budget on the mean objective E[J] (``train.loss = "mean"``), tracked on the
kinematic plant, to show what the shipped log objective buys. Writes ``benchmarks/results/joint_train.json``
and ``.md``. The comparison with online NMPC and the suboptimality against the per-sample optimum are
``benchmarks/bench_joint.py``'s.

    python benchmarks/bench_joint_train.py [--quick]
    python benchmarks/bench_joint_train.py --ablation [--task T] [--steps N] [--variants NAME ...] [--samples S]

``--ablation`` trains the variants of issue 19 (``VARIANTS``: residual on the DLS law, teacher pre-training,
on-policy states, closed-loop model selection) on ``icub_joint`` (or ``--task``, e.g. ``panda_joint``: each
variant's overrides on top of that task's shipped config) and measures them (``benchmarks/_joint_ablation.py``);
writes ``benchmarks/results/joint_ablation.json`` and ``.md`` (``joint_ablation_<task>.*`` for another task;
table in ``benchmarks/RESULTS.md``, "Joint-space training ablation").
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_result  # noqa: E402
from rhnc.config import load_config, with_overrides  # noqa: E402
from rhnc.factory import arm_for  # noqa: E402
from rhnc.online.loop import simulate  # noqa: E402
from rhnc.online.targets import circle_target, target_trajectory  # noqa: E402
from rhnc.policy.files import save_controller  # noqa: E402
from rhnc.policy.runtime import Controller  # noqa: E402
from rhnc.problems.joint import build_joint_problem  # noqa: E402
from rhnc.training.trainer import train  # noqa: E402

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
RESULTS = Path(__file__).resolve().parent / "results"
KEYS = (
    "rms_error_m",
    "rms_error_after_1s_m",
    "max_error_m",
    "joint_limit_violations",
    "guard_activations",
    "step_time_us_median",
    "step_time_us_p99",
)


def train_and_track(name: str, cfg, plants: tuple[str, ...], label: str, rows: list[str]) -> dict:
    """Train ``cfg``, then track the circle and the Lissajous motion on ``plants``; table rows go to ``rows``."""
    t0 = time.perf_counter()
    trained = train(cfg)
    total = time.perf_counter() - t0
    ctrl, arm = Controller.from_trained(trained), arm_for(cfg)
    task = {
        "steps": trained.steps_done,
        "hidden": cfg.policy.hidden,
        "batch": cfg.train.batch,
        "loss": cfg.train.loss,
        "train_wall_s": total,
        "val_cost": trained.val_cost,
        "reference_cost": trained.reference_cost,
        "runs": {},
    }
    print(
        f"{name} ({label}): {trained.steps_done} steps in {total:.0f} s, validation cost {trained.val_cost:.4g} "
        f"(reference law {trained.reference_cost:.4g})",
        flush=True,
    )
    for plant in plants:
        pcfg = with_overrides(cfg, {"plant.model": plant})
        motions = {
            "circle": (0.0, circle_target(arm, 8.0, cfg.dynamics.dt, axes=(0, 1))),
            "lissajous": target_trajectory(pcfg, arm, kind="lissajous"),
        }
        for motion, (start, target) in motions.items():
            m = simulate(ctrl, arm, pcfg, target, t0=start).metrics
            task["runs"][f"{motion}/{plant}"] = {k: m[k] for k in KEYS}
            rows.append(
                f"| {name} | {label} | {motion} | {plant} | {1e3 * m['rms_error_after_1s_m']:.1f} | "
                f"{1e3 * m['max_error_m']:.1f} | {m['joint_limit_violations']} | {m['guard_activations']} | "
                f"{m['step_time_us_median']:.1f} |"
            )
            print(rows[-1], flush=True)
    return task


# The ablation of issue 19: each variant's overrides on top of the task's shipped config (configs/icub_joint.toml
# ships ICUB_SHIPPED, configs/panda_joint.toml the PANDA recipe). PLAIN undoes every training aid either task
# ships (the Panda's closed-loop objective, selection and law gain too), so the variants built on it mean the
# same on both tasks. policy.deploy_gate is set on a controller after training (configs/icub_joint.toml ships one):
# every variant is measured without it (UNGATED, as the rows were measured before it existed) but the one that
# sets it, the shipped row.
UNGATED = {"policy.deploy_gate": 0.0}
PLAIN = {
    **UNGATED,
    "policy.residual": "none",
    "policy.residual_gain": 10.0,  # the law's reference gain (a residual's; the pseudo-inverse baseline's)
    "train.pretrain_steps": 0,
    "train.onpolicy_fraction": 0.0,
    "train.imitation_weight": 0.0,
    "train.onpolicy_labels": 0,
    "train.closed_loop_weight": 0.0,
    "train.select": "last",
    "train.learning_rate": 0.003,
    "train.steps": 6000,
}
# the recipe before the closed-loop fine-tune phase shipped: no phase, no selection, chunks of 100 steps
NO_PHASE = {"train.finetune_steps": 0, "train.select": "last", "train.eval_every": 100, "train.closed_loop_truncate": 0}
RESIDUAL = {**PLAIN, **NO_PHASE, "policy.residual": "dls"}
# the teacher's recipe: imitation of the batch optimum, then the ERIM objective at a tenfold smaller step
TEACHER = {
    "train.pretrain_steps": 1500,
    "train.teacher_iterations": 40,
    "train.learning_rate": 0.0003,
    "train.imitation_weight": 0.0,
    "train.onpolicy_labels": 0,
}
ONPOLICY = {"train.onpolicy_fraction": 0.3, "train.onpolicy_every": 200}
# configs/panda_joint.toml's recipe: ERIM from the law at 1e-3 with on-policy states, the closed-loop objective
# beside it and closed-loop selection, no teacher
SELECTION = {"train.select": "closed_loop", "train.select_every": 100}
PANDA = {
    **RESIDUAL,
    **ONPOLICY,
    **SELECTION,
    "train.closed_loop_weight": 3.0,
    "train.learning_rate": 0.001,
    "train.steps": 600,
}
# four phases: 300 steps at 3e-4, then 300 at 3e-3 three times, each from a fresh Adam
FOUR_PHASES = {"train.finetune_steps": [300, 300, 300, 300], "train.finetune_learning_rate": [3e-4, 3e-3, 3e-3, 3e-3]}
# the variant configs/icub_joint.toml ships (tested: its overrides change nothing there)
ICUB_SHIPPED = "DAgger + fine-tune phases, 300 steps at 3e-4 then 300 at 3e-3 three times, 1 cm deploy gate"
VARIANTS = {
    "plain (before issue 19)": {**PLAIN, **NO_PHASE},
    "residual on DLS": {**RESIDUAL, "train.steps": 1000},
    "residual + on-policy": {**RESIDUAL, **ONPOLICY, "train.steps": 800},
    "plain + teacher": {**PLAIN, **NO_PHASE, **TEACHER, "train.steps": 600},
    "residual + teacher": {**RESIDUAL, **TEACHER, "train.steps": 600},
    "residual + teacher + on-policy": {**RESIDUAL, **TEACHER, **ONPOLICY, "train.steps": 600},
    # DAgger proper: the teacher's labels on the on-policy states, an imitation term kept with a decaying weight
    "residual + teacher + on-policy + DAgger": NO_PHASE,
    # the networks returned are the candidate of least closed-loop cost on held-out motions (rhnc.training.select)
    "DAgger + closed-loop selection": {**NO_PHASE, "train.select": "closed_loop", "train.select_every": 100},
    # beside the ERIM objective, the closed loops' own cost on the on-policy bank (backprop through the JAX loop)
    "DAgger + closed-loop selection + closed-loop objective": {
        **NO_PHASE,
        "train.select": "closed_loop",
        "train.select_every": 100,
        "train.closed_loop_weight": 3.0,
    },
    # the Panda's from-scratch recipe (no teacher, the law as the start) with the closed-loop objective's gradient
    # cut every 25 control steps (train.closed_loop_truncate: the whole loop's gradient explodes on the iCub)
    "residual + on-policy + truncated closed-loop objective (no teacher)": {
        **RESIDUAL,
        **ONPOLICY,
        "train.learning_rate": 0.001,
        "train.steps": 600,
        "train.closed_loop_weight": 1.0,
        "train.closed_loop_truncate": 25,
        "train.select": "closed_loop",
        "train.select_every": 50,
    },
    # DAgger, then a second phase (train.finetune_steps): 300 steps of ERIM + the truncated closed-loop objective
    # from a fresh Adam at 3e-4, imitation off, the phase's candidates selected every 50 steps
    "DAgger + fine-tune phase, 300 steps at 3e-4": {"train.finetune_steps": 300, "train.finetune_learning_rate": 3e-4},
    # the same phase twice as long (its candidates were still falling at 300 steps)
    "DAgger + fine-tune phase, 600 steps at 3e-4": {"train.finetune_steps": 600, "train.finetune_learning_rate": 3e-4},
    # the phase at a larger step: ten times (at 1e-2 the bank's cost rose above the law's: not a row)
    "DAgger + fine-tune phase, 300 steps at 3e-3": {"train.finetune_steps": 300, "train.finetune_learning_rate": 3e-3},
    "DAgger + fine-tune phase, 600 steps at 1e-3": {"train.finetune_steps": 600, "train.finetune_learning_rate": 1e-3},
    # two phases, each from a fresh Adam: the 3e-4 phase, then 300 steps at 3e-3 from the networks it returned
    "DAgger + fine-tune phases, 300 steps at 3e-4 then 300 at 3e-3": {
        "train.finetune_steps": [300, 300],
        "train.finetune_learning_rate": [3e-4, 3e-3],
    },
    # a third phase like the second: a warm restart of Adam at 3e-3 from the networks the second returned
    "DAgger + fine-tune phases, 300 steps at 3e-4 then 300 at 3e-3 twice": {
        "train.finetune_steps": [300, 300, 300],
        "train.finetune_learning_rate": [3e-4, 3e-3, 3e-3],
    },
    # a fourth, again a warm restart of Adam at 3e-3 (the bank's cost was still falling at the third's end)
    "DAgger + fine-tune phases, 300 steps at 3e-4 then 300 at 3e-3 three times": FOUR_PHASES,
    # the same networks with a task-space gate set after training (policy.deploy_gate): the residual's
    # end-effector part shrunk within 1 cm of the target, where it held the arm ~1 mm off
    ICUB_SHIPPED: {**FOUR_PHASES, "policy.deploy_gate": 0.01},
    "Panda recipe: residual + on-policy + closed-loop objective + selection (panda_joint shipped)": PANDA,
    "Panda recipe without selection": {**PANDA, "train.select": "last"},
    "Panda recipe without the closed-loop objective": {**PANDA, "train.closed_loop_weight": 0.0},
    # the same recipe on a law three times faster (policy.residual_gain): the law alone reaches from rest sooner;
    # not shipped: with the cameras in the loop its circle is 16 mm off and it never recovers from the occlusion
    "Panda recipe on the law at gain 30 (not shipped)": {**PANDA, "policy.residual_gain": 30.0},
}


def _us(t: float | None) -> str:
    """A C call's time [us], or "-" without a C compiler."""
    return "-" if t is None else f"{t:.2f}"


def _ablation_row(name: str, r: dict) -> str:
    c = r["circle_mm"]
    cpu = f"{r['train_cpu_s']:.0f}" if "train_cpu_s" in r else "-"  # not recorded by the first runs
    applied = (  # measured since the tail phase (train.tail_steps)
        f"{100 * r['applied_median']:.1f}% / {100 * r['applied_mean_ratio']:.1f}% / {100 * r['applied_decile_near']:.1f}%"
        if "applied_median" in r
        else "-"
    )
    return (
        f"| {name} | {r['steps']} | {r['train_wall_s']:.0f} ({cpu}) | {r['val_cost']:.4g} | {100 * r['median']:.1f}% | "
        f"{100 * r['decile_near']:.1f}% | {100 * r['mean_ratio']:.1f}% | {applied} | {r['cost_vs_nmpc']:.3f} | "
        f"{r['per_run_max']:.2f} | {r['cost_vs_pd']:.3f} | {r['runs_beating_pd']}/{r['runs']} | "
        f"{c['xy']:.2f} / {c['xz']:.2f} / {c['yz']:.2f} | {r['guard']} / {r['guard_nmpc']} | {r['violations']} | "
        f"{_us(r.get('c_call_us'))} |"
    )


def ablation(
    steps: int | None, variants: list[str], samples: int, save: Path | None = None, task: str = "icub_joint"
) -> None:
    """Train every variant of :data:`VARIANTS` on ``task`` (``steps`` ERIM steps each if given, else the
    variant's own) and measure it (:mod:`_joint_ablation`): per-state excess over IPOPT's optimum on ``samples``
    held-out states, the decile nearest the target, closed-loop cost against cached joint NMPC and the
    pseudo-inverse law (3 motions x 2 seeds x 6 s, kinematic plant), circles in the three coordinate planes.
    Writes ``benchmarks/results/joint_ablation.json`` and ``.md`` from the measured numbers, keeping the rows
    of variants measured before and not run now (each row says when it was measured). ``save``: a directory
    the trained controllers are written to (``<variant>.npz``, for ``bench_joint.py --controller``)."""
    import json
    import os

    from _joint_ablation import c_calls_us, excess, nmpc_runs, runs_of, summarise

    base_cfg = load_config(CONFIGS / f"{task}.toml")
    base = nmpc_runs(base_cfg)
    result = "joint_ablation" if task == "icub_joint" else f"joint_ablation_{task}"
    old = RESULTS / f"{result}.json"
    data = json.loads(old.read_text()).get("variants", {}) if old.exists() else {}
    for name in variants:
        over = {**UNGATED, **VARIANTS[name], **({} if steps is None else {"train.steps": steps})}
        cfg = with_overrides(base_cfg, over)
        problem = build_joint_problem(cfg)
        load0, t0, cpu0 = os.getloadavg()[1], time.perf_counter(), time.process_time()
        trained = train(cfg)
        wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
        ctrl = Controller.from_trained(trained)
        if save is not None:
            save_controller(save / f"{re.sub('[^a-z0-9]+', '_', name.lower()).strip('_')}.npz", trained)
        r = {
            "overrides": over,
            "steps": trained.steps_done,
            "train_wall_s": wall,
            "train_cpu_s": cpu,  # all threads of the process: the load of other jobs does not inflate it
            "val_cost": trained.val_cost,
            "load_average_5min": [load0, os.getloadavg()[1]],
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            # closed-loop selection's candidates (step -1: the law) and their cost on its held-out bank
            "selection": {k: trained.history[k] for k in ("select_step", "select_cost") if k in trained.history},
        }
        r.update(excess(ctrl, problem, samples, cfg.train.seed))
        r.update(summarise(runs_of(ctrl, cfg, problem), base))
        data[name] = r
        print(_ablation_row(name, r), flush=True)
    # read again: another process may have written rows since this one started (concurrent ablations of a task)
    data = {
        **(json.loads(old.read_text()).get("variants", {}) if old.exists() else {}),
        **{n: data[n] for n in variants},
    }
    # the C call per structure (the task's with a variant's networks and inputs; training fields do not enter
    # the C), timed in this run for every row and beside the task's networks with and without the law
    structure = {
        n: with_overrides(
            base_cfg, {**UNGATED, **{k: v for k, v in r["overrides"].items() if k.startswith(("policy.", "joint."))}}
        )
        for n, r in data.items()
    }
    refs = {r: with_overrides(base_cfg, {**UNGATED, "policy.residual": r}) for r in ("none", "dls")}
    cfgs = {(c.policy, c.joint.features): c for c in [*structure.values(), *refs.values()]}
    timed = c_calls_us(cfgs)
    for n, c in structure.items():
        data[n]["c_call_us"] = timed[(c.policy, c.joint.features)]
    plain_c, shipped_c = (timed[(c.policy, c.joint.features)] for c in refs.values())
    rows = [_ablation_row(name, data[name]) for name in VARIANTS if name in data]
    law = summarise(base["pd"], base)
    nmpc_circle = {k[7:]: 1e3 * v["rms_error_after_1s_m"] for k, v in base["nmpc"].items() if k.startswith("circle")}
    md = [
        f"## Joint-space training ablation ({task})",
        "",
        f"`python benchmarks/bench_joint_train.py --ablation{'' if task == 'icub_joint' else ' --task ' + task}` "
        "(`benchmarks/_joint_ablation.py`): each variant of "
        f"issue 19's training aids on `configs/{task}.toml` (overrides in `VARIANTS`), one run each, seed 0. "
        "Excess columns: `J_nn / J_opt - 1` on "
        f"{samples} held-out states against IPOPT's multi-start optimum (the decile nearest the target is "
        f"{max(samples // 10, 1)} states: noisy); first command: the same excess of the networks' first command "
        "followed by the optimal remaining T - 1 stages (IPOPT from the state it leads to), the part of the "
        "networks that acts on line (the later stages enter `J_nn` but never the closed loop); cost columns: the joint problem's stage cost summed over 3 motions "
        "(Lissajous, random acceleration, jumps) x 2 seeds x 6 s on the kinematic plant, against NMPC (sqp-hpipm, "
        f"tol {base['tol']:g}) and the pseudo-inverse (DLS) law; circles: 3 cm, 0.25 Hz about the workspace centre, "
        "RMS after 1 s; guard activations over all runs, the network's / NMPC's; C call: the generated C (double, "
        "a residual's with its law) of the variant's structure, per call on 256 held-out states, the least median of ten rounds that "
        "time every structure in turn, timed for every row in the run that wrote this table (untrained networks of the variant's shapes: "
        "the C is branch free, its time depends on layers, inputs and law, not on the weights). Training wall time (and the "
        "process's CPU time over all threads, which other jobs' load does not inflate) includes the teacher's "
        "solve and pre-training and JAX's compilation, on 2 shared cores with other jobs beside it (5-minute load "
        "averages before and after each run: "
        + "; ".join(f"{k} {v['load_average_5min'][0]:.1f}-{v['load_average_5min'][1]:.1f}" for k, v in data.items())
        + "): loaded-machine times, not the 15-minute budget's.",
        "",
        f"References: NMPC 1.000 (circle {nmpc_circle['xy']:.2f} / {nmpc_circle['xz']:.2f} / "
        f"{nmpc_circle['yz']:.2f} mm); pseudo-inverse law {law['cost_vs_nmpc']:.3f} x NMPC (per run at most "
        f"{law['per_run_max']:.2f}, circle {law['circle_mm']['xy']:.2f} / {law['circle_mm']['xz']:.2f} / "
        f"{law['circle_mm']['yz']:.2f} mm); the task's networks as the command (no law) in C {_us(plain_c)} us "
        f"per call, with the law {_us(shipped_c)} us (timed beside the rows).",
        "",
        "| variant | ERIM steps | wall (CPU) [s] | validation cost | median excess | decile nearest | E-ratio - 1 | "
        "first command: median / E-ratio / nearest | cost / NMPC | worst run / NMPC | cost / law | runs below law | "
        "circle xy / xz / yz [mm] | guard (nn / NMPC) | violations | C call [us] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        *rows,
        "",
        "Variants of `VARIANTS` without a row were not run in this record (each run of the shipped budget takes "
        "20 minutes or more on the loaded machine)"
        + (
            "; the previous session measured them with the same protocol "
            "(table: `git show e960ab3:benchmarks/results/joint_ablation.md`)"
            if task == "icub_joint"
            else ""
        )
        + ". `--variants` with no name rewrites this table from the JSON.",
    ]
    write_result(result, {"samples": samples, "law": law, "variants": data}, "\n".join(md))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="300 training steps, kinematic plant only")
    ap.add_argument("--ablation", action="store_true", help="issue 19's ablation on icub_joint (VARIANTS)")
    ap.add_argument(
        "--steps", type=int, default=None, help="--ablation: ERIM steps of every variant (default: each its own)"
    )
    ap.add_argument("--samples", type=int, default=100, help="--ablation: held-out states for the excess")
    ap.add_argument("--variants", nargs="*", default=list(VARIANTS), help="--ablation: which variants")
    ap.add_argument("--save", type=Path, default=None, help="--ablation: write the trained controllers here")
    ap.add_argument("--task", default="icub_joint", help="--ablation: the joint task (configs/<task>.toml)")
    args = ap.parse_args()
    if args.ablation:
        ablation(args.steps, args.variants, args.samples, args.save, args.task)
        return
    data, rows = {"quick": args.quick, "tasks": {}, "mean_objective": {}}, []
    plants = ("kinematic",) if args.quick else ("kinematic", "mujoco")
    for name in ("planar_joint", "icub_joint"):
        cfg = load_config(CONFIGS / f"{name}.toml")
        if args.quick:
            cfg = with_overrides(cfg, {"train.steps": 300, "train.eval_every": 100})
        data["tasks"][name] = train_and_track(name, cfg, plants, "shipped", rows)
        # the same budget on the mean cost E[J]: what the log objective buys
        mean = with_overrides(cfg, {"train.loss": "mean"})
        data["mean_objective"][name] = train_and_track(name, mean, ("kinematic",), "loss = mean", rows)
    md = [
        "## Joint-space control: training and tracking",
        "",
        "Shipped settings, and the same budget with the mean objective `E[J]` instead of the shipped "
        "`E[log(J + eps)]` (`train.loss`):",
        "",
        "| task | objective | steps | batch | hidden | wall time [s] | validation cost (mean J) | reference law's cost |",
        "|---|---|---|---|---|---|---|---|",
    ]
    md += [
        f"| {k} | {v['loss']} | {v['steps']} | {v['batch']} | {v['hidden']} | {v['train_wall_s']:.0f} | "
        f"{v['val_cost']:.4g} | {v['reference_cost']:.4g} |"
        for group in ("tasks", "mean_objective")
        for k, v in data[group].items()
    ]
    md += [
        "",
        "Closed loop (circle: 3 cm radius, 0.25 Hz; RMS after the first second):",
        "",
        "| task | training | motion | plant | RMS [mm] | max [mm] | violations | guard activations | step [us] |",
        "|---|---|---|---|---|---|---|---|---|",
        *rows,
    ]
    write_result("joint_train", data, "\n".join(md))


if __name__ == "__main__":
    main()
