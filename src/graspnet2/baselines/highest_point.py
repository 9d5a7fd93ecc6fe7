"""The top-down sanity baseline: one grasp straight down at the highest object in the cloud."""

from __future__ import annotations

import numpy as np

from graspnet2.eval.grasp_planner import PlannerInput
from graspnet2.geometry.grasp_set import GraspSet


class HighestPointPlanner:
    """A sampling-free sanity baseline: one top-down grasp at the highest object in the cloud.

    The cloud's points higher than ``ground_m`` are objects; the grasp's point p is the xy
    centroid (three mean-shift steps of radius ``radius_m``) of the points within ``top_band_m``
    of the highest one, its normal n = +z (the gripper comes straight down), its opening r the
    narrowest horizontal direction of those points (a 2D PCA), and its depth d puts the fingertips
    ``depth_m`` below the top (but not below ``ground_m``). A second grasp with r turned by 90
    degrees comes second. Not a serious planner: it checks the pipeline and the simulator.
    """

    name = "highest_point"

    def __init__(
        self,
        depth_m: float = 0.025,
        ground_m: float = 0.005,
        top_band_m: float = 0.005,
        radius_m: float = 0.03,
        name: str = "highest_point",
    ) -> None:
        self.name = name
        self.depth_m = depth_m
        self.ground_m = ground_m
        self.top_band_m = top_band_m
        self.radius_m = radius_m

    def __call__(self, observation: PlannerInput) -> GraspSet:
        """Two top-down grasps at the top of the highest object (see the class docstring)."""
        pts = observation.points_scene
        pts = pts[pts[:, 2] > self.ground_m]
        if len(pts) == 0:
            return GraspSet.empty()
        top = pts[np.argmax(pts[:, 2])]
        band = pts[pts[:, 2] > top[2] - self.top_band_m]
        xy = top[:2]
        for _ in range(3):  # mean shift: the highest point may be on an edge of the top face
            near = band[np.linalg.norm(band[:, :2] - xy, axis=1) < self.radius_m]
            xy = near[:, :2].mean(axis=0)
        r = np.array([1.0, 0.0])
        if len(near) >= 3:
            evals, evecs = np.linalg.eigh(np.cov((near[:, :2] - xy).T))
            r = evecs[:, 0]
        p = np.array([xy[0], xy[1], top[2]])
        depth = max(0.0, min(self.depth_m, top[2] - self.ground_m))
        r3 = np.array([[r[0], r[1], 0.0], [-r[1], r[0], 0.0]])
        spread = (near[:, :2] - xy) @ r3[:, :2].T  # (M, 2) along each opening axis
        width = np.ptp(spread, axis=0) if len(near) else np.zeros(2)
        return GraspSet.create(
            points=np.stack([p, p]),
            approach=np.tile([0.0, 0.0, 1.0], (2, 1)),
            opening=r3,
            depth=depth,
            width=width,
            score=np.array([1.0, 0.5]),
        )
