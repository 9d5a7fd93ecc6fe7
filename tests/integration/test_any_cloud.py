"""Grasps from any cloud (docs/inference.md, "The workspace"): the shipped model on clouds wider
than its 0.2 m training window, off-centre piles, the camera frame and five real captures.

Each wide cloud is the example YCB pile (``examples/ycb_scene_cloud.npy``, cropped to the
0.2 m tote) with more ground around it at the example's own spacing; its answer is compared
with the answer for the cropped cloud: at least half as many grasps, the best ones where the
cropped answer has grasps (on the same objects).

A cloud whose points are the pile's own (more ground around it) gives the network the same
subset (``stable_resample_indices``) and so the same answer. A moved or re-rendered pile is a
new draw of the subset, and the network's answer varies from draw to draw (the release model's
best grasps by up to 60 mm, by which of its many good grasps rank first): there the reference
is every grasp the cropped pile gets under ``SEEDS`` draws (``PredictorConfig.seed``).
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from graspnet2.geometry.camera import CameraIntrinsics, look_at, project, transform_points
from graspnet2.geometry.grasp_set import GraspSet
from graspnet2.inference import GraspPredictor
from graspnet2.inference.io import load_depth, load_intrinsics

REPO = Path(__file__).resolve().parents[2]
CAPTURES = REPO / "examples" / "real_captures"
SHARED_CAPTURES = REPO.parent / "shared" / "real_captures"
CAPTURE_NAMES = ("blue_mug", "cheezit", "green_bowl", "mustard", "red_mug")
#: The example's ground spacing, metres (its median nearest-neighbour distance).
SPACING_M = 0.0012
#: The best wide-cloud grasps lie this close to a grasp of the cropped answer (the objects of
#: the pile are 50-200 mm; NMS keeps grasps 10 mm apart).
SAME_PLACE_M = 0.02
#: ... and on the same objects (50-200 mm), for a view from elsewhere: a tilted camera does not
#: see what the pile's own view sees, so grasps that a hidden neighbour blocked become free.
SAME_OBJECT_M = 0.05
#: The draws of the network's subset whose grasps make the reference of a moved pile.
SEEDS = tuple(range(8))


@pytest.fixture(scope="module")
def predictor() -> GraspPredictor:
    # GRASPNET2_CHECKPOINT checks a candidate model (a training run's last.ckpt) before it ships
    ckpt = Path(os.environ.get("GRASPNET2_CHECKPOINT") or REPO / "models" / "graspnet2_cpu.ckpt")
    if not ckpt.is_file():
        pytest.skip(f"no checkpoint at {ckpt}")
    return GraspPredictor.from_checkpoint(ckpt)


@pytest.fixture(scope="module")
def pile() -> np.ndarray:
    return np.load(REPO / "examples" / "ycb_scene_cloud.npy").astype(np.float64)


@pytest.fixture(scope="module")
def cropped(predictor, pile) -> GraspSet:
    grasps = predictor.predict(pile)
    assert len(grasps) >= 5 and not grasps.below_threshold
    return grasps


@pytest.fixture(scope="module")
def any_draw(predictor, pile) -> list[GraspSet]:
    """The cropped pile's answer under each of ``SEEDS`` draws of the network's subset."""
    answers = []
    for seed in SEEDS:
        config = dataclasses.replace(predictor.config, seed=seed)
        answers.append(GraspPredictor(predictor.net, config, predictor.gripper).predict(pile))
    assert all(len(a) >= 5 and not a.below_threshold for a in answers)
    return answers


def ground_ring(half_m: float, *centres_xy, inner_m: float = 0.1) -> np.ndarray:
    """Ground points (z = 0) of the square |x|, |y| < half_m outside the totes (0.2 m squares)
    around ``centres_xy`` (default: the origin)."""
    g = np.arange(-half_m, half_m, SPACING_M) + SPACING_M / 2
    X, Y = np.meshgrid(g, g)
    outside = np.ones(X.shape, dtype=bool)
    for cx, cy in centres_xy or ((0.0, 0.0),):
        outside &= (np.abs(X - cx) > inner_m) | (np.abs(Y - cy) > inner_m)
    return np.stack([X[outside], Y[outside], np.zeros(int(outside.sum()))], axis=1)


def assert_same_answer(
    wide: GraspSet, *cropped: GraspSet, shift=(0.0, 0.0, 0.0), best: int = 5, within_m=SAME_PLACE_M
):
    """``wide``'s best grasps lie where one of the ``cropped`` answers has a grasp."""
    assert not wide.below_threshold, wide.note
    fewest = min(len(c) for c in cropped)
    assert len(wide) >= fewest / 2, (len(wide), fewest)
    reference = np.concatenate([c.points for c in cropped])
    distance, _ = cKDTree(reference).query(wide.points[:best] - np.asarray(shift))
    assert np.all(distance < within_m), distance


