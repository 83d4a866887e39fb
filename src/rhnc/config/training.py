"""The sections of what is trained and how, ``[policy]`` (the stage networks, a residual on a law) and ``[train]``
(the optimiser, the teacher, on-policy states, closed-loop objective and selection, fine-tune phases): frozen
dataclasses, their fields' ranges and documentation kept as metadata (:func:`rhnc.config.fields._f`)."""

from __future__ import annotations

from dataclasses import dataclass

from rhnc.config.fields import OPTIMIZERS, _f

__all__ = ["PolicySection", "TrainSection"]


@dataclass(frozen=True)
class PolicySection:
    hidden: int | tuple = _f(
        32,
        ge=1,
        le=4096,
        doc="hidden units nu of every stage network: one number (one hidden "
        "layer, the paper's) or a list, one entry per hidden layer",
    )
    residual: str = _f(
        "none",
        choices=("none", "dls"),
        doc="joint tasks: 'dls' makes the networks a residual on the damped-least-squares law, "
        "u = clip(u_law + residual_scale U tanh(net)) (rhnc.policy.residual); 'none': the networks are the command",
    )
    residual_scale: float = _f(1.0, gt=0.0, le=2.0, doc="residual: its largest share rho of the bound U")
    residual_gain: float = _f(
        10.0,
        gt=0.0,
        le=1000.0,
        doc="residual: the law's gain k [1/s] in J^# (k e + w) (10: the pseudo-inverse baseline's; higher tracks "
        "closer, the law's clip bounds the far reaches)",
    )
    residual_gate: float = _f(
        0.0,
        ge=0.0,
        le=1.0,
        doc="residual: shrinks it near the target by ||e|| / sqrt(||e||^2 + gate^2) [m]; 0: no shrinking",
    )
    deploy_gate: float = _f(
        0.0,
        ge=0.0,
        le=1.0,
        doc="residual: a task-space gate [m] set on line only, after training (the networks are trained without "
        "it): the residual's end-effector part J^# J u_net shrunk by ||e|| / sqrt(||e||^2 + deploy_gate^2), so "
        "that its push off the target cannot hold the arm there; 0: none. Needs residual_gate = 0",
    )
    residual_gate_space: str = _f(
        "all",
        choices=("all", "task"),
        doc="residual: what the gate shrinks: 'all' the whole residual, 'task' only its part J^# J that moves the "
        "end effector (its null-space part, posture, passes whole)",
    )

    @property
    def layers(self) -> tuple[int, ...]:
        """Hidden-layer widths, first to last."""
        return self.hidden if isinstance(self.hidden, tuple) else (self.hidden,)


