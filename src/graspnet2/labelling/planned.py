"""What planning one object produces (paper IV.A), and the grasp database it becomes: the chosen
majors, their supplementary fall-backs, the counts and the database's metadata.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np

from graspnet2.geometry.grasp import GraspBatch
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.labelling.config import LabellingConfig
from graspnet2.labelling.database import GraspDatabase
from graspnet2.labelling.scoring import PlanningTimings

if TYPE_CHECKING:  # only a type: planning works on any object exposing the ObjectMesh fields
    from graspnet2.objects import ObjectMesh


@dataclass(frozen=True)
class ChunkMajors:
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
        """One past the last sampled point of the chunk."""
        return self.start + len(self.is_major)

    def head(self, n: int) -> ChunkMajors:
        """The first ``n`` points of the chunk only."""
        keep = self.major_idx < self.start + n
        return ChunkMajors(
            self.start,
            self.is_major[:n],
            self.major_idx[keep],
            self.major[np.flatnonzero(keep)],
            {k: v[keep] for k, v in self.major_res.items()},
            int(self.valid_per_point[:n].sum()),
            self.valid_per_point[:n],
            {k: v[keep] for k, v in self.rotations.items()},
        )


@dataclass(frozen=True)
class QualityReference:
    """The object's Ferrari-Canny settings: centre of mass, torque scale and normalisation."""

    center: np.ndarray  # (3,) centre of mass, metres
    torque_scale: float
    ref_width: float  # width of the reference pinch, metres
    q_ref: float


@dataclass(frozen=True)
class Majors:
    """The major grasps of every planned point, merged over the chunks."""

    planned: int  # points planned (all N unless a major budget stopped the loop)
    is_major: np.ndarray  # (planned,)
    major_idx: np.ndarray  # (M,) sample indices of the majors
    grasps: GraspBatch
    result: dict[str, np.ndarray]  # score_rotations' arrays at the majors
    rotations: dict[str, np.ndarray]  # the majors' rotation sets (database.RotationSets)
    valid_rotations: int


@dataclass(frozen=True)
class Supplementary:
    """The fall-back candidates of the majors and which of them the database keeps."""

    per_major: int | None  # the per-major bound used (supplementary_cap)
    grasps: GraspBatch  # every candidate
    result: dict[str, np.ndarray]  # score_supplementary's arrays per candidate
    order: np.ndarray  # (S,) the kept candidates, by owner, then descending score (and Q_c)
    offsets: np.ndarray  # (M + 1,) each major's range in ``order``


def plan_counts(
    config: LabellingConfig, majors: Majors, supp: Supplementary, stride: int, negative: int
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


def database_meta(
    obj: ObjectMesh,
    gripper: GripperSpec,
    config: LabellingConfig,
    reference: QualityReference,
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


def grasp_database(
    name: str,
    meta: dict,
    majors: Majors,
    supp: Supplementary,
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
