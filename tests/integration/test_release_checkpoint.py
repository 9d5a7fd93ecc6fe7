"""The shipped checkpoint loads safely with the current code and predicts on the example cloud."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from graspnet2.inference import GraspPredictor


def test_shipped_checkpoint_predicts(repo_root) -> None:
    ckpt = repo_root / "models" / "graspnet2_cpu.ckpt"
    if not ckpt.is_file():
        pytest.skip("no shipped checkpoint")
    torch.load(ckpt, weights_only=True)  # plain values only: safe to load
    predictor = GraspPredictor.from_checkpoint(ckpt)
    points = np.load(repo_root / "examples" / "ycb_scene_cloud.npy")
    grasps = predictor.predict(points)
    assert len(grasps) > 0 and predictor.config.rank_by == "confidence"
    # ranked by the score the grasp set carries, they come best first
    by_score = GraspPredictor.from_checkpoint(ckpt, rank_by="score").predict(points)
    assert len(by_score) > 0 and np.all(np.diff(by_score.score) <= 0)
    assert np.allclose(np.sum(grasps.approach * grasps.opening, axis=1), 0, atol=1e-6)
    assert np.all(grasps.depth <= 0.04 + 1e-9)  # eq. 4: d <= d_max
