"""Label planning: the grasps that become training labels (gripper sweep, jaw contacts, the
single-object label planner of paper IV.A, grasp databases).

"Planner" here is the LABEL planner (``PlannerConfig``, the ``planner`` config group of
datagen, conf/planner/). The grasp policies that evaluation scores are GRASP planners:
:mod:`graspnet2.eval.grasp_planner`, the ``grasp_planner`` group (conf/grasp_planner/).
"""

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