@pytest.mark.parametrize("half_m", [0.2, 0.4, 0.5])
def test_wider_ground_gives_the_cropped_answer(predictor, pile, cropped, half_m) -> None:
    # +-0.2 and +-0.4 m of ground, and a whole 1 m table: 0 grasps before the workspace windows
    cloud = np.concatenate([pile, ground_ring(half_m)])
    wide = predictor.predict(cloud)
    assert_same_answer(wide, cropped)


def test_an_off_centre_pile_in_a_table_cloud(predictor, pile, any_draw) -> None:
    shift = np.array([0.27, -0.18, 0.0])
    cloud = np.concatenate([pile + shift, ground_ring(0.5, shift[:2])])
    grasps, timings = predictor.predict_timed(cloud)
    assert timings.num_windows == 1
    assert_same_answer(grasps, *any_draw, shift=shift)


def test_two_piles_get_a_window_each(predictor, pile, any_draw) -> None:
    shift = np.array([0.05, 0.45, 0.0])  # a second copy of the pile, 0.45 m away
    cloud = np.concatenate([pile, pile + shift, ground_ring(0.6, (0, 0), shift[:2])])
    grasps, timings = predictor.predict_timed(cloud)
    assert timings.num_windows == 2
    near = grasps.points[:, 1] < 0.25
    fewest = min(len(a) for a in any_draw)
    assert near.sum() >= fewest / 2 and (~near).sum() >= fewest / 2, (near.sum(), fewest)
    assert_same_answer(grasps[near], *any_draw)
    assert_same_answer(grasps[~near], *any_draw, shift=shift)


def test_the_same_cloud_seen_by_a_camera(predictor, pile, any_draw) -> None:
    """The +-0.4 m cloud rendered into a tilted depth camera, through predict_depth."""
    cloud = np.concatenate([pile, ground_ring(0.4)])
    T_world_cam = look_at(np.array([0.12, -0.35, 0.55]), np.array([0.0, 0.0, 0.02]))
    intrinsics = CameraIntrinsics(width=640, height=480, fx=420.0, fy=420.0, cx=319.5, cy=239.5)
    depth = z_buffer(transform_points(np.linalg.inv(T_world_cam), cloud), intrinsics)
    grasps, scene = predictor.predict_depth(depth, intrinsics)
    in_world = grasps.transformed(T_world_cam @ scene.T_cam_scene, "world")
    # in the right frame: every grasp point is a rendered point (half a pixel, 1 mm, off)
    distance, _ = cKDTree(cloud).query(in_world.points)
    assert np.all(distance < 0.003), distance.max()
    assert_same_answer(in_world, *any_draw, within_m=SAME_OBJECT_M)


