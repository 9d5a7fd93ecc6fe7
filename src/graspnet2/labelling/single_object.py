"""Single-object grasp planning (paper IV.A).

For one object: sample N surface points with normals; rotate the gripper N_r times about
each normal; sweep it in along -n to the deepest collision-free approach distance; keep the
rotations deeper than D_min; close the jaws there (ray casting) and score them with
Ferrari-Canny; the best rotation of a point is its major grasp, and its supplementary grasps
are the same (p, n, r) closed every 1 mm from D_min to the major depth. Points with no
usable rotation become negative points (see ``LabellingConfig.negative_rule``).
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass, field, replace
from typing import TYPE_CHECKING, Literal

import numpy as np
import trimesh

from graspnet2.geometry.grasp import GraspBatch
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.labelling.contacts import ContactConfig
from graspnet2.labelling.database import GraspDatabase, rotation_rows
from graspnet2.labelling.scoring import (
    PlanningTimings,
    QualitySearch,
    Scoring,
    fill_soft,
    score_all,
    score_rotations,
    score_supplementary,
)
from graspnet2.labelling.sweep import ApproachSweep, SweepConfig, opening_vectors
from graspnet2.quality import GraspQualityConfig, reference_quality
from graspnet2.validation import checked, frozen_config

if TYPE_CHECKING:  # only a type: planning works on any object exposing the ObjectMesh fields
    from graspnet2.objects import ObjectMesh

log = logging.getLogger(__name__)

NegativeRule = Literal["no_force_closure", "no_valid_rotation"]


@frozen_config(ValueError)
class LabellingConfig:
    """Constants of single-object planning, with the paper's defaults (IV.A).

    Attributes:
        num_points: N surface points sampled per object (300).
        num_rotations: N_r rotations of r about n, over half a turn (36: 5 degree steps).
        d_min_m: D_min, the shallowest acceptable approach distance (20 mm).
        supplementary_step_m: depth step of supplementary grasps (1 mm).
        supplementary_min_depth_m: the shallowest fall-back depth; None: D_min (the paper).
            Majors still go down to D_min (a low object lying flat has no deeper grasp),
            but a fall-back that shallow mostly slides out of the fingers when executed.
        max_supplementary: at most this many fall-back depths per major, spread evenly over
            the steps from the fall-back floor (D_min by default) to the deepest one below the
            major (both kept); None: every
            step (the paper). Fall-backs are most of a small object's planning time: every
            depth is a jaw closing and two hulls.
        max_supplementary_per_object: at most this many fall-back candidates per object: the
            per-major bound above drops to the largest one (at least 2) whose candidates fit;
            None: no per-object bound (the paper). An object that fits the gripper in every
            rotation has hundreds of majors, and each of them needs fewer fall-backs: a
            neighbouring point's major is another way in.
        max_majors: plan the sampled points in their (i.i.d., so uniformly spread) sample
            order until this many majors are found; the remaining points are not planned
            (neither positive nor negative: ``meta["counts"]["points_planned"]``). The
            database is then exactly the full one restricted to the planned points. None:
            plan all N (the paper). It bounds the work on small objects, where nearly every
            point and rotation is a grasp.
        max_candidates: when the sweep leaves more valid (point, rotation) pairs than this,
            every point keeps only every s-th rotation (s = ceil(valid / max_candidates): 10
            degree steps at s = 2), so every point is still planned; None: all N_r (the
            paper). On an object that fits every rotation the 36 neighbouring rotations of a
            point are near-duplicates, and closing and scoring them is most of its time.
        density_kg_m3: object density for the mass (0.5 g/cm^3).
        torque_scale: Ferrari-Canny torque scale; None uses 1 / (largest distance from the
            centre of mass to a mesh vertex), so torques are unit-free and comparable to
            forces.
        negative_rule: "no_force_closure" (default): a point is negative when no rotation
            is valid or none has Q_c > 0, so a positive label always means a force-closure
            grasp; "no_valid_rotation": the paper's literal rule (only an empty g^r makes a
            negative point; majors with Q_c = 0 are kept).
    """

    num_points: int = checked(300, ge=1)
    # labelling/database.py stores a point's valid rotations as a uint64 bitmask
    num_rotations: int = checked(36, ge=1, le=64)
    d_min_m: float = checked(0.020, gt=0, lt=0.5, unit="m")
    supplementary_step_m: float = checked(0.001, gt=0)
    supplementary_min_depth_m: float | None = checked(
        None, ge="d_min_m", lt=0.5, unit="m", note="None: D_min"
    )
    max_supplementary: int | None = checked(
        None, ge=2, note="D_min and the deepest step; None: every step"
    )
    max_supplementary_per_object: int | None = checked(None, ge=2, note="None: no bound")
    max_majors: int | None = checked(None, ge=1, note="None: plan all N")
    max_candidates: int | None = checked(None, ge=1, note="None: every rotation")
    density_kg_m3: float = 500.0
    torque_scale: float | None = None
    negative_rule: NegativeRule = checked(
        "no_force_closure", choices=("no_force_closure", "no_valid_rotation")
    )
    sweep: SweepConfig = field(default_factory=SweepConfig)
    contacts: ContactConfig = field(default_factory=ContactConfig)
    quality: GraspQualityConfig = field(default_factory=GraspQualityConfig)

    def to_dict(self) -> dict:
        """The plain-dict form that grasp databases record in ``meta["labelling"]``."""
        return asdict(self)


def supplementary_steps(
    steps: np.ndarray, max_per_major: int | None
) -> tuple[np.ndarray, np.ndarray]:
    """Which depth steps of each major become fall-back candidates.

    Args:
        steps: (G,) number of depth steps below each major (step k is floor + k * step, the
            floor being D_min or ``supplementary_min_depth_m``).
        max_per_major: at most this many per major, spread evenly with the first and last
            kept (``round(linspace(0, n - 1, max))``: distinct, as n - 1 >= max - 1); None:
            all.

    Returns:
        owner (S,) the major of each candidate and local (S,) its step index, grouped by owner.
    """
    kept = steps if max_per_major is None else np.minimum(steps, max_per_major)
    owner = np.repeat(np.arange(len(steps)), kept)
    j = np.arange(len(owner)) - np.repeat(np.cumsum(kept) - kept, kept)  # rank within owner
    n = steps[owner]
    m = kept[owner]
    spread = np.floor(j * (n - 1) / np.maximum(m - 1, 1) + 0.5).astype(int)
    local = np.where(n > m, spread, j)
    return owner, local.astype(int)


def supplementary_cap(
    steps: np.ndarray, max_per_major: int | None, max_per_object: int | None
) -> int | None:
    """The per-major fall-back bound that keeps an object within ``max_per_object``.

    Args:
        steps: (G,) depth steps below each major.
        max_per_major: ``LabellingConfig.max_supplementary`` (None: every step).
        max_per_object: ``LabellingConfig.max_supplementary_per_object`` (None: no bound).

    Returns:
        ``max_per_major`` when its candidates fit (or there is no per-object bound), else the
        largest k >= 2 with ``sum(min(steps, k)) <= max_per_object`` (2 when none fits).
    """
    steps = np.asarray(steps)
    if max_per_object is None or not len(steps):
        return max_per_major
    top = int(steps.max()) if max_per_major is None else max_per_major
    if int(np.minimum(steps, top).sum()) <= max_per_object:
        return max_per_major
    ks = np.arange(2, max(top, 2) + 1)
    totals = np.minimum(steps[None, :], ks[:, None]).sum(axis=1)  # nondecreasing in k
    fits = ks[totals <= max_per_object]
    return int(fits[-1]) if len(fits) else 2


def rotation_stride(valid: int, max_candidates: int | None) -> int:
    """Every how many rotations a point keeps so that ``valid`` candidates fit (1: all)."""
    if max_candidates is None or valid <= max_candidates:
        return 1
    return -(-valid // max_candidates)


# Chunk of points planned at a time when a major budget may stop the loop: small enough that
# the sweep of unplanned points is mostly skipped, large enough to keep the vector work.
_BUDGET_CHUNK_POINTS = 50
_FIELDS = ("points", "approach", "opening", "depth")


@dataclass(frozen=True)
class _ChunkMajors:
    """The majors of the sampled points ``start .. start + len(is_major)``."""

    start: int
    is_major: np.ndarray  # (n,) per point of the chunk
    major_idx: np.ndarray  # (M,) sample indices (global) of the majors, ascending
    major: GraspBatch
    major_res: dict[str, np.ndarray]  # score_rotations' arrays at the majors' rows
    valid_rotations: int
    valid_per_point: np.ndarray  # (n,) rotations deeper than D_min
    rotations: dict[str, np.ndarray]  # the majors' rotation sets (database.RotationSets)

    @property
    def end(self) -> int:
        return self.start + len(self.is_major)

    def head(self, n: int) -> _ChunkMajors:
        """The first ``n`` points of the chunk only."""
        keep = self.major_idx < self.start + n
        return _ChunkMajors(
            self.start,
            self.is_major[:n],
            self.major_idx[keep],
            self.major[np.flatnonzero(keep)],
            {k: v[keep] for k, v in self.major_res.items()},
            int(self.valid_per_point[:n].sum()),
            self.valid_per_point[:n],
            {k: v[keep] for k, v in self.rotations.items()},
        )


def _write_scores(
    score_grid: np.ndarray,
    qc_grid: np.ndarray,
    pi: np.ndarray,
    ri: np.ndarray,
    result: dict[str, np.ndarray],
) -> None:
    """Write scored (point, rotation) pairs into the grids (-0.5: the jaws did not close)."""
    score_grid[pi, ri] = np.where(result["valid"], result["score"], -0.5)
    qc_grid[pi, ri] = np.where(result["valid"], result["q_c"], -0.5)


def _choose_majors(
    score_grid: np.ndarray,
    qc_grid: np.ndarray,
    rotation_valid: np.ndarray,
    negative_rule: NegativeRule,
) -> tuple[np.ndarray, np.ndarray]:
    """Each point's best rotation (n,) and whether that rotation is a major grasp (n,)."""
    n, R = rotation_valid.shape
    best = np.lexsort((-qc_grid, -score_grid), axis=1)[:, 0] if R > 1 else np.zeros(n, dtype=int)
    at = np.arange(n)
    best_valid = rotation_valid[at, best] & (score_grid[at, best] > -0.75)
    # an invalid jaw closure is no grasp at all
    best_valid &= qc_grid[at, best] > -0.25
    if negative_rule == "no_force_closure":
        is_major = best_valid & (qc_grid[at, best] > 0.0)
    else:
        is_major = best_valid
    return best, is_major


