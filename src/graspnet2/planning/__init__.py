"""Grasp planning: gripper sweep, jaw contacts, single-object planner, grasp databases."""

from graspnet2.planning.contacts import ContactConfig, JawContacts, close_jaws
from graspnet2.planning.database import GraspDatabase, database_path
from graspnet2.planning.single_object import PlannerConfig, plan_object
from graspnet2.planning.sweep import ApproachSweep, SweepConfig

__all__ = [
    "ApproachSweep",
    "ContactConfig",
    "GraspDatabase",
    "JawContacts",
    "PlannerConfig",
    "SweepConfig",
    "close_jaws",
    "database_path",
    "plan_object",
]
