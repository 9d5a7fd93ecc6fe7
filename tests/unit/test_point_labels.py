"""Algorithm 1 step 17: labels and masks per point exactly as the paper specifies."""

from __future__ import annotations

import numpy as np

from graspnet2.geometry import GraspBatch
from graspnet2.labelling.point_labels import (
    SOURCE_GROUND,
    SOURCE_NEG,
    SOURCE_OBJECT,
    SOURCE_POS,
    SOURCE_SCENE_NEG,
    label_view,
)
from graspnet2.labelling.scene_grasps import SceneGrasps


def _grasps() -> SceneGrasps:
    n = np.array([[0, 0, 1.0], [0, 0, 1.0]])
    return SceneGrasps(
        pos_object=np.array([0, 0]),
        pos_grasps=GraspBatch.create(
            np.array([[0.0, 0.0, 0.05], [0.5, 0.5, 0.5]]), n, np.array([[1.0, 0, 0]] * 2), 0.03
        ),
        pos_width=np.array([0.03, 0.03]),
        pos_q_c=np.array([2e-4, 2e-4]),
        pos_score=np.array([0.7, 0.2]),
        pos_supplementary=np.array([False, False]),
        scene_neg_object=np.array([0]),
        scene_neg_points=np.array([[0.01, 0.0, 0.05]]),
        scene_neg_normals=np.array([[1.0, 0, 0]]),
        neg_object=np.array([0, 0]),
        neg_points=np.array([[0.0, 0.01, 0.05], [0.3, 0.3, 0.3]]),
        neg_normals=np.array([[0, 1.0, 0], [0, 1.0, 0]]),
    )


def test_labels_and_masks_follow_the_paper() -> None:
    observed = np.array(
        [[0.0, 0.0, 0.0], [0.0, 0.0005, 0.05], [0.0105, 0, 0.05], [0, 0.0102, 0.05]]
    )
    segment = np.array([-1, 0, 0, 0])
    out = label_view(observed, segment, _grasps(), radius_m=0.001)
    src = out.source
    assert list(src[:4]) == [SOURCE_GROUND, SOURCE_OBJECT, SOURCE_OBJECT, SOURCE_OBJECT]
    # ground: label 0, mask [0, 0, 1, 0]; object: label 0, mask 0
    assert np.all(out.labels[:4] == 0)
    assert list(out.masks[0]) == [0, 0, 1, 0] and np.all(out.masks[1:4] == 0)
    # only the visible grasp points are added (the far ones have no observed point within 1 mm)
    assert np.sum(src == SOURCE_POS) == 1 and np.sum(src == SOURCE_SCENE_NEG) == 1
    assert np.sum(src == SOURCE_NEG) == 1
    pos = np.flatnonzero(src == SOURCE_POS)[0]
    assert np.allclose(out.labels[pos], [0, 0, 1, 1, 0, 0, 1, 0.7])
    assert list(out.masks[pos]) == [1, 1, 1, 1]
    for s, normal in ((SOURCE_SCENE_NEG, [1, 0, 0]), (SOURCE_NEG, [0, 1, 0])):
        k = np.flatnonzero(src == s)[0]
        assert np.allclose(out.labels[k], normal + [0, 0, 0, 0, 0])
        assert list(out.masks[k]) == [1, 0, 1, 1]
    assert out.points_world.dtype == np.float32 and out.labels.shape == (len(src), 8)
    assert list(out.pos_index) == [0]


def test_empty_cloud_adds_nothing() -> None:
    out = label_view(np.zeros((0, 3)), np.zeros(0, dtype=int), _grasps())
    assert len(out.points_world) == 0 and out.masks.shape == (0, 4)


def test_each_positive_carries_its_rotation_set_into_the_cloud() -> None:
    import dataclasses

    from graspnet2.labelling.label_transfer import TransferredLabels

    grasps = dataclasses.replace(
        _grasps(), pos_rotation_mask=np.array([0b1011, 0b1], dtype=np.uint64), num_rotations=12
    )
    observed = np.array([[0.0, 0.0, 0.0], [0.0, 0.0005, 0.05], [0.02, 0.0, 0.05]])
    transferred = TransferredLabels(
        index=np.array([2]),
        approach=np.array([[0, 0, 1.0]]),
        opening=np.array([[1.0, 0, 0]]),
        score=np.array([0.5]),
        rotation_mask=np.array([0b101], dtype=np.uint64),
    )
    out = label_view(observed, np.array([-1, 0, 0]), grasps, 0.001, transferred)
    pos = np.flatnonzero(out.source == SOURCE_POS)
    assert out.rotation_mask.dtype == np.uint64 and len(out.rotation_mask) == len(out.source)
    assert list(out.rotation_mask[pos]) == [0b1011]  # the visible positive's set
    assert out.rotation_mask[2] == 0b101  # the transferred point's
    rotation_supervised = out.masks[:, 1] > 0.5
    assert np.all(out.rotation_mask[~rotation_supervised] == 0)
