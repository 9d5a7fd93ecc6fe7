"""PredictorConfig.rank_by: what orders the returned grasps (and which duplicate NMS keeps)."""

from __future__ import annotations

import numpy as np
import pytest

from graspnet2.inference import GraspPredictor, InferenceConfigError
from graspnet2.inference.predictor_config import PredictorConfig
from tests.unit.test_inference import StandInNet, box_scene, small_config


@pytest.mark.parametrize("rank_by", ["score", "category_prob", "product"])
def test_grasps_come_in_decreasing_order_of_the_chosen_key(rank_by) -> None:
    # the stand-in's score rises with x and its category confidence with y: the orders differ
    config = small_config(category_threshold=0.3, rank_by=rank_by)
    grasps = GraspPredictor(StandInNet(), config).predict(box_scene(0.03))
    key = {
        "score": grasps.score,
        "category_prob": grasps.category_prob,
        "product": grasps.score * grasps.category_prob,
    }[rank_by]
    assert len(grasps) > 10
    assert np.all(np.diff(key) <= 1e-12)
    others = [k for k in ("score", "category_prob") if k != rank_by]
    other = grasps.score if others[0] == "score" else grasps.category_prob
    assert not np.all(np.diff(other) <= 1e-12)  # a real reordering, not the same list


def test_nms_keeps_the_best_of_duplicates_by_the_chosen_key() -> None:
    cloud = box_scene(0.03)
    kept = {}
    for rank_by in ("score", "category_prob"):
        config = small_config(category_threshold=0.3, rank_by=rank_by, nms=True)
        kept[rank_by] = GraspPredictor(StandInNet(), config).predict(cloud)
    # the first grasp is the best of the whole cloud by each key
    assert kept["score"].score[0] == pytest.approx(kept["score"].score.max())
    assert kept["category_prob"].category_prob[0] == pytest.approx(
        kept["category_prob"].category_prob.max()
    )
    assert not np.allclose(kept["score"].points[0], kept["category_prob"].points[0])


def test_an_unknown_ranking_is_refused() -> None:
    with pytest.raises(InferenceConfigError, match="rank_by"):
        PredictorConfig(rank_by="height")


def test_a_height_weight_puts_the_top_of_the_pile_first() -> None:
    # the stand-in's best score lies on the ground at the cloud's +x edge; the box top is 3 cm up
    cloud = box_scene(0.03)
    flat = GraspPredictor(StandInNet(), small_config(category_threshold=0.3)).predict(cloud)
    assert flat.points[0, 2] == pytest.approx(0.0, abs=1e-9)
    config = small_config(category_threshold=0.3, rank_height_weight_per_m=100.0)
    top = GraspPredictor(StandInNet(), config).predict(cloud)
    assert top.points[0, 2] == pytest.approx(0.03, abs=1e-9)
    key = top.score + 100.0 * top.points[:, 2]  # the ground plane is z = 0 here
    assert np.all(np.diff(key) <= 1e-9)
