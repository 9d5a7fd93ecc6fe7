"""Evaluation: one planner interface, recall at high precision, simulated clutter removal."""

from graspnet2.eval.errors import EvaluationError
from graspnet2.eval.planner import (
    GraspPlanner,
    NetworkPlanner,
    PlannerInput,
    PlannerResult,
    call_planner,
    planner_name,
)
