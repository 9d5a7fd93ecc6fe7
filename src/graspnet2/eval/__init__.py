"""Evaluation: one planner interface, recall at high precision, simulated clutter removal."""

from graspnet2.eval.errors import EvaluationError
from graspnet2.eval.grasp_planner import (
    GraspPlanner,
    NetworkPlanner,
    PlannerInput,
    PlannerResult,
    SceneState,
    call_planner,
    needs_scene_state,
    planner_name,
)

__all__ = [
    "EvaluationError",
    "GraspPlanner",
    "NetworkPlanner",
    "PlannerInput",
    "PlannerResult",
    "SceneState",
    "call_planner",
    "needs_scene_state",
    "planner_name",
]
