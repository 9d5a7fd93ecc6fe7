"""Label-preserving turns of a training view: quarter turns about the vertical axis, a mirror.

A view is cropped to the square tote footprint centred on the scene origin (ground z = 0), so a
quarter turn about the vertical axis through the origin, or a mirror across the plane x = 0,
maps the crop onto itself and the scene onto another physically valid scene: 8 views for each
stored one. The labels turn with the points: n and r are vectors (a mirror too maps a grasp of
the symmetric parallel-jaw gripper onto a grasp of the mirrored scene, of the same quality).
A rotation set (bit j: r turned by j pi / N_r about n, ``data/schema.py``) is unchanged by a
turn, which commutes with the turn about n; a mirror reverses the sense of turning about n, so
bit j becomes bit (N_r - j) mod N_r (r and -r are one grasp).

The release training's curve (docs/model_card.md) fits the 8,530 training views ever better
while the validation metrics stay flat: these turns are the cheapest new views of them.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from graspnet2.data.schema import LABEL_NORMAL, LABEL_ROTATION, SceneSample


def turn_matrix(quarter_turns: int, mirror: bool) -> np.ndarray:
    """(3, 3) the turn by ``quarter_turns`` x 90 deg about z, then (if ``mirror``) x -> -x."""
    c, s = [(1, 0), (0, 1), (-1, 0), (0, -1)][int(quarter_turns) % 4]
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=np.float64)
    return np.diag([-1.0, 1.0, 1.0]) @ R if mirror else R


def mirrored_sets(rotation_mask: np.ndarray, num_rotations: int) -> np.ndarray:
    """(N,) uint64 rotation sets of the mirrored view: bit j -> bit (N_r - j) mod N_r."""
    mask = np.asarray(rotation_mask, dtype=np.uint64)
    out = np.zeros_like(mask)
    one = np.uint64(1)
    for j in range(num_rotations):
        bit = (mask >> np.uint64(j)) & one
        out |= bit << np.uint64((num_rotations - j) % num_rotations)
    return out


def turn_sample(sample: SceneSample, quarter_turns: int, mirror: bool) -> SceneSample:
    """``sample`` turned about the scene's vertical axis (and mirrored): points and labels.

    Args:
        sample: a stored view in the scene frame (the tote centred on the origin).
        quarter_turns: turns of 90 deg about z (any integer).
        mirror: also mirror across x = 0.

    Returns:
        A new sample (the arrays that do not change are shared): its points, labels,
        rotation sets and grasp records turned; ``meta`` (object and camera poses) still
        describes the stored view, so the turned sample is for training, not for storing.
    """
    if int(quarter_turns) % 4 == 0 and not mirror:
        return sample
    R = turn_matrix(quarter_turns, mirror).astype(np.float32)
    labels = sample.labels.copy()
    labels[:, LABEL_NORMAL] = sample.labels[:, LABEL_NORMAL] @ R.T
    labels[:, LABEL_ROTATION] = sample.labels[:, LABEL_ROTATION] @ R.T
    sets = sample.rotation_mask
    if mirror and sets is not None:
        sets = mirrored_sets(sets, int(sample.meta.get("num_rotations", 1)))
    points = (sample.points_world @ R.T.astype(sample.points_world.dtype)).astype(
        sample.points_world.dtype
    )
    grasps = dict(sample.grasps)
    for key in ("points", "approach", "opening"):
        grasps[key] = (sample.grasps[key] @ R.T).astype(sample.grasps[key].dtype)
    return dataclasses.replace(
        sample, points_world=points, labels=labels, rotation_mask=sets, grasps=grasps
    )