def _rescore_major_points(
    score_grid: np.ndarray,
    qc_grid: np.ndarray,
    is_major: np.ndarray,
    pi: np.ndarray,
    ri: np.ndarray,
    candidates: GraspBatch,
    result: dict[str, np.ndarray],
    scoring: Scoring,
    timings: PlanningTimings,
) -> None:
    """Score the rotations of the majors' points that the staged search left open, exactly."""
    # every rotation of a major's point that passes the same check as the major itself;
    # the staged search left the rotations that could not win unscored (q_fc NaN): score
    # those of the majors' points exactly (the majors are already chosen, so this changes
    # none of them)
    at_major = np.zeros(len(is_major), dtype=bool)
    at_major[np.flatnonzero(is_major)] = True
    # (score 0 there: no hard force closure, a fail either way; score > 0: an upper bound)
    redo = np.flatnonzero(at_major[pi] & np.isnan(result["q_fc"]) & (result["score"] > 0))
    if len(redo):
        exact = score_all(scoring, candidates[redo], timings)
        _write_scores(score_grid, qc_grid, pi[redo], ri[redo], exact)


def _passing_rotations(
    score_grid: np.ndarray,
    qc_grid: np.ndarray,
    rotation_valid: np.ndarray,
    negative_rule: NegativeRule,
) -> np.ndarray:
    """(n, R) the rotations that pass the same check as a major."""
    passes = rotation_valid & (score_grid > -0.75) & (qc_grid > -0.25)
    if negative_rule == "no_force_closure":
        passes &= qc_grid > 0.0
    return passes


