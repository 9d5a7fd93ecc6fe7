"""Project exceptions: every user-facing error is one of these, saying what to fix."""


class Graspnet2Error(Exception):
    """Base class of graspnet2's own errors."""


class GripperSpecError(Graspnet2Error, ValueError):
    """A gripper specification has an impossible or implausible value."""


class GraspFrameError(Graspnet2Error, ValueError):
    """Grasp vectors or poses are malformed (wrong shape, non-finite, degenerate)."""


class GraspDatabaseError(Graspnet2Error, ValueError):
    """A grasp database file is missing, corrupt or of an unsupported version."""
