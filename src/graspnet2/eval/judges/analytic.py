"""Analytic checking of predicted grasps against the object models in their scene poses (VI.A).

A grasp is checked the way the labels were made (``labelling.scene_grasps`` and
``labelling.single_object``), so that a label grasp passes its own check:

1. Collision: the fully open gripper at the pose, with its fingers and palm extended
   ``collision.approach_clearance_m`` (0.10 m, as in labelling) back along the approach
   direction, must touch neither the ground (z < ``ground_clearance_m``) nor ANY object. The
   labels checked the grasp's own object with the approach sweep of single-object planning
   and the others with this swept volume; a predicted grasp has no "own" object, so the swept
   volume is checked against all of them (it is the volume the gripper passes through on its
   way in, so an object on top of the target blocks the grasp). A colliding grasp is negative.
2. Object between the fingers: the jaws are closed by ray casting
   (:func:`graspnet2.labelling.contacts.close_jaws`, the labels' contact model and
   :class:`ContactConfig`) on every object whose bounding box meets the closing region,
   each alone, as Algorithm 1 closed a label grasp on its own object; when several close, the
   grasp is on the one nearest its grasp point p (given a GraspSet / GraspBatch; the largest
   Q_c for bare poses) (``closing="first_touch"`` instead lets each pad touch the
   object it reaches first and makes a grasp that squeezes two objects negative). When no
   object closes validly the grasp holds nothing (free air) and is negative.
3. Quality: Q_c of the contacts on that object (:func:`graspnet2.quality.score_grasps`, the
   labels' :class:`GraspQualityConfig`: soft-finger Ferrari-Canny, eq. 3, times Q_b, which
   with ``require_antipodal`` also needs hard-contact force closure). Positive iff Q_c > 0,
   exactly the rule that made a single-object grasp a label (``negative_rule =
   "no_force_closure"``).

The centre of mass and torque scale come from the :class:`ObjectMesh` (the labelling's defaults:
uniform density, ``1 / max vertex distance``); ``score`` is normalised like the score label
(the ideal pinch as wide as the gripper opens).

Build a scene from a dataset sample with :class:`.scenes.SceneBuilder` (object meshes
looked up by ``meta["object_names"]`` in an object set, placed by ``meta["T_world_obj"]``) and
the labelling settings of a dataset directory with
:func:`.scenes.labelling_from_dataset`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np
import trimesh

from graspnet2.eval.errors import EvaluationError
from graspnet2.geometry.grasp import GraspBatch
from graspnet2.geometry.grasp_set import GraspSet
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.labelling.contacts import ContactConfig, close_jaws
from graspnet2.labelling.scene_grasps import SceneCollisionChecker, SceneGraspConfig, SceneObject
from graspnet2.objects import ObjectMesh
from graspnet2.quality import GraspQualityConfig, reference_quality, score_grasps_lazily
from graspnet2.validation import checked, frozen_config, spec

log = logging.getLogger(__name__)

_NO_OBJECT = -1
CLOSING_MODES = ("per_object", "first_touch")
_CORNERS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * 0.5


class Outcome(IntEnum):
    """Why a checked grasp is positive or negative (``GraspCheck.outcome`` values)."""

    POSITIVE = 0  # collision-free, one object between the fingers, Q_c > 0
    COLLISION = 1  # the open gripper (with its approach volume) hits the ground or an object
    NO_OBJECT = 2  # the jaws close on nothing (free air, or an invalid closure)
    TWO_OBJECTS = 3  # the pads first touch two different objects (closing="first_touch")
    NO_FORCE_CLOSURE = 4  # one object, but Q_c = 0


@frozen_config(EvaluationError, prefix="GraspCheckConfig.")
class GraspCheckConfig:
    """How predicted grasps are checked; the defaults are the labelling defaults.

    Attributes:
        collision: the scene collision check of the labels (approach clearance 0.10 m).
        contacts: jaw closing by ray casting (the labelling's ``contacts``).
        quality: Q_fc / Q_b / Q_c (the labelling's ``quality``).
        torque_scale: Ferrari-Canny torque scale, 1/m; None: the object's own
            ``1 / max vertex distance from the centre of mass`` (the labelling's default).
        closing_margin_m: objects whose bounding box is within this distance of the closing
            region (the box between the open fingers) are closed on.
        closing: which object a grasp closes on when several lie between the fingers.
            "per_object" (the labels' rule): each is closed on alone, as Algorithm 1 closes a
            grasp on its own object ignoring others that do not touch the open gripper, and
            the grasp takes the one nearest its grasp point p (poses alone: the largest Q_c).
            "first_touch" (physical): each pad
            touches the object it reaches first; two different ones make the grasp negative
            (``Outcome.TWO_OBJECTS``; about 2 % of the YCB test labels squeeze a second
            object, so the labels themselves then fall short of precision 1).
    """

    collision: SceneGraspConfig = field(default_factory=SceneGraspConfig, metadata=spec())
    contacts: ContactConfig = field(default_factory=ContactConfig, metadata=spec())
    quality: GraspQualityConfig = field(default_factory=GraspQualityConfig, metadata=spec())
    torque_scale: float | None = checked(None, gt=0, note="1/m; None: the object's own")
    closing_margin_m: float = checked(0.001, ge=0, lt=0.1, unit="m")
    closing: str = checked("per_object", choices=CLOSING_MODES)

    @classmethod
    def from_labelling(
        cls, planner: dict[str, Any], grasps: dict[str, Any] | None = None
    ) -> GraspCheckConfig:
        """The config a dataset was labelled with.

        Args:
            planner: a grasp database's ``meta["labelling"]`` (``LabellingConfig.to_dict()``):
                its ``contacts``, ``quality`` and ``torque_scale`` are used.
            grasps: the dataset's ``generator.grasps`` (``SceneGraspConfig`` fields); None
                keeps the defaults.

        Raises:
            EvaluationError: when a section is missing or has unknown fields.
        """
        try:
            return cls(
                collision=SceneGraspConfig(**(grasps or {})),
                contacts=ContactConfig(**planner["contacts"]),
                quality=GraspQualityConfig(**planner["quality"]),
                torque_scale=planner.get("torque_scale"),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise EvaluationError(f"cannot rebuild the labelling config: {exc}") from exc


@dataclass(frozen=True, eq=False)
class GraspCheck:
    """The check of K grasps; every field is a (K,) array.

    Attributes:
        collides: the open gripper (with its approach volume) hits the ground or an object.
        object_index: index of the object between the fingers (into the scene's objects),
            -1 for none (collision, free air, two objects).
        q_c: Q_c = Q_b * Q_fc on that object (0 where there is none).
        score: the normalised score label of the grasp (the training target), in [0, 1].
        width: finger separation once closed, metres (0 where there is no object).
        outcome: :class:`Outcome` values (int8).
    """

    collides: np.ndarray
    object_index: np.ndarray
    q_c: np.ndarray
    score: np.ndarray
    width: np.ndarray
    outcome: np.ndarray

    @property
    def positive(self) -> np.ndarray:
        """(K,) collision-free, one object, Q_c > 0."""
        return self.outcome == Outcome.POSITIVE

    def __len__(self) -> int:
        return int(self.collides.shape[0])

    def counts(self) -> dict[str, int]:
        """How many grasps ended in each :class:`Outcome` (lower-case names)."""
        return {o.name.lower(): int(np.sum(self.outcome == o)) for o in Outcome}

    @classmethod
    def empty(cls) -> GraspCheck:
        """The check of no grasps (K = 0)."""
        return cls(
            np.zeros(0, bool),
            np.zeros(0, np.int64),
            np.zeros(0),
            np.zeros(0),
            np.zeros(0),
            np.zeros(0, np.int8),
        )


@frozen_config(EvaluationError, prefix="scene {self.scene_id}: ", coerce=True, eq=False)
class CheckScene:
    """Objects in their scene poses (world frame: z up, ground z = 0, metres).

    Attributes:
        objects: the object models (object frame = mesh frame).
        T_world_obj: (M, 4, 4) their poses.
        scene_id: a name for logs.
    """

    objects: tuple[ObjectMesh, ...] = field(metadata=spec(shape=("M",)))
    T_world_obj: np.ndarray = field(metadata=spec(shape=("M", 4, 4)))
    scene_id: str = "scene"

    @property
    def names(self) -> list[str]:
        """The object names, in the order of ``objects`` and ``T_world_obj``."""
        return [o.name for o in self.objects]


@dataclass(frozen=True, eq=False)
class _Closures:
    """Per (grasp, object): closing the jaws on that object alone (as Algorithm 1 does).

    Attributes:
        travel: (F, M, 2) each pad's travel before its first touch, metres (inf: no valid
            closing).
        q_c: (F, M) Q_c of that closing (-1: no valid closing).
        score: (F, M) its normalised score.
        width: (F, M) its finger separation once closed, metres.
    """

    travel: np.ndarray
    q_c: np.ndarray
    score: np.ndarray
    width: np.ndarray

    @classmethod
    def unclosed(cls, F: int, M: int) -> _Closures:
        """F grasps and M objects, none closed yet."""
        return cls(
            np.full((F, M, 2), np.inf), np.full((F, M), -1.0), np.zeros((F, M)), np.zeros((F, M))
        )


class GraspChecker:
    """Checks grasps in one scene (see the module docstring); reuse it for every view of it.

    Args:
        scene: the objects in their poses.
        gripper: the gripper the labels were made with.
        config: the labelling settings (:meth:`GraspCheckConfig.from_labelling`).
    """

    def __init__(
        self, scene: CheckScene, gripper: GripperSpec, config: GraspCheckConfig | None = None
    ) -> None:
        self.scene = scene
        self.gripper = gripper
        self.config = config or GraspCheckConfig()
        cfg = self.config
        # SceneCollisionChecker only reads each object's mesh and pose (no grasp database)
        self._collision = SceneCollisionChecker(
            [
                SceneObject(o.name, None, o.mesh, T)  # type: ignore[arg-type]
                for o, T in zip(scene.objects, scene.T_world_obj, strict=True)
            ],
            gripper,
            cfg.collision,
        )
        self._aabbs = np.array(
            [
                _world_aabb(o.mesh.vertices, T)
                for o, T in zip(scene.objects, scene.T_world_obj, strict=True)
            ]
        ).reshape(-1, 2, 3)
        w, L, fw = gripper.max_opening_m, gripper.finger_length_m, gripper.finger_width_m
        # the region the pads sweep while closing, grasp frame: x across, y pad width, z length
        self._closing_corners = (
            _CORNERS * np.array([w, fw, L]) + np.array([0.0, 0.0, -0.5 * L])
        ).T  # (3, 8)
        self._per_object = []
        for o in scene.objects:
            center = np.asarray(o.center_of_mass, dtype=np.float64)
            ts = cfg.torque_scale if cfg.torque_scale is not None else float(o.torque_scale)
            q_ref = (
                reference_quality(center, ts, gripper.max_opening_m, cfg.quality)
                if cfg.quality.normalize
                else None
            )
            self._per_object.append((center, ts, q_ref))

    def check(self, grasps: GraspSet | GraspBatch | np.ndarray) -> GraspCheck:
        """Check grasps given as a :class:`GraspSet`, a :class:`GraspBatch` or (K, 4, 4) poses
        ``T_world_grasp`` (origin at the fingertips, x = opening, z = approach, metres).
        """
        T = _poses(grasps)
        points = grasps.points if isinstance(grasps, GraspSet | GraspBatch) else None
        K = len(T)
        if K == 0:
            return GraspCheck.empty()
        collides = self._collision.collides(T, -1)  # -1: no object is exempt
        object_index = np.full(K, _NO_OBJECT, dtype=np.int64)
        outcome = np.full(K, Outcome.NO_OBJECT, dtype=np.int8)
        outcome[collides] = Outcome.COLLISION
        q_c, score, width = np.zeros(K), np.zeros(K), np.zeros(K)
        free = np.flatnonzero(~collides)
        if len(free) and len(self.scene.objects):
            self._close_and_score(T, free, object_index, outcome, q_c, score, width, points)
        return GraspCheck(collides, object_index, q_c, score, width, outcome)

    def _close_and_score(
        self,
        T: np.ndarray,
        free: np.ndarray,
        object_index: np.ndarray,
        outcome: np.ndarray,
        q_c: np.ndarray,
        score: np.ndarray,
        width: np.ndarray,
        points: np.ndarray | None,
    ) -> None:
        """Close the collision-free grasps ``free`` and score them on the object each holds."""
        pairs = self._close_on_each_object(T, free)
        chosen, two = self._choose_objects(pairs, free, points)
        outcome[free[two]] = Outcome.TWO_OBJECTS
        rows = np.flatnonzero(chosen >= 0)
        held = chosen[rows]  # the object each of those grasps closes on
        k = free[rows]
        object_index[k] = held
        q_c[k] = pairs.q_c[rows, held]
        score[k] = pairs.score[rows, held]
        width[k] = pairs.width[rows, held]
        outcome[k] = np.where(q_c[k] > 0, Outcome.POSITIVE, Outcome.NO_FORCE_CLOSURE)

    def _closing_bounds(self, T: np.ndarray, free: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(F, 3) lower and upper world corners of the closing region of grasps ``free``."""
        corners = (
            np.einsum("kij,jc->kci", T[free, :3, :3], self._closing_corners) + T[free, None, :3, 3]
        )  # (F, 8, 3)
        margin = self.config.closing_margin_m
        return corners.min(axis=1) - margin, corners.max(axis=1) + margin

    def _close_on_each_object(self, T: np.ndarray, free: np.ndarray) -> _Closures:
        """Close grasps ``free`` on every object whose box meets their closing region."""
        lo, hi = self._closing_bounds(T, free)
        pairs = _Closures.unclosed(len(free), len(self.scene.objects))
        for i in range(len(self.scene.objects)):
            a = self._aabbs[i]
            rows = np.flatnonzero(np.all((lo <= a[1]) & (hi >= a[0]), axis=1))
            if len(rows):
                self._close_on_object(i, T[free[rows]], rows, pairs)
        return pairs

    def _close_on_object(
        self, i: int, T_world_grasp: np.ndarray, rows: np.ndarray, pairs: _Closures
    ) -> None:
        """Close the grasps (rows ``rows`` of ``pairs``) on object ``i`` alone and score them."""
        cfg = self.config
        T_obj_grasp = np.linalg.inv(self.scene.T_world_obj[i])[None] @ T_world_grasp
        mesh = self.scene.objects[i].mesh
        contacts = close_jaws(mesh, _batch(T_obj_grasp), self.gripper, cfg.contacts)
        ok = np.flatnonzero(contacts.valid)
        if not len(ok):
            return
        # contact x in the grasp frame: pad 0 starts at +w/2 moving -x, pad 1 at -w/2 (+x)
        half = 0.5 * self.gripper.max_opening_m
        rel = contacts.points[ok] - T_obj_grasp[ok, None, :3, 3]
        x = np.einsum("kci,ki->kc", rel, T_obj_grasp[ok, :3, 0])
        C = x.shape[1] // 2
        pairs.travel[rows[ok], i, 0] = (half - x[:, :C]).min(axis=1)
        pairs.travel[rows[ok], i, 1] = (half + x[:, C:]).min(axis=1)
        center, ts, q_ref = self._per_object[i]
        quality = score_grasps_lazily(
            contacts.points[ok], contacts.normals[ok], center, ts, cfg.quality, q_ref
        )
        pairs.q_c[rows[ok], i] = quality.q_c
        pairs.score[rows[ok], i] = quality.score
        pairs.width[rows[ok], i] = contacts.width[ok]

    def _choose_objects(
        self, pairs: _Closures, free: np.ndarray, points: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(F,) the object each grasp holds (-1: none) and (F,) whether it squeezes two."""
        closes = pairs.q_c >= 0  # (F, M)
        any_close = closes.any(axis=1)
        if self.config.closing == "first_touch":
            first0 = np.argmin(pairs.travel[:, :, 0], axis=1)
            first1 = np.argmin(pairs.travel[:, :, 1], axis=1)
            two = any_close & (first0 != first1)
            return np.where(any_close & ~two, first0, -1), two
        # per_object: each object alone; several: the one nearest the grasp point
        chosen = np.where(any_close, np.argmax(pairs.q_c, axis=1), -1)
        several = np.flatnonzero(closes.sum(axis=1) > 1)
        if len(several) and points is not None:
            chosen[several] = self._nearest_object(points[free[several]], closes[several])
        return chosen, np.zeros(len(free), bool)

    def _nearest_object(self, points_world: np.ndarray, candidates: np.ndarray) -> np.ndarray:
        """(R,) per row, the candidate object (R, M) whose surface is nearest the point."""
        dist = np.full(candidates.shape, np.inf)
        for i in np.flatnonzero(candidates.any(axis=0)):
            rows = np.flatnonzero(candidates[:, i])
            T = self.scene.T_world_obj[i]
            local = (points_world[rows] - T[:3, 3]) @ T[:3, :3]
            _, d, _ = trimesh.proximity.closest_point(self.scene.objects[i].mesh, local)
            dist[rows, i] = d
        return np.argmin(dist, axis=1)


def check_grasps(
    scene: CheckScene,
    grasps: GraspSet | GraspBatch | np.ndarray,
    gripper: GripperSpec,
    config: GraspCheckConfig | None = None,
) -> GraspCheck:
    """Check grasps (world frame) in a scene once; see :class:`GraspChecker` to reuse one."""
    return GraspChecker(scene, gripper, config).check(grasps)


# --------------------------------------------------------------------------------------------
# helpers


def _world_aabb(vertices: np.ndarray, T: np.ndarray) -> np.ndarray:
    world = np.asarray(vertices) @ T[:3, :3].T + T[:3, 3]
    return np.stack([world.min(axis=0), world.max(axis=0)])


def _poses(grasps: GraspSet | GraspBatch | np.ndarray) -> np.ndarray:
    if isinstance(grasps, GraspSet):
        return grasps.poses
    if isinstance(grasps, GraspBatch):
        return grasps.poses()
    T = np.asarray(grasps, dtype=np.float64)
    if T.ndim == 2 and T.shape == (4, 4):
        T = T[None]
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise EvaluationError(f"T_world_grasp must have shape (K, 4, 4), got {T.shape}")
    if not np.all(np.isfinite(T)):
        raise EvaluationError("T_world_grasp contains NaN or infinite values")
    return T


def _batch(T_obj_grasp: np.ndarray) -> GraspBatch:
    """Grasps whose :meth:`GraspBatch.poses` are ``T_obj_grasp`` (depth 0: p at the tips).

    The y axis is rebuilt as z x x, as every pose of this package has it.
    """
    z = T_obj_grasp[:, :3, 2]
    return GraspBatch(
        T_obj_grasp[:, :3, 3].copy(), -z, T_obj_grasp[:, :3, 0].copy(), np.zeros(len(z))
    )
