"""Closing and scoring the planner's candidate grasps, and choosing each point's major grasp.

Two ways give the same database:

* ``search="all"``: every candidate gets both hulls (soft-finger Q_fc and the hard-contact
  epsilon), as the paper describes; the reference.
* ``search="staged"`` (default where ``quality.stages_quality`` holds): the label score is
  a function of the hard-contact epsilon alone, gated by Q_fc > 0, so the 6-D soft-finger
  hull is computed only for the candidates that can still win their point (the best score
  first, the next only if that one has no force closure) and for supplementary grasps whose
  score is not 0. Measured on a strawberry (600 points x 36 rotations): 8.8k of 15.8k
  hulls of the rotation stage are no longer built (docs/data.md, bench/single_object.py).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
import trimesh

from graspnet2.geometry.grasp import GraspBatch
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.labelling.contacts import ContactConfig, JawContacts, close_jaws
from graspnet2.quality import (
    GraspQuality,
    GraspQualityConfig,
    closure_scores,
    score_grasps,
    score_grasps_lazily,
    soft_q_fc,
    stages_quality,
)

QualitySearch = Literal["staged", "all"]


@dataclass
class PlanningTimings:
    """Seconds spent per phase of one object's planning, and how much work each did."""

    sampling: float = 0.0
    sweep: float = 0.0
    contacts: float = 0.0
    quality: float = 0.0
    total: float = 0.0
    num_candidates: int = 0
    # grasps scored (closed with a valid contact pair); the staged search builds fewer hulls
    num_quality_evaluations: int = 0
    num_soft_hulls: int = 0


@dataclass(frozen=True)
class Scoring:
    """What closes and scores grasps on one object."""

    mesh: trimesh.Trimesh
    gripper: GripperSpec
    contacts_config: ContactConfig
    quality: GraspQualityConfig
    center: np.ndarray
    torque_scale: float
    q_ref: float | None
    search: QualitySearch

    @property
    def staged(self) -> bool:
        """Whether to run the staged search: asked for, and equivalent to full scoring here."""
        return self.search == "staged" and stages_quality(self.quality)

    def close(self, grasps: GraspBatch, timings: PlanningTimings) -> JawContacts:
        """The jaws of ``grasps`` closed on the mesh; the time goes to ``timings.contacts``."""
        t0 = time.perf_counter()
        contacts = close_jaws(self.mesh, grasps, self.gripper, self.contacts_config)
        timings.contacts += time.perf_counter() - t0
        return contacts

    def soft(self, contacts: JawContacts, rows: np.ndarray, timings: PlanningTimings) -> np.ndarray:
        """Q_fc of the grasps ``rows`` (indices into ``contacts``)."""
        t0 = time.perf_counter()
        q = soft_q_fc(
            contacts.points[rows],
            contacts.normals[rows],
            self.center,
            self.torque_scale,
            self.quality,
        )
        timings.quality += time.perf_counter() - t0
        timings.num_soft_hulls += len(rows)
        return q


def _empty_result(contacts: JawContacts) -> dict[str, np.ndarray]:
    K = len(contacts.valid)
    return {
        "valid": contacts.valid,
        "width": contacts.width,
        "q_fc": np.zeros(K),
        "q_c": np.zeros(K),
        "score": np.zeros(K),
    }


def _score_closed(
    scoring: Scoring,
    grasps: GraspBatch,
    timings: PlanningTimings,
    scorer: Callable[..., GraspQuality],
) -> dict[str, np.ndarray]:
    """Close ``grasps`` and score those with a valid contact pair with ``scorer``."""
    contacts = scoring.close(grasps, timings)
    result = _empty_result(contacts)
    ok = np.flatnonzero(contacts.valid)
    t0 = time.perf_counter()
    if len(ok):
        quality = scorer(
            contacts.points[ok],
            contacts.normals[ok],
            scoring.center,
            scoring.torque_scale,
            scoring.quality,
            scoring.q_ref,
        )
        result["q_fc"][ok] = quality.q_fc
        result["q_c"][ok] = quality.q_c
        result["score"][ok] = quality.score
        timings.num_soft_hulls += int(np.isfinite(quality.q_fc).sum())
    timings.quality += time.perf_counter() - t0
    timings.num_quality_evaluations += len(ok)
    return result


