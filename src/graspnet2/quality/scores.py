"""Grasp-quality scores: Q_fc, Q_b (eq. 1), Q_c (eq. 2) and the normalised training score."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspnet2.quality.errors import GraspQualityError
from graspnet2.quality.ferrari_canny import ferrari_canny, ferrari_canny_no_torsion
from graspnet2.validation import checked, frozen_config

SCORE_MODES = ("raw", "no_torsion")


# values are stored as given (not coerced): they are part of the label oracle's database key
# (eval.oracle.config_key)
@frozen_config(GraspQualityError)
class GraspQualityConfig:
    """How grasps are scored.

    Attributes:
        mu: Coulomb friction coefficient (paper: 0.2).
        num_cone_edges: edges of each polyhedral friction cone.
        soft_finger_radius: soft-contact radius in metres for Q_fc (0: hard contacts, which
            makes every two-contact Q_fc 0).
        score_mode: what ranks force-closure grasps: "raw" uses Q_fc itself, "no_torsion"
            the hard-contact epsilon without the jaw-axis torsion
            (``ferrari_canny_no_torsion``).
        normalize: divide the score by the object's ``reference_quality`` and clip to [0, 1].
        require_antipodal: Q_b (eq. 1) also requires force closure of the hard contacts
            (``ferrari_canny_no_torsion`` > 0; for two contacts Nguyen's test: the contact
            line inside both friction cones). Dex-Net's soft-finger torsion wrenches are free
            torques, not tied to the squeezing force, so without this some grasps whose
            contact line leaves a friction cone get a tiny positive Q_fc (measured: 8 of 13
            soft closures on an ellipsoid, median Q 3.9e-6 against 4.5e-4 for a good pinch);
            those slip on a real gripper and must not be labelled graspable.
    """

    mu: float = checked(0.2, gt=0)
    num_cone_edges: int = checked(8, ge=3)
    soft_finger_radius: float = checked(0.005, ge=0, unit="m")
    score_mode: str = checked("no_torsion", choices=SCORE_MODES)
    normalize: bool = True
    require_antipodal: bool = True


@dataclass(frozen=True)
class GraspQuality:
    """Quality of K grasps; every field is a (K,) float array.

    Attributes:
        q_fc: Ferrari-Canny epsilon with soft fingers (paper eq. 3), >= 0; NaN from
            ``score_grasps_lazily`` where it was not needed (q_c and score are 0 there).
        q_b: 1.0 where q_fc > 0 (force closure, eq. 1) and, with ``require_antipodal``,
            the hard contacts are in force closure too; else 0.0.
        q_c: q_b * q_fc (eq. 2).
        score: the training label, q_b * (score_mode's value), divided by q_ref and clipped to
            [0, 1] when the config normalises.
    """

    q_fc: np.ndarray
    q_b: np.ndarray
    q_c: np.ndarray
    score: np.ndarray


def _mode_value(
    points: np.ndarray,
    normals: np.ndarray,
    center: np.ndarray,
    torque_scale: float,
    config: GraspQualityConfig,
) -> np.ndarray:
    if config.score_mode == "raw":
        return soft_q_fc(points, normals, center, torque_scale, config)
    return ferrari_canny_no_torsion(
        points, normals, center, config.mu, config.num_cone_edges, torque_scale
    )


def pinch_contacts(
    center: np.ndarray, width: float, axis: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The ideal antipodal pinch: contacts at center +- width/2 axis, normals +-axis.

    Args:
        center: (3,) centre of mass, metres.
        width: contact separation, metres.
        axis: (3,) closing direction (any length).

    Returns:
        points (1, 2, 3) and outward normals (1, 2, 3).
    """
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    center = np.asarray(center, dtype=np.float64)
    points = np.stack([center + 0.5 * width * axis, center - 0.5 * width * axis])[None]
    normals = np.stack([axis, -axis])[None]
    return points, normals


def reference_quality(
    center: np.ndarray, torque_scale: float, width: float, config: GraspQualityConfig
) -> float:
    """Score-mode value of the ideal pinch through the centre of mass, for normalising labels.

    Two contacts at ``center +- width/2 * axis`` with exactly opposed normals; the value does
    not depend on the axis (the cone phases are chosen covariantly, see
    ``wrenches.tangent_frames``).

    Args:
        center: (3,) centre of mass, metres.
        torque_scale: 1/metres, the same value the object's grasps are scored with.
        width: contact separation in metres (e.g. a typical grasp width on the object).
        config: the scoring configuration.

    Returns:
        The reference value (> 0 for any valid input).

    Raises:
        GraspQualityError: for a non-positive or non-finite width.
    """
    if not np.isfinite(width) or width <= 0:
        raise GraspQualityError(f"width must be > 0 metres, got {width}")
    points, normals = pinch_contacts(center, width, np.array([1.0, 0.0, 0.0]))
    return float(_mode_value(points, normals, np.asarray(center), torque_scale, config)[0])


def score_grasps(
    points: np.ndarray,
    normals: np.ndarray,
    center: np.ndarray,
    torque_scale: float,
    config: GraspQualityConfig,
    q_ref: float | None = None,
) -> GraspQuality:
    """Score K grasps of one object.

    Args:
        points: (K, C, 3) contact points, metres.
        normals: (K, C, 3) outward unit surface normals.
        center: (3,) centre of mass, metres.
        torque_scale: 1/metres; label generation passes 1 / (largest distance from the centre of
            mass to a mesh vertex).
        config: scoring configuration.
        q_ref: the object's ``reference_quality``; required when ``config.normalize``,
            ignored otherwise.

    Returns:
        GraspQuality with (K,) arrays. The score-mode value is computed only where q_b = 1.

    Raises:
        GraspQualityError: on malformed inputs, or a missing / non-positive q_ref when
            normalising.
    """
    if config.normalize and (q_ref is None or not np.isfinite(q_ref) or q_ref <= 0):
        raise GraspQualityError(
            f"config.normalize needs q_ref > 0 (see reference_quality), got {q_ref}"
        )
    q_fc = soft_q_fc(points, normals, center, torque_scale, config)
    q_b = (q_fc > 0).astype(np.float64)
    needs_hard = config.score_mode == "no_torsion" or config.require_antipodal
    hard = np.zeros_like(q_fc)
    closed = np.flatnonzero(q_b)
    if needs_hard and closed.size:
        hard[closed] = ferrari_canny_no_torsion(
            np.asarray(points)[closed],
            np.asarray(normals)[closed],
            center,
            config.mu,
            config.num_cone_edges,
            torque_scale,
        )
    if config.require_antipodal:
        q_b = q_b * (hard > 0)
    q_c = q_b * q_fc
    value = q_c if config.score_mode == "raw" else hard
    score = q_b * value
    if config.normalize:
        score = np.clip(score / q_ref, 0.0, 1.0)
    return GraspQuality(q_fc=q_fc, q_b=q_b, q_c=q_c, score=score)


def stages_quality(config: GraspQualityConfig) -> bool:
    """Whether ``closure_scores`` + ``soft_q_fc`` can replace ``score_grasps`` for ``config``.

    With ``score_mode="no_torsion"`` and ``require_antipodal`` the score is a function of the
    hard-contact epsilon alone, gated by the soft-finger Q_fc > 0: the expensive 6-D hull is
    then needed only where a grasp can still win (planning's major selection).
    """
    return config.score_mode == "no_torsion" and config.require_antipodal


def closure_scores(
    points: np.ndarray,
    normals: np.ndarray,
    center: np.ndarray,
    torque_scale: float,
    config: GraspQualityConfig,
    q_ref: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The hard-contact epsilon of K grasps and the score each gets IF its Q_fc > 0.

    For a config where ``stages_quality`` holds, ``score_grasps`` gives ``score = s`` where
    ``q_fc > 0`` and 0 elsewhere, and ``q_b = (hard > 0) & (q_fc > 0)``: a grasp with
    ``hard == 0`` has ``q_b = q_c = score = 0`` whatever its Q_fc. Same arguments as
    ``score_grasps``.

    Returns:
        hard (K,) ``ferrari_canny_no_torsion`` values and s (K,) conditional scores.

    Raises:
        GraspQualityError: for a config ``stages_quality`` rejects, or a bad q_ref.
    """
    if not stages_quality(config):
        raise GraspQualityError(
            "closure_scores needs score_mode='no_torsion' and require_antipodal=True"
        )
    if config.normalize and (q_ref is None or not np.isfinite(q_ref) or q_ref <= 0):
        raise GraspQualityError(
            f"config.normalize needs q_ref > 0 (see reference_quality), got {q_ref}"
        )
    hard = ferrari_canny_no_torsion(
        points, normals, center, config.mu, config.num_cone_edges, torque_scale
    )
    # the same arithmetic as score_grasps (q_b * value, then / q_ref and clip), so the values
    # are bit-identical
    score = (hard > 0).astype(np.float64) * hard
    if config.normalize:
        score = np.clip(score / q_ref, 0.0, 1.0)
    return hard, score


def soft_q_fc(
    points: np.ndarray,
    normals: np.ndarray,
    center: np.ndarray,
    torque_scale: float,
    config: GraspQualityConfig,
) -> np.ndarray:
    """Q_fc (soft fingers, paper eq. 3) of K grasps with ``config``'s friction model."""
    return ferrari_canny(
        points,
        normals,
        center,
        config.mu,
        config.num_cone_edges,
        torque_scale,
        config.soft_finger_radius,
    )


def force_closure(
    points: np.ndarray,
    normals: np.ndarray,
    center: np.ndarray,
    torque_scale: float,
    config: GraspQualityConfig,
) -> np.ndarray:
    """(K,) bool: ``score_grasps(...).q_b > 0`` exactly, with only the hulls the verdict needs.

    For callers that keep or drop a grasp but never read its score (label transfer's rotation
    sets, which check every other valid rotation of a positive: 70 % of a scene's labelling
    time went to those hulls, half of it to hard-contact hulls whose value only the score
    reads). Without ``require_antipodal`` the verdict is Q_fc > 0 alone; with it the
    hard-contact test (Nguyen's prefilter, then its hull) goes first and Q_fc is built only
    where it holds. Every hull is a per-grasp computation, so the values are the ones
    ``score_grasps`` computes on the full batch.
    """
    if not config.require_antipodal:
        return soft_q_fc(points, normals, center, torque_scale, config) > 0
    closed = (
        ferrari_canny_no_torsion(
            points, normals, center, config.mu, config.num_cone_edges, torque_scale
        )
        > 0
    )
    rows = np.flatnonzero(closed)
    if len(rows):
        closed[rows] = (
            soft_q_fc(
                np.asarray(points)[rows], np.asarray(normals)[rows], center, torque_scale, config
            )
            > 0
        )
    return closed


def score_grasps_lazily(
    points: np.ndarray,
    normals: np.ndarray,
    center: np.ndarray,
    torque_scale: float,
    config: GraspQualityConfig,
    q_ref: float | None = None,
) -> GraspQuality:
    """``score_grasps``, with the soft-finger hull built only where the hard contacts close.

    Where ``stages_quality(config)`` holds, q_b, q_c and score equal ``score_grasps``' exactly
    and ``q_fc`` is NaN where the hard contacts are not in force closure (there q_c and the
    score are 0 whatever Q_fc is); otherwise it is ``score_grasps``. For callers that need the
    labels, not Q_fc everywhere (label transfer, the analytic grasp check, fall-backs).
    """
    if not stages_quality(config):
        return score_grasps(points, normals, center, torque_scale, config, q_ref)
    hard, cond = closure_scores(points, normals, center, torque_scale, config, q_ref)
    rows = np.flatnonzero(hard > 0)
    q_fc = np.full(len(hard), np.nan)
    if len(rows):
        q_fc[rows] = soft_q_fc(
            np.asarray(points)[rows], np.asarray(normals)[rows], center, torque_scale, config
        )
    closed = np.zeros(len(hard), dtype=bool)
    closed[rows] = q_fc[rows] > 0
    return GraspQuality(
        q_fc=q_fc,
        q_b=closed.astype(np.float64),
        q_c=np.where(closed, q_fc, 0.0),
        score=np.where(closed, cond, 0.0),
    )