@dataclass(frozen=True)
class TrainSection:
    steps: int = _f(3000, ge=1, doc="optimisation steps")
    batch: int = _f(256, ge=1, doc="initial states drawn afresh at every step")
    optimizer: str = _f(
        "adam",
        choices=OPTIMIZERS,
        doc="adam with a decaying step, the paper's stochastic gradient, or Gauss-Newton "
        "(Levenberg-Marquardt, for stiff sum-of-squares costs such as minimum jerk)",
    )
    learning_rate: float = _f(0.003, gt=0.0, le=10.0, doc="initial step size (alpha0 for sgd)")
    lr_final: float = _f(0.01, gt=0.0, le=1.0, doc="adam: final step size as a fraction of the initial one")
    momentum: float = _f(0.9, ge=0.0, le=1.0, doc="sgd: momentum eta of eq. (10)")
    rm_c: float = _f(1000.0, gt=0.0, le=1e9, doc="sgd: Robbins-Monro step alpha0 * c / (c + k)")
    loss: str = _f(
        "mean",
        choices=("mean", "log"),
        doc="training objective: the mean cost E[J] (eq. 8), or the mean log cost E[log(J + eps)], which "
        "weighs every sample by its own scale (the per-sample optimum is the same; small-cost states count)",
    )
    loss_eps: float = _f(1e-4, gt=0.0, le=1e6, doc="log loss: eps of log(J + eps)")
    pretrain_steps: int = _f(0, ge=0, le=1000000, doc="joint tasks: imitation steps on the teacher's optima first")
    pretrain_learning_rate: float = _f(0.003, gt=0.0, le=10.0, doc="pretraining: Adam's initial step size")
    teacher_states: int = _f(2048, ge=16, le=1000000, doc="pretraining: states solved by the batch optimiser")
    teacher_iterations: int = _f(30, ge=1, le=10000, doc="pretraining: Levenberg-Marquardt iterations per state")
    onpolicy_fraction: float = _f(
        0.0,
        ge=0.0,
        le=0.95,
        doc="joint tasks: share of every batch drawn from the states the current networks' closed loops visit "
        "on generated target motions (rhnc.training.onpolicy), re-collected every onpolicy_every steps; 0: none",
    )
    onpolicy_every: int = _f(500, ge=1, le=1000000, doc="on-policy states re-collected every this many steps")
    teacher_dtype: str = _f("float32", choices=("float32", "float64"), doc="pretraining: the teacher's float type")
    imitation_weight: float = _f(
        0.0,
        ge=0.0,
        le=1e6,
        doc="joint tasks: weight w0 of the imitation term kept beside the ERIM objective after pretraining, "
        "w0 * imitation_final**(k / steps) at step k (rhnc.training._imitation); 0: none",
    )
    imitation_final: float = _f(0.01, gt=0.0, le=1.0, doc="imitation term: final weight as a fraction of w0")
    onpolicy_labels: int = _f(
        0,
        ge=0,
        le=100000,
        doc="joint tasks: on-policy states labelled by the batch optimiser at each re-collection and added to "
        "the imitation set (DAgger; needs imitation_weight > 0 and onpolicy_fraction > 0); 0: none",
    )
    select: str = _f(
        "last",
        choices=("last", "closed_loop"),
        doc="joint tasks: the networks returned: the last, or the "
        "candidate (the law, the start, every select_every steps) whose closed loop costs least on held-out "
        "target motions (rhnc.training.select)",
    )
    select_every: int = _f(100, ge=1, le=1000000, doc="closed-loop selection: a candidate every this many steps")
    select_motions: int = _f(24, ge=1, le=10000, doc="closed-loop selection: held-out target motions (6 s each)")
    closed_loop_weight: float = _f(0.0, ge=0.0, le=1e6, doc="joint tasks: weight of the mean log closed-loop cost")
    closed_loop_truncate: int = _f(
        0, ge=0, le=1000000, doc="closed-loop objective: gradient cut every this many steps (0: the whole loop)"
    )
    closed_loop_window: int = _f(
        0,
        ge=0,
        le=1000000,
        doc="closed-loop objective: the mean log cost of every window of this many control steps, so the "
        "tracking between transients counts (0: the log of each motion's whole cost)",
    )
    finetune_steps: int | tuple = _f(
        0,
        ge=0,
        le=1000000,
        doc="joint tasks: a phase of this many steps after `steps` (rhnc.training.trainer), or a list, one phase "
        "after another",
    )
    finetune_learning_rate: float | tuple = _f(
        0.0003,
        gt=0.0,
        le=10.0,
        doc="fine-tune phase: its fresh Adam's step size (a list: one per phase of finetune_steps)",
    )
    finetune_closed_loop_weight: float = _f(1.0, gt=0.0, le=1e6, doc="fine-tune phase: its closed_loop_weight")
    tail_steps: int = _f(
        0,
        ge=0,
        le=1000000,
        doc="a last phase of this many ERIM steps on stages 1..T-1 only, stage 0 (the one network run on line) "
        "frozen: the whole chain's finite-horizon cost falls, the closed loop stays bit for bit (rhnc.training."
        "trainer); 0: none",
    )
    tail_learning_rate: float = _f(0.003, gt=0.0, le=10.0, doc="tail phase: its fresh Adam's step size")
    validation: int = _f(2048, ge=1, doc="size of the fixed validation set")
    eval_every: int = _f(100, ge=1, doc="validation cost computed every this many steps")
    seed: int = _f(0, ge=0, doc="seed of initialisation and sampling")
    dtype: str = _f(
        "float32",
        choices=("float32", "float64"),
        doc="floating-point type of training (float64 turns on JAX's x64 mode for the whole process)",
    )
    cg_iterations: int = _f(100, ge=1, doc="gauss_newton: conjugate-gradient iterations per step")
    lm_damping: float = _f(1.0, gt=0.0, doc="gauss_newton: initial damping, a multiple of the mean curvature")
    devices: int | str = _f(
        1,
        ge=1,
        le=4096,
        doc="devices one training is split across (the batch and the validation "
        "set are divided among them; both must be multiples of the count), or 'all' JAX sees",
    )

    @property
    def finetune_phases(self) -> tuple[tuple[int, float], ...]:
        """``(steps, learning rate)`` of each fine-tune phase in order (``finetune_steps``, ``finetune_learning_rate``;
        none when the steps are 0; the config's rules check that the two lists are as long)."""
        steps = self.finetune_steps if isinstance(self.finetune_steps, tuple) else (self.finetune_steps,)
        lr = self.finetune_learning_rate
        rates = lr if isinstance(lr, tuple) else (lr,) * len(steps)
        return tuple((n, r) for n, r in zip(steps, rates) if n > 0)
