"""Surfaces cut by a cloud's crop, continued past its edges for the geometric tests.

A cloud cropped to a box (a tote's footprint, a workspace) shows nothing beyond the box's
edges, though the objects cut by them go on. Eq. 4 reads an empty finger footprint as free
space, so a finger sent past the edge descends into the unseen part of the object it was
placed beside: measured in clutter removal (release training at 162,000 samples, novel
objects, 20 rounds), 10 of the 14 misses whose approach a finger stopped short had that finger
beyond the tote crop. :func:`extend_crop_edges` copies the points lying on a straight xy edge
of the cloud outward, every ``step_m`` up to ``reach_m``: the surfaces at the edge (the ground
and the objects it cuts) continue past it as they were at the edge, so eq. 4, the collision
test and the width meet them. Only axis-aligned edges of the scene frame are found (a box crop
of the scene frame; a depth image's frustum border is not one), and an edge counts only where
at least ``min_edge_points`` points lie on it (a cloud's ragged natural border has few),
counted among the points given (the predictor's geometry subset, ``geometry_max_points``, so a
thinly covered edge of a huge cloud may not count). The corners beyond two edges at once are
not filled: a finger there sees only the copies of either edge.
"""

from __future__ import annotations

import numpy as np

from graspnet2.inference.errors import InferenceConfigError
from graspnet2.validation import checked, frozen_config


@frozen_config(InferenceConfigError, prefix="CropEdgeConfig.", types=True)
class CropEdgeConfig:
    """How a cropped cloud's edges are continued (metres).

    Attributes:
        enabled: continue the surfaces at the crop edges (False: the cloud as given).
        band_m: points within this of an edge of the cloud's xy bounds lie on that edge.
        reach_m: the copies go this far past the edge: the open gripper's half outer width
            (38 mm for the 60 mm gripper) with some margin.
        step_m: spacing of the copies, about the cloud's point spacing.
        min_edge_points: an edge with fewer points on it is no crop.
        fallback_uncropped: when the continued surfaces leave no grasp at all (above the
            threshold or below it), plan again on the cloud as given: a grasp that may send
            a finger past the crop beats an empty answer, which ends a clutter round's
            attempt with nothing tried.
    """

    enabled: bool = False
    band_m: float = checked(0.003, gt=0, unit="m")
    reach_m: float = checked(0.05, gt=0, unit="m")
    step_m: float = checked(0.003, gt=0, unit="m")
    min_edge_points: int = checked(50, ge=1)
    fallback_uncropped: bool = True


def extend_crop_edges(
    points: np.ndarray, lo_xy: np.ndarray, hi_xy: np.ndarray, config: CropEdgeConfig
) -> np.ndarray:
    """``points`` and, for each crop edge, copies of the points on it shifted outward.

    Args:
        points: (N, 3) scene-frame points, metres (e.g. the geometry subset of a cloud).
        lo_xy: (2,) the whole cloud's lower xy bounds: its crop edges (a subset's own
            bounds may fall short of them).
        hi_xy: (2,) its upper xy bounds.
        config: band, reach, spacing and the edge test.

    Returns:
        (N + M, 3): the points first, then the M copies.
    """
    shifts = config.step_m * np.arange(1, int(np.ceil(config.reach_m / config.step_m)) + 1)
    parts = [points]
    for axis in (0, 1):
        for sign, bound in ((-1.0, float(lo_xy[axis])), (1.0, float(hi_xy[axis]))):
            edge = points[np.abs(points[:, axis] - bound) <= config.band_m]
            if len(edge) < config.min_edge_points:
                continue
            copies = np.repeat(edge[None], len(shifts), axis=0)
            copies[..., axis] += sign * shifts[:, None]
            parts.append(copies.reshape(-1, 3))
    return np.concatenate(parts, axis=0)
