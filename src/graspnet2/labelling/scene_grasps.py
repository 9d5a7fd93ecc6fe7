"""Multi-object grasp planning (paper Algorithm 1, steps 4-15).

Every object's major grasps are moved to its resting pose and checked for collision with the
scene: the ground and every other object. A colliding major grasp falls back to its
supplementary grasps in descending score; the first collision-free one replaces it (or, with
``supplementary_order="deepest"``, the deepest collision-free one: shallow fall-backs pass the
analytic check but slip out of the fingers in the simulator, docs/evaluation.md). When none
is free, the grasp point and normal become a scene negative (p~_neg, n~_neg). The object's own
single-object negatives (p_neg, n_neg) are carried over.

What is checked: the gripper fully open at the grasp pose, with its fingers and palm extended
``approach_clearance_m`` back along the approach direction, which is the volume the gripper
sweeps over the last part of its approach (something sitting on top of the object blocks the
grasp even if the final pose is free). The grasp's own object is not checked: single-object
planning already swept the gripper in along -n free of it. Ground contact is exact and
vectorised (a box meets the half-space z < 0 iff a corner does); other objects go through a
numpy AABB overlap test, then python-fcl (one plain ``fcl.collide`` per box and object, the
fastest form measured).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import fcl
import numpy as np
import trimesh
from numpy.typing import DTypeLike

from graspnet2.geometry.grasp import GraspBatch
from graspnet2.geometry.gripper import Box, GripperSpec
from graspnet2.labelling.database import GraspDatabase, RotationSets, rotated_openings
from graspnet2.labelling.gripper_models import mesh_collision_object
from graspnet2.validation import checked, frozen_config


@frozen_config(ValueError)
class SceneGraspConfig:
    """Collision checking of object grasps in a scene.

    Attributes:
        approach_clearance_m: how far behind the grasp pose the approach volume extends.
        ground_clearance_m: grasp boxes below this height count as touching the ground.
        use_prefilter: AABB and ground tests in numpy before fcl (off: one fcl call per box
            and obstacle, the plain baseline of bench/scenes.py).
        margin_m: the gripper boxes grow by this much on every side, a safety gap to the
            ground and the other objects (0: grazing counts as free; the simulator counts
            surfaces within 1 mm as touching, docs/evaluation.md "label oracle").
        supplementary_order: which collision-free supplementary grasp replaces a blocked
            major: "score" (Algorithm 1: the best scored) or "deepest" (the deepest one; the
            label oracle lifts 56 % instead of 51 % of its attempts with it).
    """

    approach_clearance_m: float = checked(0.10, ge=0)
    ground_clearance_m: float = 0.0
    use_prefilter: bool = True
    margin_m: float = checked(0.0, ge=0, lt=0.05, unit="m")
    supplementary_order: str = checked("score", choices=("score", "deepest"))


@dataclass(frozen=True)
class SceneObject:
    """An object resting in a scene: its grasp database, mesh and world pose."""

    name: str
    db: GraspDatabase
    mesh: trimesh.Trimesh
    T_world_obj: np.ndarray


@dataclass
class SceneGraspTimings:
    """Where the scene collision checks spent their time: the AABB prefilter, the fcl calls
    (seconds and count), and how many posed grippers were checked.
    """

    prefilter_s: float = 0.0
    fcl_s: float = 0.0
    fcl_calls: int = 0
    checked_grasps: int = 0


@dataclass(frozen=True)
class SceneGrasps:
    """Output of Algorithm 1 steps 4-15, in the world frame (metres).

    Attributes:
        pos_object: (P,) object index of each positive grasp g_pos.
        pos_grasps: the positive grasps (their points are p_pos).
        pos_width, pos_q_c, pos_score: (P,) closed width, Q_c and score label.
        pos_supplementary: (P,) whether the grasp is a supplementary fall-back g*.
        pos_rotation_mask: (P,) uint64 the grasp's rotation set in the scene, relative to its
            own opening vector: bit j set when r turned about n by j pi / N_r passes the
            single-object check (grasp database v2) and, at its own depth, this scene's
            collision check; bit 0 is the grasp itself. A supplementary fall-back keeps bit 0
            alone here (its depth was planned for the major's rotation only); its candidates
            below are checked at its own depth by the label transfer's analytic check
            (``labelling.label_transfer.check_fallback_rotation_sets``).
        pos_rotation_candidates: (P,) uint64, same encoding: the rotations still to check
            at the grasp's depth. For a fall-back, the major's valid rotations (grasp
            database v2); for a major, its set above (nothing left to check).
        num_rotations: N_r of those masks.
        scene_neg_object, scene_neg_points, scene_neg_normals: p~_neg (blocked majors).
        neg_object, neg_points, neg_normals: the carried single-object negatives p_neg.
        timings: where the time went.
    """

    pos_object: np.ndarray
    pos_grasps: GraspBatch
    pos_width: np.ndarray
    pos_q_c: np.ndarray
    pos_score: np.ndarray
    pos_supplementary: np.ndarray
    scene_neg_object: np.ndarray
    scene_neg_points: np.ndarray
    scene_neg_normals: np.ndarray
    neg_object: np.ndarray
    neg_points: np.ndarray
    neg_normals: np.ndarray
    timings: SceneGraspTimings = field(default_factory=SceneGraspTimings)
    pos_rotation_mask: np.ndarray = field(default_factory=lambda: np.zeros(0, np.uint64))
    num_rotations: int = 36
    pos_rotation_candidates: np.ndarray = field(default_factory=lambda: np.zeros(0, np.uint64))

    @property
    def num_pos(self) -> int:
        """P, the number of positive grasps in the scene."""
        return len(self.pos_object)


def swept_gripper_boxes(
    gripper: GripperSpec, clearance_m: float, margin_m: float = 0.0
) -> list[Box]:
    """The open gripper with fingers and palm extended ``clearance_m`` back along -z and grown
    by ``margin_m`` on every side.
    """
    boxes = []
    for box in gripper.boxes():
        extents = box.extents_m + 2.0 * margin_m
        extents[2] += clearance_m
        T = box.T_grasp_box.copy()
        T[2, 3] -= 0.5 * clearance_m
        boxes.append(Box(box.name, extents, T))
    return boxes


_CORNERS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * 0.5


class SceneCollisionChecker:
    """Collision of posed grippers with the ground and the scene's objects."""

    def __init__(
        self,
        objects: list[SceneObject],
        gripper: GripperSpec,
        config: SceneGraspConfig,
    ) -> None:
        self.config = config
        self.boxes = swept_gripper_boxes(gripper, config.approach_clearance_m, config.margin_m)
        self._box_objects = [fcl.CollisionObject(fcl.Box(*b.extents_m)) for b in self.boxes]
        # (B, 3, 8) box corners in the grasp frame
        self._box_corners = np.stack(
            [
                b.T_grasp_box[:3, :3] @ (_CORNERS * b.extents_m).T + b.T_grasp_box[:3, 3:4]
                for b in self.boxes
            ]
        )
        self._obstacles = []
        aabbs = []
        for obj in objects:
            co = mesh_collision_object(obj.mesh)
            R, t = obj.T_world_obj[:3, :3], obj.T_world_obj[:3, 3]
            co.setTransform(fcl.Transform(R, t))
            self._obstacles.append(co)
            world = obj.mesh.vertices @ R.T + t
            aabbs.append(np.stack([world.min(axis=0), world.max(axis=0)]))
        self._aabbs = np.array(aabbs).reshape(-1, 2, 3)
        # the ground as a thick slab below z = 0 (only used without the prefilter)
        self._ground = fcl.CollisionObject(
            fcl.Box(10.0, 10.0, 1.0), fcl.Transform(np.eye(3), np.array([0.0, 0.0, -0.5]))
        )
        self.timings = SceneGraspTimings()

    def collides(self, T_world_grasp: np.ndarray, own_index: int) -> np.ndarray:
        """(K,) whether each posed gripper hits the ground or an object other than its own.

        Args:
            T_world_grasp: (K, 4, 4) grasp poses in the world frame.
            own_index: index of the object the grasps belong to (not checked).
        """
        K = len(T_world_grasp)
        hit = np.zeros(K, dtype=bool)
        if K == 0:
            return hit
        self.timings.checked_grasps += K
        others = [j for j in range(len(self._obstacles)) if j != own_index]
        candidates: list[np.ndarray] = []
        if self.config.use_prefilter:
            t0 = time.perf_counter()
            R, t = T_world_grasp[:, :3, :3], T_world_grasp[:, :3, 3]
            corners = np.einsum("kij,bjc->kbci", R, self._box_corners) + t[:, None, None, :]
            hit |= corners[..., 2].min(axis=(1, 2)) < self.config.ground_clearance_m
            lo = corners.min(axis=2)  # (K, B, 3)
            hi = corners.max(axis=2)
            for j in others:
                a = self._aabbs[j]
                overlap = np.all((lo <= a[1]) & (hi >= a[0]), axis=2)  # (K, B)
                candidates.append(overlap)
            self.timings.prefilter_s += time.perf_counter() - t0
        t0 = time.perf_counter()
        request = fcl.CollisionRequest()
        # (obstacle, candidate mask or None); without the prefilter the ground goes through fcl
        obstacles = [
            (self._obstacles[j], candidates[n] if self.config.use_prefilter else None)
            for n, j in enumerate(others)
        ]
        if not self.config.use_prefilter:
            obstacles.append((self._ground, None))
        for k in range(K):
            if hit[k]:
                continue
            for b, (box, co) in enumerate(zip(self.boxes, self._box_objects, strict=True)):
                todo = [obs for obs, mask in obstacles if mask is None or mask[k, b]]
                if not todo:
                    continue
                Tb = T_world_grasp[k] @ box.T_grasp_box
                co.setTransform(fcl.Transform(Tb[:3, :3], Tb[:3, 3]))
                for obstacle in todo:
                    self.timings.fcl_calls += 1
                    if fcl.collide(co, obstacle, request, fcl.CollisionResult()) > 0:
                        hit[k] = True
                        break
                if hit[k]:
                    break
        self.timings.fcl_s += time.perf_counter() - t0
        return hit


@dataclass(frozen=True)
class _Positives:
    """Positive grasps of one object, world frame: a part of ``SceneGrasps``' ``pos_*``."""

    object_index: np.ndarray  # (K,)
    points: np.ndarray  # (K, 3)
    approach: np.ndarray  # (K, 3)
    opening: np.ndarray  # (K, 3)
    depth: np.ndarray  # (K,)
    width: np.ndarray  # (K,)
    q_c: np.ndarray  # (K,)
    score: np.ndarray  # (K,)
    supplementary: np.ndarray  # (K,) bool
    rotation_mask: np.ndarray  # (K,) uint64
    rotation_candidates: np.ndarray  # (K,) uint64 (SceneGrasps.pos_rotation_candidates)


@dataclass(frozen=True)
class _ObjectGrasps:
    """What one object contributes: its positives and its scene negatives p~_neg."""

    positives: list[_Positives]
    # (object index, point (3,), normal (3,)) of each blocked major without a free fall-back
    scene_negatives: list[tuple[int, np.ndarray, np.ndarray]]


def _free_majors(
    checker: SceneCollisionChecker,
    own_index: int,
    db: GraspDatabase,
    majors: GraspBatch,
    free: np.ndarray,
) -> _Positives:
    """The collision-free majors of an object, with their rotation sets in the scene."""
    masks = _free_rotations(checker, own_index, db, majors, free)
    return _Positives(
        object_index=np.full(len(free), own_index),
        points=majors.points[free],
        approach=majors.approach[free],
        opening=majors.opening[free],
        depth=majors.depth[free],
        width=db.major_width[free],
        q_c=db.major_q_c[free],
        score=db.major_score[free],
        supplementary=np.zeros(len(free), dtype=bool),
        rotation_mask=masks,
        rotation_candidates=masks,
    )


def _choose_supplementary(
    checker: SceneCollisionChecker,
    own_index: int,
    db: GraspDatabase,
    majors: GraspBatch,
    g: int,
    order: str,
) -> int:
    """Row of ``db.supp_*`` that replaces the blocked major ``g`` (-1: none is free)."""
    lo, hi = int(db.supp_offsets[g]), int(db.supp_offsets[g + 1])
    if hi <= lo:
        return -1
    supp = GraspBatch(
        np.repeat(majors.points[g : g + 1], hi - lo, axis=0),
        np.repeat(majors.approach[g : g + 1], hi - lo, axis=0),
        np.repeat(majors.opening[g : g + 1], hi - lo, axis=0),
        db.supp_depth[lo:hi],
    )
    # supplementary grasps are stored best first: take the first free one, or
    # the deepest free one (stable: the best scored among equally deep ones)
    supp_hit = checker.collides(supp.poses(), own_index)
    free_supp = np.flatnonzero(~supp_hit)
    if len(free_supp) and order == "deepest":
        depth = db.supp_depth[lo:hi][free_supp]
        free_supp = free_supp[np.argsort(-depth, kind="stable")]
    return lo + int(free_supp[0]) if len(free_supp) else -1


def _fallback(
    own_index: int, db: GraspDatabase, sets: RotationSets, majors: GraspBatch, g: int, s: int
) -> _Positives:
    """The blocked major ``g`` replaced by its supplementary grasp ``s`` (bit 0 alone; the
    major's other valid rotations in ``sets``, the database's, as the candidates to check at
    the fall-back's depth).
    """
    return _Positives(
        object_index=np.array([own_index]),
        points=majors.points[g : g + 1],
        approach=majors.approach[g : g + 1],
        opening=majors.opening[g : g + 1],
        depth=db.supp_depth[s : s + 1],
        width=db.supp_width[s : s + 1],
        q_c=db.supp_q_c[s : s + 1],
        score=db.supp_score[s : s + 1],
        supplementary=np.ones(1, dtype=bool),
        rotation_mask=np.ones(1, dtype=np.uint64),
        rotation_candidates=np.array(
            [relative_set(int(sets.mask[g]), int(sets.index[g]), sets.num_rotations) | 1],
            dtype=np.uint64,
        ),
    )


def relative_set(mask: int, index: int, num_rotations: int) -> int:
    """A set of absolute sweep rotations (bit k: theta_k) relative to rotation ``index``
    (bit j: index + j, mod N_r): the encoding of ``SceneGrasps.pos_rotation_mask``.
    """
    full = (1 << num_rotations) - 1
    mask &= full
    return ((mask >> index) | (mask << (num_rotations - index))) & full


def _object_grasps(
    checker: SceneCollisionChecker, own_index: int, obj: SceneObject, order: str
) -> _ObjectGrasps:
    """Check an object's majors in the scene, falling back to supplementary grasps."""
    db = obj.db
    majors = db.major_grasps().transformed(obj.T_world_obj)
    blocked = checker.collides(majors.poses(), own_index)
    free = np.flatnonzero(~blocked)
    positives = [_free_majors(checker, own_index, db, majors, free)]
    scene_negatives = []
    blocked_indices: list[int] = np.flatnonzero(blocked).tolist()
    sets = db.rotation_sets()  # once per object, not once per fall-back
    for g in blocked_indices:
        s = _choose_supplementary(checker, own_index, db, majors, g, order)
        if s < 0:
            scene_negatives.append((own_index, majors.points[g], majors.approach[g]))
            continue
        positives.append(_fallback(own_index, db, sets, majors, g, s))
    return _ObjectGrasps(positives, scene_negatives)


def _carried_negatives(
    own_index: int, obj: SceneObject
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The object's single-object negatives p_neg in the world: (object, points, normals)."""
    db = obj.db
    R, t = obj.T_world_obj[:3, :3], obj.T_world_obj[:3, 3]
    return np.full(db.num_negative, own_index), db.neg_points @ R.T + t, db.neg_normals @ R.T


def _cat(
    parts: Sequence[np.ndarray], shape: tuple[int, ...] = (0,), dtype: DTypeLike = np.float64
) -> np.ndarray:
    """The non-empty parts concatenated as ``dtype`` (an empty ``shape`` array when none)."""
    arrays = [np.asarray(p) for p in parts if len(p)]
    return np.concatenate(arrays).astype(dtype) if arrays else np.zeros(shape, dtype)


def _scene_grasps(
    positives: list[_Positives],
    scene_negatives: list[tuple[int, np.ndarray, np.ndarray]],
    carried: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
    timings: SceneGraspTimings,
    num_rotations: int,
) -> SceneGrasps:
    """Concatenate the objects' parts into the scene's labels."""

    def pos(name: str, shape: tuple[int, ...] = (0,), dtype: DTypeLike = np.float64) -> np.ndarray:
        return _cat([getattr(p, name) for p in positives], shape, dtype)

    return SceneGrasps(
        pos_object=pos("object_index", dtype=np.int64),
        pos_grasps=GraspBatch(
            pos("points", (0, 3)), pos("approach", (0, 3)), pos("opening", (0, 3)), pos("depth")
        ),
        pos_width=pos("width"),
        pos_q_c=pos("q_c"),
        pos_score=pos("score"),
        pos_supplementary=pos("supplementary", dtype=bool),
        scene_neg_object=np.asarray([o for o, _, _ in scene_negatives], dtype=np.int64),
        scene_neg_points=np.asarray([p for _, p, _ in scene_negatives], dtype=np.float64).reshape(
            -1, 3
        ),
        scene_neg_normals=np.asarray([n for _, _, n in scene_negatives], dtype=np.float64).reshape(
            -1, 3
        ),
        neg_object=_cat([o for o, _, _ in carried], dtype=np.int64),
        neg_points=_cat([p for _, p, _ in carried], (0, 3)),
        neg_normals=_cat([n for _, _, n in carried], (0, 3)),
        timings=timings,
        pos_rotation_mask=pos("rotation_mask", dtype=np.uint64),
        num_rotations=num_rotations,
        pos_rotation_candidates=pos("rotation_candidates", dtype=np.uint64),
    )


def label_scene_grasps(
    objects: list[SceneObject],
    gripper: GripperSpec,
    config: SceneGraspConfig,
    checker: SceneCollisionChecker | None = None,
) -> SceneGrasps:
    """Algorithm 1 steps 4-15 for a scene of resting objects.

    ``checker`` may be passed in to reuse its collision objects (built for ``objects``).
    """
    checker = checker or SceneCollisionChecker(objects, gripper, config)
    num_rotations = objects[0].db.num_rotations if objects else 36
    positives: list[_Positives] = []
    scene_negatives: list[tuple[int, np.ndarray, np.ndarray]] = []
    carried = []
    for i, obj in enumerate(objects):
        found = _object_grasps(checker, i, obj, config.supplementary_order)
        positives += found.positives
        scene_negatives += found.scene_negatives
        carried.append(_carried_negatives(i, obj))
    return _scene_grasps(positives, scene_negatives, carried, checker.timings, num_rotations)


def _free_rotations(
    checker: SceneCollisionChecker,
    own_index: int,
    db: GraspDatabase,
    majors: GraspBatch,
    free: np.ndarray,
) -> np.ndarray:
    """(F,) uint64 rotation sets of the free majors in the scene, relative to each major's r:
    the other valid rotations of its point (grasp database v2) that are collision-free here.
    """
    sets = db.rotation_sets()
    R = sets.num_rotations
    masks = np.ones(len(free), dtype=np.uint64)  # bit 0: the major, free by construction
    valid = sets.valid()[free]
    valid[np.arange(len(free)), sets.index[free]] = False
    rows, ks = np.nonzero(valid)
    if not len(rows):
        return masks
    g = free[rows]
    openings = rotated_openings(majors.approach[g], majors.opening[g], sets.index[g], R)
    batch = GraspBatch(
        majors.points[g],
        majors.approach[g],
        openings[np.arange(len(g)), ks],
        sets.depth[g, ks].astype(np.float64),
    )
    ok = ~checker.collides(batch.poses(), own_index)
    relative = ((ks - sets.index[g]) % R).astype(np.uint64)
    np.bitwise_or.at(masks, rows[ok], np.left_shift(np.uint64(1), relative[ok]))
    return masks
