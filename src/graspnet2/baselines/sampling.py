"""What the baselines' two candidate samplers share: candidates, validation, the gripper's box.

The samplers themselves are :mod:`.gpg` (on the cloud) and :mod:`.antipodal` (on a depth map).

Both take the observed cloud in the scene frame (metres, z up, ground z = 0) and an explicit
``np.random.Generator``, are vectorised over candidates, and return :class:`Candidates` in the
package's grasp convention (``geometry/grasp.py``: p, outward normal n, opening r, eq. 4 depth
d; the gripper travels along -n, its fingertips reach p - d n).

* :func:`.gpg.sample_gpg` (PointNetGPD's sampler, after ten Pas and Platt's Grasp Pose
  Generator):
  a local frame per seed point from k-nearest-neighbour PCA (normal = least-variance axis of
  the points, oriented towards the viewpoint; curvature axis a = least-variance axis of the
  neighbours' normals, the direction along which the surface does not bend, e.g. a cylinder's
  axis). The hand's fingers lie along a and it closes across it: the approach is -n rotated
  about a by an angle in ``±tilt_range_rad`` (GPG's rotations), the opening is then rotated
  about the approach by ``±opening_rotation_rad`` (rotations about the normal; a flat patch
  has no meaningful a) and the hand is shifted by up to ``±offset_m`` along the opening. The
  hand is pushed in along the approach until it touches the cloud (eq. 4,
  :func:`graspnet2.geometry.approach.approach_distance`); candidates blocked at the start,
  colliding with the cloud, reaching below the ground (or, optionally, past the cloud's xy
  bounds), or with fewer than ``min_closing_points`` points between the fingers are dropped.
* :func:`.antipodal.sample_antipodal` (GQ-CNN's sampler, after Dex-Net 2.0's antipodal
  depth-image sampler): edge pixels of the top-down depth map (:func:`render_topdown`) with
  their 2-D outward normals (the direction the height falls off), pairs of them within the
  gripper opening whose normals lie within the friction cone (atan mu, mu = 0.2) of the line joining
  them, and a top-down grasp at the pair's midpoint: n = +z, r along the pair, p at the
  highest point between the contacts, d a random offset in ``depth_offset_range_m`` capped by
  eq. 4 (so the fingers never go through the ground or a neighbour).

The vector :func:`.antipodal.topdown_grasps` turns (centre xy, angle, depth offset) into
top-down candidates; the GQ-CNN planner's cross-entropy method samples in that space.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from graspnet2.baselines.errors import BaselineError
from graspnet2.baselines.features import (
    grasp_axis_angle,
)
from graspnet2.geometry.approach import (
    ApproachConfig,
)
from graspnet2.geometry.grasp import GraspBatch
from graspnet2.geometry.grasp_set import GraspSet
from graspnet2.geometry.gripper import GripperSpec

log = logging.getLogger(__name__)

#: (K,) angle of the xy projection of opening vectors, radians.
grasp_axis_angle_xy = grasp_axis_angle

#: Eq. 4 for the samplers: the hand backs off 5 mm after its first touch of the cloud and its
#: footprints are inflated by 2 mm (between-sample gaps), else it ends touching the object.
BASELINE_APPROACH = ApproachConfig(d_max_m=0.040, clearance_m=0.005, margin_m=0.002)

#: Where normals point when the camera pose is unknown: high above the tote centre (scene frame).
DEFAULT_VIEWPOINT_SCENE = (0.0, 0.0, 1.0)


# --------------------------------------------------------------------------------- candidates
@dataclass(frozen=True, eq=False)
class Candidates:
    """Sampled grasps (scene frame) before scoring.

    Attributes:
        grasps: (p, n, r, d) of K grasps, metres.
        width: (K,) finger separation that encloses the cloud between the fingers, metres.
    """

    grasps: GraspBatch
    width: np.ndarray

    def __post_init__(self) -> None:
        w = np.asarray(self.width, dtype=np.float64).reshape(-1)
        if w.shape != (len(self.grasps),):
            raise BaselineError(f"width must have shape ({len(self.grasps)},), got {w.shape}")
        object.__setattr__(self, "width", w)

    @classmethod
    def empty(cls) -> Candidates:
        """No candidates (K = 0)."""
        z = np.zeros((0, 3))
        return cls(GraspBatch(z, z.copy(), z.copy(), np.zeros(0)), np.zeros(0))

    def __len__(self) -> int:
        return len(self.grasps)

    def __getitem__(self, index: slice | np.ndarray) -> Candidates:
        idx = np.atleast_1d(np.arange(len(self))[index])
        return Candidates(self.grasps[idx], self.width[idx])

    def poses(self) -> np.ndarray:
        """(K, 4, 4) ``T_scene_grasp`` (origin at the fingertips)."""
        return self.grasps.poses()

    def to_grasp_set(self, prob: np.ndarray, frame: str = "scene") -> GraspSet:
        """A :class:`GraspSet` sorted best first with score = category_prob = ``prob`` (K,)."""
        prob = np.asarray(prob, dtype=np.float64).reshape(-1)
        if len(self) == 0:
            return GraspSet.empty(frame)
        g = self.grasps
        return GraspSet.create(
            g.points, g.approach, g.opening, g.depth, self.width, prob, prob, frame=frame
        )

    @staticmethod
    def concatenate(parts: list[Candidates]) -> Candidates:
        """The candidates of ``parts`` in order, one batch (empty parts are skipped)."""
        parts = [c for c in parts if len(c)]
        if not parts:
            return Candidates.empty()
        cat = [np.concatenate([getattr(c.grasps, f) for c in parts]) for f in GRASP_ARRAYS]
        return Candidates(GraspBatch(*cat), np.concatenate([c.width for c in parts]))


GRASP_ARRAYS = ("points", "approach", "opening", "depth")


def _rotate(v: np.ndarray, axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues: rotate (K, 3) vectors about unit (K, 3) axes by (K,) angles, radians."""
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    return v * c + np.cross(axis, v) * s + axis * np.sum(axis * v, axis=1, keepdims=True) * (1 - c)