def _plan_chunk(
    points: np.ndarray,
    normals: np.ndarray,
    start: int,
    d_deepest: np.ndarray,
    openings: np.ndarray,
    rotation_valid: np.ndarray,
    scoring: Scoring,
    config: LabellingConfig,
    timings: PlanningTimings,
) -> _ChunkMajors:
    """Close and score the valid rotations of some swept points and pick each one's major."""
    n, R = len(points), config.num_rotations

    # --- close and score every valid rotation
    pi, ri = np.nonzero(rotation_valid)
    timings.num_candidates += len(pi)
    candidates = GraspBatch(points[pi], normals[pi], openings[pi, ri], d_deepest[pi, ri])
    result = score_rotations(scoring, candidates, pi, n, timings)

    # --- major grasp per point: best score (ties: larger Q_c, then the shallower rotation index)
    score_grid = np.full((n, R), -1.0)
    qc_grid = np.full((n, R), -1.0)
    _write_scores(score_grid, qc_grid, pi, ri, result)
    best, is_major = _choose_majors(score_grid, qc_grid, rotation_valid, config.negative_rule)
    candidate_row = -np.ones((n, R), dtype=np.int64)
    candidate_row[pi, ri] = np.arange(len(pi))
    local = np.flatnonzero(is_major)
    rows = candidate_row[local, best[local]]
    _rescore_major_points(
        score_grid, qc_grid, is_major, pi, ri, candidates, result, scoring, timings
    )
    passes = _passing_rotations(score_grid, qc_grid, rotation_valid, config.negative_rule)
    return _ChunkMajors(
        start=start,
        is_major=is_major,
        major_idx=start + local,
        major=candidates[rows],
        major_res={k: v[rows] for k, v in result.items()},
        valid_rotations=int(rotation_valid.sum()),
        valid_per_point=rotation_valid.sum(axis=1),
        rotations=rotation_rows(
            best[local], passes[local], rotation_valid[local], d_deepest[local], score_grid[local]
        ),
    )


