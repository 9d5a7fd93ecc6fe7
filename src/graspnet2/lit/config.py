"""Typed optimiser and learning-rate schedule settings of :class:`GraspLitModule`.

The defaults are the paper's (section V): SGD, a fixed learning rate of 1e-4, momentum 0.9;
the weight decay printed as "2^-5" is read as 2e-5 (docs/training.md gives the measurements).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import torch

from graspnet2.lit.errors import LitConfigError

OPTIMIZERS = ("sgd", "adam", "adamw")
SCHEDULERS = ("none", "cosine", "step")
INTERVALS = ("epoch", "step")

PAPER_WEIGHT_DECAY = 2e-5
"""The paper's "2^-5", read as 2e-5: 2^-5 = 0.03125 starts the paper network with an L2 penalty
~100x its loss and measurably hurt the score and category terms (docs/training.md)."""


@dataclass(frozen=True)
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

    name: str = "sgd"
    lr: float = 1e-4
    momentum: float = 0.9
    weight_decay: float = PAPER_WEIGHT_DECAY
    betas: tuple[float, float] = (0.9, 0.999)
    nesterov: bool = False

    def __post_init__(self) -> None:
        if self.name not in OPTIMIZERS:
            raise LitConfigError(f"optimizer name must be one of {OPTIMIZERS}, got {self.name!r}")
        _number(self, "lr", low=0.0, low_open=True)
        _number(self, "momentum", low=0.0, high=1.0)
        _number(self, "weight_decay", low=0.0)
        try:
            betas = tuple(float(b) for b in self.betas)
        except (TypeError, ValueError):
            raise LitConfigError(f"betas must be two numbers, got {self.betas!r}") from None
        if len(betas) != 2 or not all(0.0 <= b < 1.0 for b in betas):
            raise LitConfigError(f"betas must be two numbers in [0, 1), got {self.betas!r}")
        object.__setattr__(self, "betas", betas)
        if not isinstance(self.nesterov, bool):
            raise LitConfigError(f"nesterov must be true or false, got {self.nesterov!r}")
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


@dataclass(frozen=True)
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

    name: str = "none"
    interval: str = "epoch"
    t_max: int | None = None
    min_lr: float = 0.0
    step_size: int = 30
    gamma: float = 0.1

    def __post_init__(self) -> None:
        if self.name not in SCHEDULERS:
            raise LitConfigError(f"scheduler name must be one of {SCHEDULERS}, got {self.name!r}")
        if self.interval not in INTERVALS:
            raise LitConfigError(f"interval must be one of {INTERVALS}, got {self.interval!r}")
        for name in ("t_max", "step_size"):
            value = getattr(self, name)
            if value is None and name == "t_max":
                continue
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise LitConfigError(f"{name} must be an integer >= 1, got {value!r}")
        _number(self, "min_lr", low=0.0)
        _number(self, "gamma", low=0.0, high=1.0, low_open=True, high_open=False)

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


def _number(
    obj: object,
    name: str,
    *,
    low: float = -math.inf,
    high: float = math.inf,
    low_open: bool = False,
    high_open: bool = True,
) -> None:
    """Check that ``obj.name`` is a finite number in the interval and store it as a float."""
    value = getattr(obj, name)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise LitConfigError(f"{name} must be a finite number, got {value!r}")
    too_low = value <= low if low_open else value < low
    too_high = value >= high if high_open else value > high
    if too_low or too_high:
        left, right = "(" if low_open else "[", ")" if high_open else "]"
        raise LitConfigError(f"{name} must lie in {left}{low}, {high}{right}, got {value}")
    object.__setattr__(obj, name, float(value))