def z_buffer(points_cam: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """(H, W) float32 depth of the nearest point in each pixel (0: none), metres."""
    uv = np.round(project(points_cam, intrinsics)).astype(np.int64)
    ok = (uv[:, 0] >= 0) & (uv[:, 0] < intrinsics.width)
    ok &= (uv[:, 1] >= 0) & (uv[:, 1] < intrinsics.height)
    flat = uv[ok, 1] * intrinsics.width + uv[ok, 0]
    depth = np.full(intrinsics.width * intrinsics.height, np.inf)
    np.minimum.at(depth, flat, points_cam[ok, 2])
    depth[~np.isfinite(depth)] = 0.0
    return depth.reshape(intrinsics.shape).astype(np.float32)


def test_ground_only_is_empty_and_says_why(predictor) -> None:
    grasps = predictor.predict(ground_ring(0.3, inner_m=0.0))
    assert len(grasps) == 0
    assert "nothing stands above the ground plane" in grasps.note


def test_no_grasp_above_threshold_gives_the_best_below_it(pile) -> None:
    strict = GraspPredictor.from_checkpoint(
        REPO / "models" / "graspnet2_cpu.ckpt", category_threshold=0.999, rank_by="score"
    )
    grasps = strict.predict(np.concatenate([pile, ground_ring(0.4)]))
    assert len(grasps) > 0 and grasps.below_threshold
    assert np.all(grasps.category_prob <= 0.999)
    assert np.all(np.diff(grasps.score) <= 0)  # still ranked
    assert "category_threshold = 0.999" in grasps.note
    assert np.all(grasps.points[:, 2] >= 0.01)  # on the objects, not the ground


# ----------------------------------------------------------------------------- real captures
@pytest.mark.parametrize("name", CAPTURE_NAMES)
def test_real_capture_gives_grasps_on_its_object(predictor, name) -> None:
    depth = load_depth(CAPTURES / f"{name}_depth.png")
    grasps, scene = predictor.predict_depth(depth, load_intrinsics(CAPTURES / f"{name}_K.json"))
    assert len(grasps) >= 1, grasps.note
    points = scene.points_scene
    standing = points[(points[:, 2] > 0.01) & (points[:, 2] < 0.5)]
    # every grasp point is on the object: above the table, and within 5 mm of its points
    assert np.all(grasps.points[:, 2] > 0.01)
    distance, _ = cKDTree(standing).query(grasps.points)
    assert np.all(distance < 0.005)
    # the fingers stay above the table
    fingertips = grasps.points - grasps.depth[:, None] * grasps.approach
    assert np.all(fingertips[:, 2] > -0.005)


@pytest.mark.parametrize("name", CAPTURE_NAMES)
def test_the_repository_copy_matches_the_shared_captures(name) -> None:
    original = SHARED_CAPTURES / f"{name}_depth.npy"
    if not original.is_file():
        pytest.skip(f"{SHARED_CAPTURES} is absent (the repository copy is used alone)")
    metres = np.load(original)
    metres = np.where(np.isfinite(metres), metres, 0.0)
    copy = load_depth(CAPTURES / f"{name}_depth.png").astype(np.float64) * 0.001
    assert np.max(np.abs(copy - metres)) <= 0.0005 + 1e-6  # float32 metres
    ours = json.loads((CAPTURES / f"{name}_K.json").read_text())
    assert ours == json.loads((SHARED_CAPTURES / f"{name}_K.json").read_text())


@pytest.fixture(scope="module")
def cascade():
    from graspnet2.baselines.cascade import CascadePlanner, RerankConfig

    classifier = REPO / "models" / "baselines" / "cascade_classifier.ckpt"
    if not classifier.is_file():
        pytest.skip(f"no cascade classifier at {classifier}")
    return CascadePlanner.from_checkpoints(
        str(REPO / "models" / "graspnet2_cpu.ckpt"),
        RerankConfig(classifier_checkpoint=classifier, classifier_weight=16.0),
    )


@pytest.mark.parametrize("name", CAPTURE_NAMES)
def test_the_two_stage_planner_keeps_a_real_capture_s_grasps_on_its_object(
    predictor, cascade, name
) -> None:
    from graspnet2.eval.grasp_planner import PlannerInput

    depth = load_depth(CAPTURES / f"{name}_depth.png")
    _, scene = predictor.predict_depth(depth, load_intrinsics(CAPTURES / f"{name}_K.json"))
    grasps = cascade(PlannerInput(scene.points_scene, seed=0))
    assert 1 <= len(grasps) <= cascade.reranker.top_k, grasps.note
    points = scene.points_scene
    standing = points[(points[:, 2] > 0.01) & (points[:, 2] < 0.5)]
    distance, _ = cKDTree(standing).query(grasps.points)
    assert np.all(grasps.points[:, 2] > 0.01) and np.all(distance < 0.005)
    assert np.all(np.diff(grasps.rank_key) <= 0)  # best first by the classifier's key
