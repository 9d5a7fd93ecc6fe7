"""The settings of single-object labelling (paper IV.A) and the rules they imply: how many
supplementary depths a major grasp keeps, which rotations are candidates.
"""

from __future__ import annotations

from dataclasses import asdict, field
from typing import Literal

import numpy as np

from graspnet2.labelling.contacts import ContactConfig
from graspnet2.labelling.sweep import SweepConfig
from graspnet2.quality import GraspQualityConfig
from graspnet2.validation import checked, frozen_config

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
    num_rotations: int = checked(
        36, ge=1, le=64, note="a point's valid rotations are a uint64 bitmask in the database"
    )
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