def sweep_samples(
    mesh: trimesh.Trimesh, config: SweepConfig, rng: np.random.Generator
) -> np.ndarray:
    """Dense surface samples (plus all vertices) used by the collision sweep, (P, 3) metres."""
    count = int(min(config.max_samples, np.ceil(1.5 * mesh.area / config.sample_spacing_m**2)))
    samples, _ = trimesh.sample.sample_surface(mesh, count, seed=int(rng.integers(2**31)))
    return np.concatenate([np.asarray(samples), np.asarray(mesh.vertices)], axis=0)


@dataclass(frozen=True)
class _QualityReference:
    """The object's Ferrari-Canny settings: centre of mass, torque scale and normalisation."""

    center: np.ndarray  # (3,) centre of mass, metres
    torque_scale: float
    ref_width: float  # width of the reference pinch, metres
    q_ref: float


@dataclass(frozen=True)
class _Majors:
    """The major grasps of every planned point, merged over the chunks."""

    planned: int  # points planned (all N unless a major budget stopped the loop)
    is_major: np.ndarray  # (planned,)
    major_idx: np.ndarray  # (M,) sample indices of the majors
    grasps: GraspBatch
    result: dict[str, np.ndarray]  # score_rotations' arrays at the majors
    rotations: dict[str, np.ndarray]  # the majors' rotation sets (database.RotationSets)
    valid_rotations: int


