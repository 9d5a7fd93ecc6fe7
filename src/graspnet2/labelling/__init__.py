"""Label generation: the grasps that become training labels (gripper sweep, jaw contacts, the
single-object grasp planning of paper IV.A, grasp databases, scene grasps, point labels, label
transfer).

Its settings are ``LabellingConfig``, the datagen config group ``labelling`` (conf/labelling/;
``planner`` before the rename, which datagen refuses with a pointer to the new name). The grasp
policies that evaluation scores are GRASP planners: :mod:`graspnet2.eval.grasp_planner`, the
``grasp_planner`` group (conf/grasp_planner/).
"""

from graspnet2.labelling.config import LabellingConfig
from graspnet2.labelling.contacts import ContactConfig, JawContacts, close_jaws
from graspnet2.labelling.database import GraspDatabase, database_path
from graspnet2.labelling.single_object import plan_object
from graspnet2.labelling.sweep import ApproachSweep, SweepConfig

__all__ = [
    "ApproachSweep",
    "ContactConfig",
    "GraspDatabase",
    "JawContacts",
    "LabellingConfig",
    "SweepConfig",
    "close_jaws",
    "database_path",
    "plan_object",
]
