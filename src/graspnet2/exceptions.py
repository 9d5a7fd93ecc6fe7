"""Project exceptions: every user-facing error is one of these, saying what to fix."""


class Graspnet2Error(Exception):
    """Base class of graspnet2's own errors."""


class GripperSpecError(Graspnet2Error, ValueError):
    """A gripper specification has an impossible or implausible value."""


class GraspFrameError(Graspnet2Error, ValueError):
    """Grasp vectors or poses are malformed (wrong shape, non-finite, degenerate)."""


class GraspDatabaseError(Graspnet2Error, ValueError):
    """A grasp database file is missing, corrupt or of an unsupported version."""


class InferenceError(Graspnet2Error, ValueError):
    """Base class of the errors raised while predicting grasps."""


class GraspSetError(InferenceError):
    """A grasp set is malformed, empty where a grasp is needed, or a grasp file is unreadable."""


class InferenceConfigError(InferenceError):
    """A predictor, approach or depth-input setting is out of range."""
