"""RAHP's settings and the matching of predicted grasps to a view's label grasps."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from graspnet2.data.schema import PointSource, SceneSample
from graspnet2.eval.errors import EvaluationError
from graspnet2.eval.judges.analytic import GraspCheck
from graspnet2.geometry.grasp_set import GraspSet
from graspnet2.validation import checked, frozen_config

RECORDS_FORMAT = "graspnet2.rahp_records"


RECORDS_VERSION = 1


LABEL_MODES = ("visible", "all")


INPUT_MODES = ("observed", "all")


_OBSERVED_SOURCES = (int(PointSource.GROUND), int(PointSource.OBSERVED))


# config fields that change a view record (the target precision only changes the sweep)
_RECORD_KEYS = (
    "position_tol_m",
    "approach_tol_deg",
    "opening_tol_deg",
    "same_object",
    "labels",
    "visibility_radius_m",
    "input_points",
    "max_grasps",
    "seed",
)


# values are stored as given (not coerced): record_fingerprint goes into the records
@frozen_config(EvaluationError)
class RahpConfig:
    """Matching, counting and the sweep (decisions in the module docstring).

    Attributes:
        position_tol_m: grasp points closer than this match, metres.
        approach_tol_deg: approach vectors n within this angle match, degrees.
        opening_tol_deg: opening axes r within this angle, up to sign, match, degrees.
        same_object: a prediction must close on the label's object to find it.
        target_precision: the precision RAHP is read at (0.99).
        labels: "visible" (label grasp points seen in the view) or "all" (the scene's).
        visibility_radius_m: a label is visible when an observed point lies this close to p.
        input_points: "observed" (ground and object points: what a camera gives) or "all"
            (the training cloud y_t including the added label points: leaks the labels).
        max_grasps: check at most this many predictions per view, the most confident first
            (None: all of them; the check costs about 1 ms per grasp).
        seed: base seed of the planner inputs (each view adds a hash of its key).
    """

    position_tol_m: float = checked(0.010, gt=0, lt=0.2, unit="m")
    approach_tol_deg: float = checked(30.0, gt=0, le=180, unit="degrees")
    opening_tol_deg: float = checked(30.0, gt=0, le=180, unit="degrees")
    same_object: bool = True
    target_precision: float = checked(0.99, gt=0, le=1)
    labels: str = checked("visible", choices=LABEL_MODES)
    visibility_radius_m: float = checked(0.001, gt=0, unit="m")
    input_points: str = checked("observed", choices=INPUT_MODES)
    max_grasps: int | None = checked(None, ge=1, note="None: all of them")
    seed: int = 0

    def record_fingerprint(self) -> dict[str, Any]:
        """The fields a stored view record depends on (resume refuses other values)."""
        return {k: getattr(self, k) for k in _RECORD_KEYS}


@dataclass(frozen=True, eq=False)
class LabelGrasps:
    """The label grasps a view is scored against (world frame, metres, unit vectors).

    Attributes:
        points: (L, 3) grasp points p.
        approach: (L, 3) n.
        opening: (L, 3) r.
        object_index: (L,) index into the sample's ``meta["object_names"]``.
        num_scene: how many label grasps the whole scene has.
    """

    points: np.ndarray
    approach: np.ndarray
    opening: np.ndarray
    object_index: np.ndarray
    num_scene: int

    def __len__(self) -> int:
        return int(self.points.shape[0])

    @classmethod
    def from_sample(cls, sample: SceneSample, config: RahpConfig) -> LabelGrasps:
        """The scene's label grasps, restricted to the visible ones unless ``labels="all"``."""
        g = sample.grasps
        keep = np.ones(sample.num_grasps, dtype=bool)
        if config.labels == "visible" and sample.num_grasps:
            observed = observed_points(sample)
            if len(observed):
                dist, _ = cKDTree(observed).query(
                    g["points"].astype(np.float64),
                    k=1,
                    distance_upper_bound=config.visibility_radius_m,
                )
                keep = np.isfinite(dist)
            else:
                keep[:] = False
        return cls(
            points=g["points"][keep].astype(np.float64),
            approach=g["approach"][keep].astype(np.float64),
            opening=g["opening"][keep].astype(np.float64),
            object_index=g["object_index"][keep].astype(np.int64),
            num_scene=sample.num_grasps,
        )


def observed_points(sample: SceneSample) -> np.ndarray:
    """(N_obs, 3) float64: the view's observed ground and object points (no added label points)."""
    mask = np.isin(sample.point_source, _OBSERVED_SOURCES)
    return sample.points_world[mask].astype(np.float64)


def match_labels(
    labels: LabelGrasps,
    predicted: GraspSet,
    check: GraspCheck,
    config: RahpConfig,
) -> np.ndarray:
    """The best confidence of a positive prediction that finds each label.

    Args:
        labels: L label grasps.
        predicted: P predicted grasps (world/scene frame).
        check: their checks (P,).
        config: the tolerances.

    Returns:
        (L,) the largest ``category_prob`` among the positive predictions within all the
        tolerances of each label, ``-inf`` where none is.
    """
    best = np.full(len(labels), -np.inf)
    pos = np.flatnonzero(check.positive)
    if not len(labels) or not len(pos):
        return best
    tree = cKDTree(predicted.points[pos])
    near = tree.query_ball_point(labels.points, r=config.position_tol_m)
    li = np.repeat(np.arange(len(labels)), [len(n) for n in near])
    if not len(li):
        return best
    pj = pos[np.concatenate([np.asarray(n, dtype=np.int64) for n in near])]
    cos_n = np.sum(labels.approach[li] * predicted.approach[pj], axis=1)
    cos_r = np.abs(np.sum(labels.opening[li] * predicted.opening[pj], axis=1))
    ok = (cos_n >= np.cos(np.radians(config.approach_tol_deg)) - 1e-12) & (
        cos_r >= np.cos(np.radians(config.opening_tol_deg)) - 1e-12
    )
    if config.same_object:
        ok &= check.object_index[pj] == labels.object_index[li]
    np.maximum.at(best, li[ok], predicted.category_prob[pj[ok]])
    return best
