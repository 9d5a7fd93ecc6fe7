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
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
import trimesh

from graspnet2.geometry.grasp import GraspBatch
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.labelling.config import (
    LabellingConfig,
    NegativeRule,
    rotation_stride,
    supplementary_cap,
    supplementary_steps,
)
from graspnet2.labelling.database import GraspDatabase, rotation_rows
from graspnet2.labelling.planned import (
    ChunkMajors,
    Majors,
    QualityReference,
    Supplementary,
    database_meta,
    grasp_database,
    plan_counts,
)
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
from graspnet2.quality import reference_quality

if TYPE_CHECKING:  # only a type: planning works on any object exposing the ObjectMesh fields
    from graspnet2.objects import ObjectMesh

log = logging.getLogger(__name__)

# Chunk of points planned at a time when a major budget may stop the loop: small enough that
# the sweep of unplanned points is mostly skipped, large enough to keep the vector work.
_BUDGET_CHUNK_POINTS = 50
_FIELDS = ("points", "approach", "opening", "depth")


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
) -> ChunkMajors:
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
    return ChunkMajors(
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


def _quality_reference(
    obj: ObjectMesh, gripper: GripperSpec, config: LabellingConfig
) -> QualityReference:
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
    return QualityReference(center, torque_scale, ref_width, q_ref)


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
) -> list[ChunkMajors]:
    """Plan the swept points chunk by chunk, up to the point that reaches the major budget."""
    N = config.num_points
    # Points are independent: planned in chunks, the database is the same as in one go; with
    # a major budget the loop stops inside the chunk that reaches it.
    chunk = N if config.max_majors is None else min(N, _BUDGET_CHUNK_POINTS)
    chunks: list[ChunkMajors] = []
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


def _merge_chunks(chunks: list[ChunkMajors]) -> Majors:
    """The majors of all planned chunks, in sample order."""
    is_major = np.concatenate([c.is_major for c in chunks])
    return Majors(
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
) -> Supplementary:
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
    return Supplementary(per_major, supp, supp_result, order, offsets)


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
    counts = plan_counts(config, majors, supp, stride, len(negative))
    meta = database_meta(obj, gripper, config, reference, counts, timings)
    log.debug("%s: %s", obj.name, meta["counts"])
    return grasp_database(obj.name, meta, majors, supp, points[negative], normals[negative])
