"""The checkpoint-choosing grasp metric (precision of each cloud's 5 most confident labelled
points) and the throughput monitor's batch count."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from graspnet2.data.rotation_bins import bin_masks
from graspnet2.data.schema import LABEL_CATEGORY, MASK_CATEGORY, MASK_ROTATION
from graspnet2.geometry.tangent import tangent_frames
from graspnet2.lit.metrics import GraspMetrics, top_k_precision


class _Output:
    def __init__(self, prob: torch.Tensor, normal: torch.Tensor, rotation: torch.Tensor) -> None:
        logit = torch.logit(prob.clamp(1e-4, 1 - 1e-4))
        self.category_logits = torch.stack([torch.zeros_like(logit), logit], dim=-1)
        self.score = torch.zeros_like(prob)
        self.normal = normal
        self.rotation_projected = rotation


def _cloud(n: int = 20):
    """Labels with the normal +z and every opening along the first tangent axis."""
    normals = np.tile([0.0, 0.0, 1.0], (n, 1))
    e1, e2 = tangent_frames(normals)
    labels = torch.zeros(1, n, 8)
    labels[0, :, 0:3] = torch.from_numpy(normals).float()
    labels[0, :, 3:6] = torch.from_numpy(e1).float()
    masks = torch.zeros(1, n, 4)
    masks[0, :12, MASK_CATEGORY] = 1  # 12 judged points; 12-19 carry no category label
    labels[0, :4, LABEL_CATEGORY] = 1  # points 0-3 are labelled grasps
    masks[0, :4, MASK_ROTATION] = 1
    sets = np.where(np.arange(n) < 4, np.uint64(1), np.uint64(0)).astype(np.uint64)
    bins = torch.from_numpy(bin_masks(normals, e1, sets, np.arange(n) < 4, 36, 12))[None]
    return labels, masks, bins, torch.from_numpy(e1).float(), torch.from_numpy(e2).float()


def test_top5_counts_positive_points_with_the_labels_approach_and_a_valid_rotation():
    labels, masks, bins, e1, e2 = _cloud()
    prob = torch.full((1, 20), 0.1)
    prob[0, 19] = 0.99  # most confident, but not judged by the labels: not ranked
    prob[0, [0, 1, 2, 3, 5]] = torch.tensor([0.9, 0.8, 0.7, 0.6, 0.95])  # 5: a negative
    normal = labels[..., 0:3].clone()
    normal[0, 3] = torch.tensor([1.0, 0.0, 0.0])  # point 3 approaches 90 degrees off
    rotation = e1[None].clone()
    out = _Output(prob, normal, rotation)
    precision, counted = top_k_precision(prob, out, labels, masks, bins, 12)
    assert bool(counted[0]) and float(precision[0]) == pytest.approx(3 / 5)
    rotation[0, 2] = e2[2]  # 90 degrees about n: outside point 2's only valid bin
    precision, _ = top_k_precision(prob, out, labels, masks, bins, 12)
    assert float(precision[0]) == pytest.approx(2 / 5)
    # without bin targets the rotation is judged by its angle to the label's (r ~ -r)
    rotation[0, 2] = -e1[2]
    precision, _ = top_k_precision(prob, out, labels, masks)
    assert float(precision[0]) == pytest.approx(3 / 5)


def test_clouds_without_labelled_points_do_not_count():
    labels, masks, bins, e1, _ = _cloud()
    masks[..., MASK_CATEGORY] = 0
    prob = torch.rand(1, 20, generator=torch.Generator().manual_seed(0))
    out = _Output(prob, labels[..., 0:3], e1[None])
    _, counted = top_k_precision(prob, out, labels, masks, bins, 12)
    assert not bool(counted[0])
    metrics = GraspMetrics()
    metrics.update(out, labels, masks, bins, 12)
    assert torch.isnan(metrics.compute()["top5_precision"])


def test_the_throughput_monitor_counts_samples_of_every_batch_kind():
    from types import SimpleNamespace

    from graspnet2.lit.callbacks import SampleThroughput, batch_size_of

    assert batch_size_of(SimpleNamespace(batch_size=4)) == 4  # SceneBatch
    assert batch_size_of({"label": torch.zeros(7), "crop": torch.zeros(7, 2)}) == 7  # baselines
    assert batch_size_of(torch.zeros(3, 5)) == 3
    assert SampleThroughput().batch_size_fn is batch_size_of


def test_the_planner_rankings_are_logged_beside_the_checkpoint_metric():
    labels, masks, bins, e1, _ = _cloud()  # judged points 0-11, of them 0-3 right grasps
    prob = torch.full((1, 20), 0.1)
    prob[0, [0, 1, 2, 3, 4, 5]] = torch.tensor([0.9, 0.8, 0.7, 0.6, 0.5, 0.95])
    out = _Output(prob, labels[..., 0:3].clone(), e1[None].clone())
    out.score = torch.linspace(0.0, 1.0, 20)[None]  # by score: judged points 11-7, negatives
    logits = torch.full((1, 20, 12), -10.0)
    logits[0, :, 0] = 6.0
    logits[0, [0, 5], 0] = -6.0  # the bins doubt points 0 and 5
    out.rotation_bin_logits = logits
    metrics = GraspMetrics()
    metrics.update(out, labels, masks, bins, 12)
    result = metrics.compute()
    assert float(result["top5_precision"]) == pytest.approx(4 / 5)  # 5, 0-3
    assert float(result["top5_precision_by_score"]) == pytest.approx(0.0)  # 11-7
    # P x confidence: 1, 2, 3, 4 and a negative at 0.1 x ~1 ahead of 0 and 5 (~0.002)
    assert float(result["top5_precision_by_confidence"]) == pytest.approx(3 / 5)
