"""graspnet2: end-to-end 6-DoF parallel-jaw grasp generation from point clouds."""

__version__ = "0.1.0"
