"""The error of the sampling baselines (samplers, features, planners, checkpoints)."""

from __future__ import annotations

from graspnet2.eval.errors import EvaluationError


class BaselineError(EvaluationError):
    """A baseline's setting is impossible, or its checkpoint or input is unusable."""
