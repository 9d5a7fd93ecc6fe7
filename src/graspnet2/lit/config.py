"""Typed optimiser and learning-rate schedule settings of :class:`GraspLitModule`.

The defaults are the paper's (section V): SGD, a fixed learning rate of 1e-4, momentum 0.9;
the weight decay printed as "2^-5" is read as 2e-5 (docs/training.md gives the measurements).
"""

from __future__ import annotations

from collections.abc import Iterable

import torch

from graspnet2.lit.errors import LitConfigError
from graspnet2.validation import checked, frozen_config

OPTIMIZERS = ("sgd", "adam", "adamw")
SCHEDULERS = ("none", "cosine", "step")
INTERVALS = ("epoch", "step")

PAPER_WEIGHT_DECAY = 2e-5
"""The paper's "2^-5", read as 2e-5: 2^-5 = 0.03125 starts the paper network with an L2 penalty
~100x its loss and measurably hurt the score and category terms (docs/training.md)."""


@frozen_config(LitConfigError, prefix="optimizer ", coerce=True)
class OptimizerConfig:
    """The optimiser (conf/lit/default.yaml).

    Attributes:
        name: ``"sgd"`` (paper), ``"adam"`` (L2 penalty added to the gradient, as in
            ``torch.optim.Adam``) or ``"adamw"`` (decoupled weight decay).
        lr: learning rate (> 0).
        momentum: SGD momentum in [0, 1) (ignored by Adam).
        weight_decay: >= 0; applied to every parameter.
        betas: Adam's two decay rates, each in [0, 1) (ignored by SGD).
        nesterov: Nesterov momentum (SGD only; needs momentum > 0).

    Raises:
        LitConfigError: for an unknown name or a value out of range.
    """

    name: str = checked("sgd", choices=OPTIMIZERS)
    lr: float = checked(1e-4, gt=0)
    momentum: float = checked(0.9, ge=0, lt=1)
    weight_decay: float = checked(PAPER_WEIGHT_DECAY, ge=0)
    betas: tuple[float, float] = checked((0.9, 0.999), ge=0, lt=1)
    nesterov: bool = checked(False)

    def __post_init__(self) -> None:
        if self.nesterov and (self.name != "sgd" or self.momentum == 0.0):
            raise LitConfigError("nesterov needs name='sgd' and momentum > 0")

    def build(self, params: Iterable[torch.nn.Parameter]) -> torch.optim.Optimizer:
        """The torch optimiser over ``params``."""
        if self.name == "sgd":
            return torch.optim.SGD(
                params,
                lr=self.lr,
                momentum=self.momentum,
                weight_decay=self.weight_decay,
                nesterov=self.nesterov,
            )
        cls = torch.optim.Adam if self.name == "adam" else torch.optim.AdamW
        return cls(params, lr=self.lr, betas=self.betas, weight_decay=self.weight_decay)


@frozen_config(LitConfigError, prefix="scheduler ", coerce=True)
class SchedulerConfig:
    """An optional learning-rate schedule (the paper uses none: a fixed learning rate).

    Attributes:
        name: ``"none"``, ``"cosine"`` (cosine annealing to ``min_lr`` over ``t_max``) or
            ``"step"`` (multiply by ``gamma`` every ``step_size``).
        interval: ``"epoch"`` or ``"step"``: the unit of ``t_max`` and ``step_size``.
        t_max: cosine period; None = the whole run (the Trainer's max_epochs, or its estimated
            optimiser steps when ``interval="step"``).
        min_lr: the cosine floor (>= 0).
        step_size: ``"step"`` period (>= 1).
        gamma: ``"step"`` factor in (0, 1].

    Raises:
        LitConfigError: for an unknown name or a value out of range.
    """

    name: str = checked("none", choices=SCHEDULERS)
    interval: str = checked("epoch", choices=INTERVALS)
    t_max: int | None = checked(None, ge=1)
    min_lr: float = checked(0.0, ge=0)
    step_size: int = checked(30, ge=1)
    gamma: float = checked(0.1, gt=0, le=1)

    def build(
        self, optimizer: torch.optim.Optimizer, run_length: int | None = None
    ) -> torch.optim.lr_scheduler.LRScheduler | None:
        """The torch scheduler, or None for ``"none"``.

        Args:
            optimizer: the optimiser to schedule.
            run_length: the run in ``interval`` units, used when ``t_max`` is None.

        Raises:
            LitConfigError: for a cosine schedule without ``t_max`` or a run length.
        """
        if self.name == "none":
            return None
        if self.name == "step":
            return torch.optim.lr_scheduler.StepLR(
                optimizer, step_size=self.step_size, gamma=self.gamma
            )
        t_max = self.t_max if self.t_max is not None else run_length
        if t_max is None or t_max < 1:
            raise LitConfigError(
                "a cosine schedule needs t_max, or a Trainer with max_epochs / max_steps set"
            )
        return torch.optim.lr_scheduler.CosineAnnealingLR(
            optimizer, T_max=int(t_max), eta_min=self.min_lr
        )


@frozen_config(LitConfigError, prefix="distill ", coerce=True)
class DistillConfig:
    """Self-distillation of the symmetry-averaged answer (docs/model_card.md, "Distilling the
    symmetry average").

    The network's answer averaged over turned copies of its input (``nn/symmetries.py``) has
    more valid rotations than one pass. With ``weight > 0`` a frozen copy of the network, with
    the weights of ``teacher_checkpoint`` and in eval mode, gives that average for every
    training batch, and its bin probabilities (read in the student's tangent frame) become a
    second, soft target of the rotation bins: ``weight`` x the mean binary cross-entropy over
    the points with a rotation label or an averaged P_category above ``min_teacher_prob``.
    The teacher never trains, so resuming a run gets the same targets. The targets are read in
    the tangent frame of the student's predicted normal, the frame its bins are decoded in at
    inference (the labels' bins are about the label normal: where the two normals differ, the
    two targets are about slightly different frames).

    Attributes:
        weight: the term's weight in the total (0: off).
        teacher_checkpoint: a train.py checkpoint or release export of this run's network
            (required with ``weight > 0``; usually the run's ``init_weights``).
        passes: the teacher's symmetry passes (2 to 8, ``nn/symmetries.SYMMETRIES``).
        min_teacher_prob: points the teacher deems grasp points also get the target.

    Raises:
        LitConfigError: for a value out of range, or a weight without a teacher.
    """

    weight: float = checked(0.0, ge=0)
    teacher_checkpoint: str | None = None
    passes: int = checked(4, ge=2, le=8)
    min_teacher_prob: float = checked(0.05, gt=0, lt=1)

    def __post_init__(self) -> None:
        if self.weight > 0 and not self.teacher_checkpoint:
            raise LitConfigError(
                "distill.weight > 0 needs distill.teacher_checkpoint (e.g. the run's init_weights)"
            )
