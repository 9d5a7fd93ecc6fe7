"""Label transfer: observed object points take the labels of nearby planned grasp points.

Algorithm 1 labels only the planned grasp points it inserts into the cloud (R decides which
are visible), so a view carries as many positives as visible planned points: a few dozen out
of ~30k, and the network is supervised almost nowhere on the points it sees at inference.
Here each observed point q of object k takes the grasp of the nearest collision-free positive
g = (p, n, r, d) of the same object when

* |q - p| is within ``radius_factor`` x the labelling's sample spacing sqrt(area / N) (clipped
  to [min_radius_m, max_radius_m]), and
* the object's surface normal at q is within ``max_normal_angle_deg`` of n.

The grasp is re-anchored at q: approach n' = the surface normal at q (assumption 4 of the
paper), opening r projected orthogonal to n', the same depth d. Moving a grasp by millimetres
changes its contacts (measured: 84 % of moved grasps still pass within 1.5 mm, 48 % at 3-5 mm),
so with ``check`` every re-anchored grasp goes through the analytic check of the labels: the
open gripper with its approach volume against the ground and every object (own object
included), jaws closed on the object by ray casting, Q_c > 0 under the labelling's contact and
quality settings. Passing points become positives with the re-computed score; failing ones stay
unlabelled (not negative: a failed transfer says nothing about q itself).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from graspnet2.geometry.grasp import GraspBatch
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.labelling.contacts import ContactConfig, close_jaws
from graspnet2.labelling.scene_grasps import SceneCollisionChecker, SceneGrasps
from graspnet2.quality import GraspQualityConfig, force_closure, score_grasps_lazily
from graspnet2.validation import checked, frozen_config


@frozen_config(ValueError)
class LabelTransferConfig:
    """How planned positives are transferred to observed points.

    Attributes:
        enabled: transfer at all (off: the paper's labels, inserted grasp points only).
        radius_factor: transfer radius as a fraction of the labelling's mean sample spacing
            sqrt(surface area / N).
        min_radius_m, max_radius_m: clip of that radius, metres.
        max_normal_angle_deg: largest angle between the surface normal at q and the grasp's
            approach n.
        check: run the analytic check on each re-anchored grasp and keep only those that pass
            (off: every candidate becomes a positive, unchecked).
        max_checks_per_view: at most this many candidates are checked per view (a random
            subset when there are more; bounds the labelling time); None checks all.
        surface_samples: surface samples per object used to look up normals at observed points.
        fallback_rotations: give each supplementary fall-back positive the rotations of its
            major's set that pass the analytic check at the fall-back's own depth
            (:func:`check_fallback_rotation_sets`; off: the fall-back's rotation alone). The
            fall-backs are most of a pile's positives (63 % in 50 training scenes of the
            release corpus), and the transferred labels inherit their sets: off, 71 % of the
            labelled points held one valid rotation, and a prediction one 15-degree bin away
            from it counted as wrong (docs/model_card.md, "Where the top-5 precision is
            lost"). Generation costs about 1.5x as much with it.
    """

    enabled: bool = True
    radius_factor: float = checked(0.5, gt=0)
    min_radius_m: float = checked(0.0015, gt=0, le="max_radius_m", unit="m")
    max_radius_m: float = checked(0.004, gt=0, le=0.02, unit="m")
    max_normal_angle_deg: float = checked(20.0, gt=0, le=90)
    check: bool = True
    max_checks_per_view: int | None = checked(1000, ge=1)
    surface_samples: int = checked(20000, ge=100)
    fallback_rotations: bool = True


@dataclass(frozen=True, eq=False)
class TransferObject:
    """What the transfer needs of one scene object (object frame unless named otherwise).

    Attributes:
        mesh: the planning surface.
        T_world_obj: (4, 4) resting pose.
        spacing_m: the labelling's mean sample spacing sqrt(area / N) on it.
        center_of_mass, torque_scale, q_ref: the labelling's Ferrari-Canny settings for it.
        contacts, quality: the labelling's contact and quality settings.
        sample_points, sample_normals: dense surface samples for normal look-up.
    """

    mesh: trimesh.Trimesh
    T_world_obj: np.ndarray
    spacing_m: float
    center_of_mass: np.ndarray
    torque_scale: float
    q_ref: float | None
    contacts: ContactConfig
    quality: GraspQualityConfig
    sample_points: np.ndarray
    sample_normals: np.ndarray
    _tree: cKDTree = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_tree", cKDTree(self.sample_points))

    def radius_m(self, config: LabelTransferConfig) -> float:
        """The transfer radius on this object, metres."""
        radius = config.radius_factor * self.spacing_m
        return float(np.clip(radius, config.min_radius_m, config.max_radius_m))

    def normals_world(self, points_world: np.ndarray) -> np.ndarray:
        """(K, 3) outward surface normals at points on this object's surface (world frame)."""
        R, t = self.T_world_obj[:3, :3], self.T_world_obj[:3, 3]
        _, idx = self._tree.query((points_world - t) @ R, k=1)
        return self.sample_normals[idx] @ R.T


@dataclass(frozen=True, eq=False)
class TransferredLabels:
    """Observed points that became positives, and counts of how many were tried.

    Attributes:
        index: (K,) rows into the observed cloud.
        approach, opening: (K, 3) the re-anchored n' and r'.
        score: (K,) the re-computed score label.
        candidates: points within the radius with agreeing normals.
        checked: how many of them were checked (all unless capped).
        rotation_mask: (K,) uint64 the rotation set at the new point, relative to r': bit 0
            (r' itself, checked) and each other rotation of the source positive's set that
            passes the same check re-anchored there; None: r' alone.
    """

    index: np.ndarray
    approach: np.ndarray
    opening: np.ndarray
    score: np.ndarray
    candidates: int = 0
    checked: int = 0
    rotation_mask: np.ndarray | None = None

    @classmethod
    def empty(cls, candidates: int = 0, checked: int = 0) -> TransferredLabels:
        """No transferred labels (K = 0), with the counts of the search that found none."""
        z3 = np.zeros((0, 3))
        return cls(np.zeros(0, np.int64), z3, z3.copy(), np.zeros(0), candidates, checked)


def transfer_object(
    mesh: trimesh.Trimesh,
    T_world_obj: np.ndarray,
    database_meta: dict,
    config: LabelTransferConfig,
    rng: np.random.Generator,
) -> TransferObject:
    """Build the transfer data of one object from its grasp database's ``meta``.

    Args:
        mesh: the planning surface (object frame).
        T_world_obj: its resting pose.
        database_meta: ``GraspDatabase.meta`` (planner settings, centre of mass, torque scale).
        config: the transfer settings.
        rng: draws the normal look-up samples.
    """
    planner = database_meta["labelling"]
    # the planned points' spacing: a major budget (LabellingConfig.max_majors) plans fewer
    planned = database_meta.get("counts", {}).get("points_planned", planner["num_points"])
    spacing = float(np.sqrt(mesh.area / max(int(planned), 1)))
    points, faces = trimesh.sample.sample_surface(
        mesh, config.surface_samples, seed=int(rng.integers(2**31))
    )
    q_ref = database_meta.get("q_ref")
    return TransferObject(
        mesh=mesh,
        T_world_obj=np.asarray(T_world_obj, dtype=np.float64),
        spacing_m=spacing,
        center_of_mass=np.asarray(database_meta["center_of_mass"], dtype=np.float64),
        torque_scale=float(database_meta["torque_scale"]),
        q_ref=None if q_ref is None else float(q_ref),
        contacts=ContactConfig(**planner["contacts"]),
        quality=GraspQualityConfig(**planner["quality"]),
        sample_points=np.asarray(points, dtype=np.float64),
        sample_normals=np.asarray(mesh.face_normals[faces], dtype=np.float64),
    )


@dataclass(frozen=True)
class _Candidates:
    """Observed rows near a positive of their own object, with normals that agree with it."""

    rows: np.ndarray  # (K,) rows into the observed cloud
    src: np.ndarray  # (K,) the nearest positive of each row (index into the scene's)
    normals: np.ndarray  # (K, 3) surface normals at the rows, world frame


def _object_candidates(
    points_world: np.ndarray,
    segment: np.ndarray,
    grasps: SceneGrasps,
    k: int,
    obj: TransferObject,
    config: LabelTransferConfig,
    exclude: np.ndarray | None,
) -> _Candidates | None:
    """The candidates on object ``k`` (None: it has no observed rows or no positives)."""
    rows = np.flatnonzero(segment == k)
    if exclude is not None:
        rows = rows[~exclude[rows]]
    mine = np.flatnonzero(grasps.pos_object == k)
    if not len(rows) or not len(mine):
        return None
    pos = grasps.pos_grasps
    dist, nearest = cKDTree(pos.points[mine]).query(
        points_world[rows], k=1, distance_upper_bound=obj.radius_m(config)
    )
    near = np.isfinite(dist)
    rows, src = rows[near], mine[nearest[near]]
    if not len(rows):
        return None
    normals = obj.normals_world(points_world[rows])
    cos_max = np.cos(np.deg2rad(config.max_normal_angle_deg))
    agree = np.einsum("ki,ki->k", normals, pos.approach[src]) >= cos_max
    return _Candidates(rows[agree], src[agree], normals[agree])


def _find_candidates(
    points_world: np.ndarray,
    segment: np.ndarray,
    grasps: SceneGrasps,
    objects: list[TransferObject],
    config: LabelTransferConfig,
    exclude: np.ndarray | None,
) -> _Candidates | None:
    """The candidates of every object, in object order (None: there are none)."""
    found: list[_Candidates] = []
    for k, obj in enumerate(objects):
        part = _object_candidates(points_world, segment, grasps, k, obj, config, exclude)
        if part is not None:
            found.append(part)
    if not found or not sum(len(c.rows) for c in found):
        return None
    return _Candidates(
        np.concatenate([c.rows for c in found]),
        np.concatenate([c.src for c in found]),
        np.concatenate([c.normals for c in found]),
    )


def _checked_subset(
    found: _Candidates, config: LabelTransferConfig, rng: np.random.Generator
) -> _Candidates:
    """The candidates to check: a random subset of ``max_checks_per_view`` when over it."""
    cap = config.max_checks_per_view
    if config.check and cap is not None and len(found.rows) > cap:
        pick = np.sort(rng.choice(len(found.rows), size=cap, replace=False))
        return _Candidates(found.rows[pick], found.src[pick], found.normals[pick])
    return found


def _checked_labels(
    batch: GraspBatch,
    chosen: _Candidates,
    candidates: int,
    grasps: SceneGrasps,
    objects: list[TransferObject],
    collision: SceneCollisionChecker,
    gripper: GripperSpec,
) -> TransferredLabels:
    """The re-anchored grasps that pass the analytic check, with their rotation sets."""
    rows, src = chosen.rows, chosen.src
    passed, score = check_reanchored(batch, grasps.pos_object[src], objects, collision, gripper)
    kept = np.flatnonzero(passed)
    masks = transfer_rotation_sets(batch[kept], grasps, src[kept], objects, collision, gripper)
    return TransferredLabels(
        rows[kept].astype(np.int64),
        batch.approach[kept],
        batch.opening[kept],
        score[kept],
        candidates,
        len(rows),
        masks,
    )


def transfer_labels(
    points_world: np.ndarray,
    segment: np.ndarray,
    grasps: SceneGrasps,
    objects: list[TransferObject],
    collision: SceneCollisionChecker,
    gripper: GripperSpec,
    config: LabelTransferConfig,
    rng: np.random.Generator,
    exclude: np.ndarray | None = None,
) -> TransferredLabels:
    """Transfer the scene's positives to the observed points of one view.

    Args:
        points_world: (N, 3) observed points, metres.
        segment: (N,) object index per point, -1 on the ground.
        grasps: the scene's collision-free positives (Algorithm 1 steps 4-15).
        objects: per scene object (same order as ``grasps.pos_object`` indexes).
        collision: the scene's collision checker (ground + every object).
        gripper: the labels' gripper.
        config: the transfer settings.
        rng: picks the checked subset when candidates exceed ``max_checks_per_view``.
        exclude: (N,) rows never to label (None: none).

    Returns:
        The observed rows that became positives, with their labels.
    """
    points_world = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
    segment = np.asarray(segment).reshape(-1)
    if not config.enabled or grasps.num_pos == 0 or len(points_world) == 0:
        return TransferredLabels.empty()
    found = _find_candidates(points_world, segment, grasps, objects, config, exclude)
    if found is None:
        return TransferredLabels.empty()
    chosen = _checked_subset(found, config, rng)
    rows, src, pos = chosen.rows, chosen.src, grasps.pos_grasps
    batch = GraspBatch.create(points_world[rows], chosen.normals, pos.opening[src], pos.depth[src])
    if not config.check:
        return TransferredLabels(
            rows.astype(np.int64),
            batch.approach,
            batch.opening,
            grasps.pos_score[src].astype(np.float64),
            len(found.rows),
            0,
        )
    return _checked_labels(batch, chosen, len(found.rows), grasps, objects, collision, gripper)


def transfer_rotation_sets(
    batch: GraspBatch,
    grasps: SceneGrasps,
    src: np.ndarray,
    objects: list[TransferObject],
    collision: SceneCollisionChecker,
    gripper: GripperSpec,
) -> np.ndarray:
    """(K,) uint64 rotation sets of re-anchored grasps that passed (bit 0): each other
    rotation j of the source's set, r' turned about n' by j pi / N_r at the same depth, is
    kept when it passes :func:`check_reanchored` too.
    """
    masks = np.ones(len(batch), dtype=np.uint64)
    source = np.asarray(grasps.pos_rotation_mask, dtype=np.uint64)
    if not len(batch) or len(source) != grasps.num_pos:
        return masks
    R = grasps.num_rotations
    bits = (source[src][:, None] >> np.arange(1, R, dtype=np.uint64)[None, :]) & np.uint64(1)
    rows, js = np.nonzero(bits.astype(bool))
    if not len(rows):
        return masks
    js = js + 1
    angle = np.pi * js / R
    n, r = batch.approach[rows], batch.opening[rows]
    turned = np.cos(angle)[:, None] * r + np.sin(angle)[:, None] * np.cross(n, r)
    others = GraspBatch(batch.points[rows], n, turned, batch.depth[rows])
    ok, _ = check_reanchored(
        others, grasps.pos_object[src][rows], objects, collision, gripper, scored=False
    )
    np.bitwise_or.at(masks, rows[ok], np.left_shift(np.uint64(1), js[ok].astype(np.uint64)))
    return masks


def check_fallback_rotation_sets(
    grasps: SceneGrasps,
    objects: list[TransferObject],
    collision: SceneCollisionChecker,
    gripper: GripperSpec,
) -> SceneGrasps:
    """``grasps`` with each fall-back's rotation set checked: every candidate rotation
    (``pos_rotation_candidates``, the major's valid rotations) turned about n at the
    fall-back's depth is kept when it passes :func:`check_reanchored`, the check the
    transferred labels' sets pass (:func:`transfer_rotation_sets`). Majors are unchanged.
    """
    candidates = np.asarray(grasps.pos_rotation_candidates, dtype=np.uint64)
    if len(candidates) != grasps.num_pos or not grasps.num_pos:
        return grasps
    todo = np.flatnonzero(np.asarray(grasps.pos_supplementary, bool) & (candidates > 1))
    if not len(todo):
        return grasps
    as_sources = dataclasses.replace(grasps, pos_rotation_mask=candidates)
    sets = transfer_rotation_sets(
        grasps.pos_grasps[todo], as_sources, todo, objects, collision, gripper
    )
    masks = np.asarray(grasps.pos_rotation_mask, dtype=np.uint64).copy()
    masks[todo] |= sets
    return dataclasses.replace(grasps, pos_rotation_mask=masks)


def check_reanchored(
    batch: GraspBatch,
    object_index: np.ndarray,
    objects: list[TransferObject],
    collision: SceneCollisionChecker,
    gripper: GripperSpec,
    scored: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """The labels' analytic check of world-frame grasps, each closed on its own object.

    Args:
        batch: the K re-anchored grasps, world frame.
        object_index: (K,) the object in ``objects`` each grasp is closed on.
        objects: the scene's objects with their labelling settings.
        collision: the scene's collision checker (ground and every object, the own one too).
        gripper: the gripper the labels were made for.
        scored: also compute the score label; False gives the same verdicts with only the
            hulls they need (``force_closure``) and a score of 0.

    Returns:
        (passed (K,) bool, score (K,) normalised score label, 0 where not passed).
    """
    K = len(batch)
    passed, score = np.zeros(K, dtype=bool), np.zeros(K)
    if K == 0:
        return passed, score
    T_world = batch.poses()
    free = ~collision.collides(T_world, -1)  # -1: the own object is checked too
    for k in np.unique(object_index[free]):
        obj = objects[int(k)]
        sel = np.flatnonzero(free & (object_index == k))
        R, t = obj.T_world_obj[:3, :3], obj.T_world_obj[:3, 3]
        local = GraspBatch(
            (batch.points[sel] - t) @ R,
            batch.approach[sel] @ R,
            batch.opening[sel] @ R,
            batch.depth[sel],
        )
        contacts = close_jaws(obj.mesh, local, gripper, obj.contacts)
        ok = np.flatnonzero(contacts.valid)
        if not len(ok):
            continue
        if not scored:
            passed[sel[ok]] = force_closure(
                contacts.points[ok],
                contacts.normals[ok],
                obj.center_of_mass,
                obj.torque_scale,
                obj.quality,
            )
            continue
        quality = score_grasps_lazily(
            contacts.points[ok],
            contacts.normals[ok],
            obj.center_of_mass,
            obj.torque_scale,
            obj.quality,
            obj.q_ref,
        )
        good = quality.q_c > 0
        passed[sel[ok[good]]] = True
        score[sel[ok[good]]] = quality.score[good]
    return passed, score