@dataclass(frozen=True)
class _Supplementary:
    """The fall-back candidates of the majors and which of them the database keeps."""

    per_major: int | None  # the per-major bound used (supplementary_cap)
    grasps: GraspBatch  # every candidate
    result: dict[str, np.ndarray]  # score_supplementary's arrays per candidate
    order: np.ndarray  # (S,) the kept candidates, by owner, then descending score (and Q_c)
    offsets: np.ndarray  # (M + 1,) each major's range in ``order``


def _quality_reference(
    obj: ObjectMesh, gripper: GripperSpec, config: LabellingConfig
) -> _QualityReference:
    """The Ferrari-Canny centre, torque scale and reference quality of the object."""
    center = np.asarray(obj.center_of_mass, dtype=np.float64)
    torque_scale = (
        config.torque_scale
        if config.torque_scale is not None
        else 1.0 / float(obj.max_vertex_distance_from_com_m)
    )
    # Normalise by a pinch as wide as the gripper opens: measured on boxes, a reference at the
    # object's own width makes half the grasps clip at 1 and erases their ranking.
    ref_width = float(gripper.max_opening_m)
    q_ref = reference_quality(center, torque_scale, ref_width, config.quality)
    return _QualityReference(center, torque_scale, ref_width, q_ref)


def _sample_points(
    mesh: trimesh.Trimesh, config: LabellingConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The N grasp points (N, 3) with their normals (N, 3), then the sweep's dense samples."""
    points, face_index = trimesh.sample.sample_surface(
        mesh, config.num_points, seed=int(rng.integers(2**31))
    )
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(mesh.face_normals[face_index], dtype=np.float64)
    dense = sweep_samples(mesh, config.sweep, rng)
    return points, normals, dense


def _sweep_points(
    gripper: GripperSpec,
    config: LabellingConfig,
    dense: np.ndarray,
    points: np.ndarray,
    normals: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The collision sweep: d_deepest (N, R) and opening vectors (N, R, 3) of every rotation."""
    sweep = ApproachSweep(gripper, config.num_rotations, config.sweep)
    N, R = config.num_points, config.num_rotations
    d_deepest = np.empty((N, R))
    openings = np.empty((N, R, 3))
    for i in range(N):
        d_deepest[i] = sweep.deepest(dense, points[i], normals[i])
        openings[i] = opening_vectors(normals[i], sweep.angles)
    return d_deepest, openings


def _valid_rotations(d_deepest: np.ndarray, config: LabellingConfig) -> tuple[np.ndarray, int]:
    """(N, R) the rotations deeper than D_min that are kept, and the rotation stride."""
    rotation_valid = d_deepest > config.d_min_m
    stride = rotation_stride(int(rotation_valid.sum()), config.max_candidates)
    rotation_valid[:, np.arange(config.num_rotations) % stride != 0] = False
    return rotation_valid, stride


def _plan_points(
    points: np.ndarray,
    normals: np.ndarray,
    d_deepest: np.ndarray,
    openings: np.ndarray,
    rotation_valid: np.ndarray,
    scoring: Scoring,
    config: LabellingConfig,
    timings: PlanningTimings,
) -> list[_ChunkMajors]:
    """Plan the swept points chunk by chunk, up to the point that reaches the major budget."""
    N = config.num_points
    # Points are independent: planned in chunks, the database is the same as in one go; with
    # a major budget the loop stops inside the chunk that reaches it.
    chunk = N if config.max_majors is None else min(N, _BUDGET_CHUNK_POINTS)
    chunks: list[_ChunkMajors] = []
    found = 0
    for lo in range(0, N, chunk):
        at = slice(lo, lo + chunk)
        part = _plan_chunk(
            points[at],
            normals[at],
            lo,
            d_deepest[at],
            openings[at],
            rotation_valid[at],
            scoring,
            config,
            timings,
        )
        if config.max_majors is not None and found + len(part.major_idx) >= config.max_majors:
            part = part.head(int(part.major_idx[config.max_majors - found - 1]) + 1 - lo)
            chunks.append(part)
            break
        found += len(part.major_idx)
        chunks.append(part)
    return chunks


def _merge_chunks(chunks: list[_ChunkMajors]) -> _Majors:
    """The majors of all planned chunks, in sample order."""
    is_major = np.concatenate([c.is_major for c in chunks])
    return _Majors(
        planned=chunks[-1].end,
        is_major=is_major,
        major_idx=np.flatnonzero(is_major),
        grasps=GraspBatch(
            *(np.concatenate([getattr(c.major, f) for c in chunks]) for f in _FIELDS)
        ),
        result={k: np.concatenate([c.major_res[k] for c in chunks]) for k in chunks[0].major_res},
        rotations={
            k: np.concatenate([c.rotations[k] for c in chunks]) for k in chunks[0].rotations
        },
        valid_rotations=int(sum(c.valid_rotations for c in chunks)),
    )


def _plan_supplementary(
    major: GraspBatch, scoring: Scoring, config: LabellingConfig, timings: PlanningTimings
) -> _Supplementary:
    """Close and score each major's fall-backs and keep those with force closure."""
    # --- supplementary grasps every step from D_min (or the fall-back floor) up to (excluding)
    # the major depth
    step = config.supplementary_step_m
    floor = (
        config.d_min_m
        if config.supplementary_min_depth_m is None
        else config.supplementary_min_depth_m
    )
    steps = np.maximum(0, np.ceil((major.depth - floor) / step - 1e-9).astype(int))
    per_major = supplementary_cap(
        steps, config.max_supplementary, config.max_supplementary_per_object
    )
    owner, local = supplementary_steps(steps, per_major)
    supp_depth = floor + step * local
    supp = GraspBatch(major.points[owner], major.approach[owner], major.opening[owner], supp_depth)
    supp_result = score_supplementary(scoring, supp, timings)
    keep = supp_result["valid"] & (supp_result["q_c"] > 0.0)
    # sort: by owner, then descending score (then descending Q_c)
    order = np.lexsort((-supp_result["q_c"], -supp_result["score"], owner))
    order = order[keep[order]]
    supp_owner = owner[order]
    offsets = np.concatenate([[0], np.cumsum(np.bincount(supp_owner, minlength=len(major)))])
    return _Supplementary(per_major, supp, supp_result, order, offsets)


def _plan_counts(
    config: LabellingConfig, majors: _Majors, supp: _Supplementary, stride: int, negative: int
) -> dict:
    """The database's ``meta["counts"]``: how much of each kind was planned."""
    masks = majors.rotations["mask"]
    return {
        "points": config.num_points,
        "points_planned": int(majors.planned),
        "rotations": config.num_rotations,
        "valid_rotations": majors.valid_rotations,
        "supplementary_per_major": supp.per_major,
        "rotation_stride": stride,
        "major": int(len(majors.grasps)),
        "supplementary": int(len(supp.order)),
        "negative": int(negative),
        "median_valid_rotations_per_major": float(
            np.median([int(m).bit_count() for m in masks.tolist()]) if len(masks) else 0.0
        ),
    }


def _database_meta(
    obj: ObjectMesh,
    gripper: GripperSpec,
    config: LabellingConfig,
    reference: _QualityReference,
    counts: dict,
    timings: PlanningTimings,
) -> dict:
    """The database's ``meta``: the object, planner settings, counts and timings."""
    q_ref = reference.q_ref
    return {
        "object_source": str(obj.source),
        # the load-time rescaling to fit the gripper (1.0: the set's own size) and the result
        "object_scale": float(obj.scale),
        "min_width_m": float(obj.min_width_m),
        "center_of_mass": reference.center.tolist(),
        "mass_kg": float(obj.mass_kg(config.density_kg_m3)),
        "volume_m3": float(obj.volume_m3),
        "torque_scale": float(reference.torque_scale),
        "q_ref": None if q_ref is None else float(q_ref),
        "q_ref_width_m": reference.ref_width,
        "gripper": gripper.to_dict(),
        "labelling": config.to_dict(),
        "counts": counts,
        "timings_s": asdict(timings),
    }


def _grasp_database(
    name: str,
    meta: dict,
    majors: _Majors,
    supp: _Supplementary,
    neg_points: np.ndarray,
    neg_normals: np.ndarray,
) -> GraspDatabase:
    """Assemble the GraspDatabase from the planned majors, fall-backs and negatives."""
    major, major_res, order, rotations = majors.grasps, majors.result, supp.order, majors.rotations
    return GraspDatabase(
        object_name=name,
        meta=meta,
        major_points=major.points,
        major_approach=major.approach,
        major_opening=major.opening,
        major_depth=major.depth,
        major_width=major_res["width"],
        major_q_fc=major_res["q_fc"],
        major_q_c=major_res["q_c"],
        major_score=major_res["score"],
        major_sample_index=majors.major_idx.astype(np.int64),
        supp_offsets=supp.offsets.astype(np.int64),
        supp_depth=supp.grasps.depth[order],
        supp_width=supp.result["width"][order],
        supp_q_fc=supp.result["q_fc"][order],
        supp_q_c=supp.result["q_c"][order],
        supp_score=supp.result["score"][order],
        neg_points=neg_points,
        neg_normals=neg_normals,
        major_rotation_index=rotations["index"],
        major_rotation_mask=rotations["mask"],
        major_rotation_tested=rotations["tested"],
        major_rotation_depth=rotations["depth"],
        major_rotation_score=rotations["score"],
    )


def plan_object(
    obj: ObjectMesh,
    gripper: GripperSpec,
    config: LabellingConfig,
    rng: np.random.Generator,
    *,
    search: QualitySearch = "staged",
) -> GraspDatabase:
    """Plan the grasp database of one object (paper IV.A).

    Args:
        obj: a validated, watertight object (metres).
        gripper: the gripper.
        config: planner constants.
        rng: the only source of randomness (surface sampling).
        search: "staged" (default) builds the soft-finger hull only where a grasp can still
            be a major or a kept fall-back; "all" scores every candidate fully, the
            reference it must equal (``labelling.scoring``; tests and benchmarks).

    Returns:
        The object's GraspDatabase, with counts and per-phase timings in ``meta``.
    """
    if search not in ("staged", "all"):
        raise ValueError(f"search={search!r}: expected 'staged' or 'all'")
    timings = PlanningTimings()
    t_start = time.perf_counter()
    mesh = obj.mesh
    reference = _quality_reference(obj, gripper, config)
    points, normals, dense = _sample_points(mesh, config, rng)
    timings.sampling = time.perf_counter() - t_start

    t0 = time.perf_counter()
    d_deepest, openings = _sweep_points(gripper, config, dense, points, normals)
    timings.sweep = time.perf_counter() - t0
    rotation_valid, stride = _valid_rotations(d_deepest, config)

    scoring = Scoring(
        mesh,
        gripper,
        config.contacts,
        config.quality,
        reference.center,
        reference.torque_scale,
        reference.q_ref,
        search,
    )
    chunks = _plan_points(
        points, normals, d_deepest, openings, rotation_valid, scoring, config, timings
    )
    majors = _merge_chunks(chunks)
    supp = _plan_supplementary(majors.grasps, scoring, config, timings)
    negative = np.flatnonzero(~majors.is_major)  # of the planned points
    # staged: a major without force closure (negative_rule="no_valid_rotation") has no Q_fc yet
    q_fc = fill_soft(scoring, majors.grasps, majors.result["q_fc"], timings)
    majors = replace(majors, result={**majors.result, "q_fc": q_fc})
    timings.total = time.perf_counter() - t_start
    counts = _plan_counts(config, majors, supp, stride, len(negative))
    meta = _database_meta(obj, gripper, config, reference, counts, timings)
    log.debug("%s: %s", obj.name, meta["counts"])
    return _grasp_database(obj.name, meta, majors, supp, points[negative], normals[negative])