def score_all(
    scoring: Scoring, grasps: GraspBatch, timings: PlanningTimings
) -> dict[str, np.ndarray]:
    """Close every grasp and score it with ``score_grasps`` (both hulls everywhere)."""
    return _score_closed(scoring, grasps, timings, score_grasps)


def _closure_scores(
    scoring: Scoring, contacts: JawContacts, timings: PlanningTimings
) -> tuple[np.ndarray, np.ndarray]:
    """Conditional scores (0 where no contacts or no hard force closure) of every grasp."""
    K = len(contacts.valid)
    hard, cond = np.zeros(K), np.zeros(K)
    ok = np.flatnonzero(contacts.valid)
    t0 = time.perf_counter()
    if len(ok):
        hard[ok], cond[ok] = closure_scores(
            contacts.points[ok],
            contacts.normals[ok],
            scoring.center,
            scoring.torque_scale,
            scoring.quality,
            scoring.q_ref,
        )
    timings.quality += time.perf_counter() - t0
    timings.num_quality_evaluations += len(ok)
    return hard, cond


def score_supplementary(
    scoring: Scoring, grasps: GraspBatch, timings: PlanningTimings
) -> dict[str, np.ndarray]:
    """Close and score fall-back grasps: exact where Q_c > 0 (the ones a database keeps).

    Staged, Q_fc is built only where the hard contacts close (``score_grasps_lazily``;
    elsewhere Q_c = score = 0 and ``q_fc`` is NaN: not computed, and never stored).
    """
    scorer = score_grasps_lazily if scoring.staged else score_grasps
    return _score_closed(scoring, grasps, timings, scorer)


def score_rotations(
    scoring: Scoring,
    candidates: GraspBatch,
    point_index: np.ndarray,
    num_points: int,
    timings: PlanningTimings,
) -> dict[str, np.ndarray]:
    """Close and score every valid rotation, exactly enough to pick each point's major.

    The major of a point is its best-scored rotation (ties: larger Q_c, then the lower
    rotation index). Staged, only the rotations tied at a point's best conditional score get
    a Q_fc; those without force closure drop to score 0 and the next best are tried, until
    one closes or none is left. Other rotations keep their conditional score, an upper bound
    strictly below the winner's, so the caller's ranking is the full search's.

    Returns:
        The per-candidate arrays of ``score_all``, exact at every point's winner; elsewhere a
        rotation that could not win keeps its conditional score (an upper bound) with q_c 0,
        and ``q_fc`` is NaN where it was not needed. Read only the majors' rows.
    """
    if not scoring.staged:
        return score_all(scoring, candidates, timings)
    contacts = scoring.close(candidates, timings)
    result = _empty_result(contacts)
    hard, cond = _closure_scores(scoring, contacts, timings)
    q_fc = np.full(len(cond), np.nan)
    q_fc[~contacts.valid] = 0.0
    alive = hard > 0  # may still be in force closure with this score
    resolved = np.zeros(num_points, dtype=bool)
    while True:
        top = np.full(num_points, -np.inf)
        np.maximum.at(top, point_index[alive], cond[alive])
        group = alive & (cond == top[point_index]) & ~resolved[point_index]
        rows = np.flatnonzero(group)
        if not len(rows):
            break
        q_fc[rows] = scoring.soft(contacts, rows, timings)
        closed = rows[q_fc[rows] > 0]
        resolved[point_index[closed]] = True
        alive[rows[q_fc[rows] <= 0]] = False
    evaluated = np.isfinite(q_fc)
    closed_all = evaluated & (q_fc > 0) & (hard > 0)
    # unevaluated rotations of a resolved point: their conditional score, below the winner's
    pending = alive & ~evaluated & resolved[point_index]
    result["score"] = np.where(closed_all, cond, np.where(pending, cond, 0.0))
    result["q_c"] = np.where(closed_all, q_fc, 0.0)
    result["q_fc"] = q_fc
    return result


def fill_soft(
    scoring: Scoring, grasps: GraspBatch, q_fc: np.ndarray, timings: PlanningTimings
) -> np.ndarray:
    """``q_fc`` with its NaNs (not computed) replaced by the Q_fc of those ``grasps``."""
    missing = np.flatnonzero(np.isnan(q_fc))
    if not len(missing):
        return q_fc
    contacts = scoring.close(grasps[missing], timings)
    out = q_fc.copy()
    out[missing] = 0.0
    ok = np.flatnonzero(contacts.valid)
    out[missing[ok]] = scoring.soft(contacts, ok, timings)
    return out
