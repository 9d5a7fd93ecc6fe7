"""Exceptions of the evaluation package."""

from __future__ import annotations

from graspnet2.exceptions import Graspnet2Error


class EvaluationError(Graspnet2Error, ValueError):
    """An evaluation cannot run: bad configuration, missing data, an unknown planner."""
