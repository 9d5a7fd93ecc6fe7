"""PredictorConfig.rank_by: what orders the returned grasps (and which duplicate NMS keeps)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from graspnet2.inference import GraspPredictor, InferenceConfigError
from graspnet2.inference.postprocess import PointPredictions, rank_candidates, ranking_key
from graspnet2.inference.predictor_config import PredictorConfig
from tests.unit.test_inference import StandInNet, box_scene, small_config


@pytest.mark.parametrize("rank_by", ["score", "category_prob", "product"])  # and confidence below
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


def test_the_default_ranks_by_confidence_and_the_paper_preset_by_score() -> None:
    # the clutter rounds chose it (docs/model_card.md); the paper executes the best Q_c (VI.B)
    assert PredictorConfig().rank_by == "confidence"
    assert PredictorConfig.paper().rank_by == "score"


def test_a_height_weight_puts_the_top_of_the_pile_first() -> None:
    # the stand-in's best score lies on the ground at the cloud's +x edge; the box top is 3 cm up
    cloud = box_scene(0.03)
    by_score = small_config(category_threshold=0.3, rank_by="score")
    flat = GraspPredictor(StandInNet(), by_score).predict(cloud)
    assert flat.points[0, 2] == pytest.approx(0.0, abs=1e-9)
    config = small_config(category_threshold=0.3, rank_by="score", rank_height_weight_per_m=100.0)
    top = GraspPredictor(StandInNet(), config).predict(cloud)
    assert top.points[0, 2] == pytest.approx(0.03, abs=1e-9)
    key = top.score + 100.0 * top.points[:, 2]  # the ground plane is z = 0 here
    assert np.all(np.diff(key) <= 1e-9)


class _BinStandIn(StandInNet):
    """The stand-in with a rotation-bin head: bin 0's logit falls with the scaled y, so the
    rotation confidence orders points against the category confidence (which rises with y).
    """

    def forward(self, points):
        out = super().forward(points)
        logits = torch.full((*points.shape[:2], 12), -6.0)
        logits[..., 0] = -8.0 * points[..., 1]
        return dataclasses.replace(out, rotation_bin_logits=logits)


def test_the_confidence_ranking_multiplies_category_and_rotation_confidence() -> None:
    rows = 4
    predictions = PointPredictions(
        index=np.arange(rows),
        score=np.full(rows, 0.5),
        category_prob=np.array([0.9, 0.8, 0.7, 0.6]),
        normal=np.tile([0.0, 0.0, 1.0], (rows, 1)),
        rotation=np.tile([1.0, 0.0, 0.0], (rows, 1)),
        rotation_confidence=np.array([0.1, 0.5, 1.0, 0.9]),
    )
    config = PredictorConfig(rank_by="confidence")
    key = ranking_key(predictions, config, np.zeros((rows, 3)), None)
    assert key == pytest.approx([0.09, 0.4, 0.7, 0.54])
    ranked = rank_candidates(predictions, np.arange(rows), config, np.zeros((rows, 3)))
    assert ranked.index.tolist() == [2, 3, 1, 0]


def test_the_confidence_ranking_reads_the_bin_head_and_equals_category_for_a_regressed_r():
    cloud = box_scene(0.03)
    regressed = GraspPredictor(
        StandInNet(), small_config(category_threshold=0.3, rank_by="confidence")
    )
    grasps = regressed.predict(cloud)  # no bins: a confidence of 1, the category order
    assert len(grasps) > 10 and np.all(np.diff(grasps.category_prob) <= 1e-12)
    binned = GraspPredictor(
        _BinStandIn(), small_config(category_threshold=0.3, rank_by="confidence")
    )
    reordered = binned.predict(cloud)
    assert len(reordered) == len(grasps)
    assert not np.all(np.diff(reordered.category_prob) <= 1e-12)  # the bins reordered them


def test_rotation_confidence_is_the_chosen_bins_sigmoid() -> None:
    from graspnet2.nn.heads import rotation_confidence

    out = StandInNet()(torch.zeros(1, 3, 3))
    assert torch.equal(rotation_confidence(out), torch.ones(1, 3))  # regressed r: no estimate
    logits = torch.tensor([[[0.0, 2.0, -1.0], [-3.0, -4.0, -5.0], [1.0, 1.0, 1.0]]])
    binned = dataclasses.replace(out, rotation_bin_logits=logits)
    expected = torch.sigmoid(torch.tensor([[2.0, -3.0, 1.0]]))
    assert torch.allclose(rotation_confidence(binned), expected)


def test_the_returned_set_holds_the_key_it_is_ordered_by(tmp_path) -> None:
    from graspnet2.geometry.grasp_set import GraspSet

    cloud = box_scene(0.03)
    grasps = GraspPredictor(
        _BinStandIn(), small_config(category_threshold=0.3, rank_by="confidence")
    ).predict(cloud)
    assert grasps.rank_key is not None and len(grasps.rank_key) == len(grasps) > 10
    assert np.all(np.diff(grasps.rank_key) <= 1e-12)  # best first by the key it holds
    assert np.all(grasps.rank_key <= grasps.category_prob + 1e-12)  # P_category x a confidence
    assert not np.allclose(grasps.rank_key, grasps.category_prob)  # the bins lowered some
    assert grasps[2].rank_key == grasps.rank_key[2]
    assert np.array_equal(grasps.first(3).rank_key, grasps.rank_key[:3])
    assert np.array_equal(grasps.ordering_key(), grasps.rank_key)
    for suffix in (".npz", ".json"):
        back = GraspSet.load(grasps.save(tmp_path / f"g{suffix}"))
        assert np.array_equal(back.rank_key, grasps.rank_key)
    by_score = GraspPredictor(
        _BinStandIn(), small_config(category_threshold=0.3, rank_by="score")
    ).predict(cloud)
    assert np.array_equal(by_score.rank_key, by_score.score)


def test_a_set_without_a_key_stays_without_one(tmp_path) -> None:
    from graspnet2.exceptions import GraspSetError
    from graspnet2.geometry.grasp_set import GraspSet

    made = GraspSet.create(
        points=np.zeros((2, 3)),
        approach=np.tile([0.0, 0.0, 1.0], (2, 1)),
        opening=np.tile([1.0, 0.0, 0.0], (2, 1)),
        depth=0.02,
        width=0.05,
        score=np.array([0.2, 0.7]),
    )
    assert made.rank_key is None and made[0].rank_key is None and made[:1].rank_key is None
    assert np.array_equal(made.ordering_key(), made.score)  # no key: ordered by the score
    for suffix in (".npz", ".json"):  # files without the key (as written before it) load too
        assert GraspSet.load(made.save(tmp_path / f"g{suffix}")).rank_key is None
    with pytest.raises(GraspSetError, match="rank_key"):
        dataclasses.replace(made, rank_key=np.zeros(3))  # one per grasp