def closing_region(gripper: GripperSpec) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) of the box between the open fingers, grasp frame, metres: |x| <= w/2,
    |y| <= finger width / 2, z in [-finger_length, 0] (origin at the fingertips).
    """
    half = np.array([0.5 * gripper.max_opening_m, 0.5 * gripper.finger_width_m, 0.0])
    return np.array([-half[0], -half[1], -gripper.finger_length_m]), np.array(
        [half[0], half[1], 0.0]
    )


def gripper_corners(
    T_scene_grasp: np.ndarray, gripper: GripperSpec, fingers_only: bool = False
) -> np.ndarray:
    """(K, C, 3) corners of the open gripper's boxes (C = 24; 16 for the fingers only) at each
    pose, scene frame.
    """
    T = np.asarray(T_scene_grasp, dtype=np.float64).reshape(-1, 4, 4)
    boxes = gripper.boxes()[:2] if fingers_only else gripper.boxes()
    corners = np.concatenate(
        [
            np.stack(np.meshgrid(*b.bounds_grasp().T, indexing="ij"), -1).reshape(-1, 3)
            for b in boxes
        ]
    )  # (C, 3) grasp frame
    return np.einsum("kij,cj->kci", T[:, :3, :3], corners) + T[:, None, :3, 3]


def gripper_in_view(
    T_scene_grasp: np.ndarray,
    gripper: GripperSpec,
    points_scene: np.ndarray,
    ground_m: float,
    workspace_tolerance_m: float | None = None,
) -> np.ndarray:
    """(K,) the open gripper stays above the ground plane (every corner z > ``ground_m``) and,
    unless ``workspace_tolerance_m`` is None, its fingers over the observed workspace (their
    corners' xy at most that far outside the cloud's xy bounds: clouds are cropped to the
    tote, so an object may continue unseen beyond them; off by default because it also drops
    good grasps on objects at the tote's edge).
    """
    c = gripper_corners(T_scene_grasp, gripper)
    ok = c[..., 2].min(axis=1) > ground_m
    if workspace_tolerance_m is not None:
        f = gripper_corners(T_scene_grasp, gripper, fingers_only=True)[..., :2]
        lo = points_scene[:, :2].min(axis=0) - workspace_tolerance_m
        hi = points_scene[:, :2].max(axis=0) + workspace_tolerance_m
        ok &= np.all((f >= lo) & (f <= hi), axis=(1, 2))
    return ok
