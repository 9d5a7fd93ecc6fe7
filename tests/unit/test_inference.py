"""GraspPredictor, eq. 4, selection and GraspSet: analytic clouds and a stand-in network."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from graspnet2.data.synthetic import random_scene_sample
from graspnet2.data.transforms import PreprocessConfig, preprocess
from graspnet2.exceptions import Graspnet2Error
from graspnet2.geometry.grasp_set import FRANKA_HAND_TO_TCP_M
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.inference import (
    ApproachConfig,
    CheckpointError,
    CloudError,
    CloudIndex,
    GraspPredictor,
    GraspSet,
    GraspSetError,
    InferenceConfigError,
    PredictorConfig,
    approach_distance,
    collides,
    grasp_frames,
    non_maximum_suppression,
    opening_width,
)
from graspnet2.nn import GraspNetOutput
from tests.import_probe import packages_loaded_by, probe_group

REPO = Path(__file__).resolve().parents[2]
GRIPPER = GripperSpec()  # the paper's 60 mm gripper: fingers 8 x 20 x 45 mm
APPROACH = ApproachConfig()
UP = np.array([[0.0, 0.0, 1.0]])
X = np.array([[1.0, 0.0, 0.0]])


def grid(x: tuple[float, float], y: tuple[float, float], z: float, step: float = 0.002):
    xs = np.arange(x[0], x[1] + 1e-9, step)
    ys = np.arange(y[0], y[1] + 1e-9, step)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    return np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, z)], axis=1)


def box_scene(
    height: float, half_x: float = 0.015, half_y: float = 0.02, ground: bool = True
) -> np.ndarray:
    """The visible surface of a box on the ground: its top and, around it, the ground."""
    parts = [grid((-half_x, half_x), (-half_y, half_y), height)]
    if ground:
        g = grid((-0.1, 0.1), (-0.1, 0.1), 0.0)
        outside = (np.abs(g[:, 0]) > half_x) | (np.abs(g[:, 1]) > half_y)
        parts.append(g[outside])
    return np.concatenate(parts)


def depth_of(cloud: np.ndarray, p, n=UP, r=X, method="kdtree", config=APPROACH) -> float:
    index = CloudIndex(cloud, method)
    return float(approach_distance(index, np.atleast_2d(p), n, r, GRIPPER, config)[0])


class StandInNet(nn.Module):
    """Predicts from the input points by a fixed rule, and records what it was given.

    score = 0.5 + (scaled x); category logit of "grasp" = 4 * (scaled y); normal = up; opening
    = a tilted (not orthogonal) vector. In the scaled frame, so the rule follows the cloud.
    """

    def __init__(self, opening=(1.0, 0.3, 0.4)) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.zeros(1))
        self.opening = torch.tensor(opening)
        self.seen: list[torch.Tensor] = []

    def forward(self, points: torch.Tensor) -> GraspNetOutput:
        self.seen.append(points.clone())
        B, N, _ = points.shape
        score = (0.5 + points[..., 0]).clamp(0, 1)
        logits = torch.stack([torch.zeros(B, N), 4.0 * points[..., 1]], dim=-1)
        normal = torch.zeros(B, N, 3)
        normal[..., 2] = 1.0
        rotation = torch.nn.functional.normalize(self.opening.expand(B, N, 3), dim=-1)
        projected = rotation - (rotation * normal).sum(-1, keepdim=True) * normal
        return GraspNetOutput(
            score=score,
            category_logits=logits,
            normal=normal,
            rotation=rotation,
            rotation_projected=torch.nn.functional.normalize(projected, dim=-1),
        )


def small_config(**kw) -> PredictorConfig:
    """512 network points, one network pass and no filtering (every above-threshold point
    becomes a grasp), so that the tests see the pipeline stage by stage; the filters and the
    symmetry passes are tested one by one. Ranked by score, the key a grasp set carries (the
    default's confidence it does not)."""
    unfiltered = {"min_depth_m": None, "collision_check": False, "nms": False, "rank_by": "score"}
    small = {"preprocess": PreprocessConfig(num_points=512), "symmetry_passes": 1}
    return PredictorConfig(**{**small, **unfiltered, **kw})


# --------------------------------------------------------------------------- eq. 4
@pytest.mark.parametrize("method", ["kdtree", "dense"])
@pytest.mark.parametrize("height, expected", [(0.025, 0.025), (0.032, 0.032), (0.06, 0.04)])
def test_box_from_the_top_goes_down_to_the_ground_or_d_max(method, height, expected) -> None:
    # a 30 mm wide box inside the 60 mm opening: the fingers pass it and stop at the ground
    cloud = box_scene(height)
    assert depth_of(cloud, (0.0, 0.0, height), method=method) == pytest.approx(expected, abs=1e-9)


def test_fingers_over_a_gap_go_to_d_max() -> None:
    cloud = box_scene(0.03, ground=False)  # nothing under the fingers
    assert depth_of(cloud, (0.0, 0.0, 0.03)) == APPROACH.d_max_m


def test_box_wider_than_the_fingers_stops_them_on_its_top() -> None:
    cloud = box_scene(0.03, half_x=0.045)  # 90 mm: the fingers land on the top
    assert depth_of(cloud, (0.0, 0.0, 0.03)) == pytest.approx(0.0, abs=1e-9)


def test_rotating_the_opening_changes_what_is_under_the_fingers() -> None:
    # 30 x 100 mm box: across the short side the fingers pass; along the long side they land
    cloud = box_scene(0.03, half_x=0.015, half_y=0.05)
    assert depth_of(cloud, (0, 0, 0.03), r=X) == pytest.approx(0.03)
    assert depth_of(cloud, (0, 0, 0.03), r=np.array([[0.0, 1.0, 0.0]])) == pytest.approx(0.0)


def test_clearance_and_an_obstacle_above_the_grasp_point() -> None:
    cloud = box_scene(0.025)
    config = ApproachConfig(clearance_m=0.002)
    assert depth_of(cloud, (0, 0, 0.025), config=config) == pytest.approx(0.023)
    # a point 5 mm above p under a finger: the gripper is blocked before reaching p
    blocked = np.concatenate([cloud, [[0.034, 0.0, 0.030]]])
    assert depth_of(blocked, (0, 0, 0.025)) == pytest.approx(-0.005)


def test_the_palm_stops_on_a_post_between_the_fingers() -> None:
    # a 60 mm box with a post rising 20 mm above p next to it, between the fingers
    cloud = np.concatenate([box_scene(0.06), [[0.01, 0.0, 0.08]]])
    L = GRIPPER.finger_length_m
    assert depth_of(cloud, (0, 0, 0.06)) == pytest.approx(L - 0.02)


def test_tree_and_dense_agree_on_random_scenes(rng) -> None:
    cloud = np.concatenate([box_scene(0.04), rng.uniform(-0.08, 0.08, (300, 3)) * [1, 1, 0.5]])
    K = 300
    p = cloud[rng.choice(len(cloud), K, replace=False)]
    n = rng.normal(size=(K, 3))
    n[: K // 2] = [0.0, 0.0, 1.0]  # half from the top, half in random directions
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    r = np.cross(n, rng.normal(size=(K, 3)))
    r /= np.linalg.norm(r, axis=1, keepdims=True)
    fast, dense = CloudIndex(cloud), CloudIndex(cloud, "dense")
    for cell in (0.007, 0.02):
        config = ApproachConfig(cell_m=cell, reach_above_m=0.02)
        d = approach_distance(fast, p, n, r, GRIPPER, config)
        np.testing.assert_array_equal(d, approach_distance(dense, p, n, r, GRIPPER, config))
        T = grasp_frames(p, n, r, d)
        np.testing.assert_array_equal(
            opening_width(fast, T, GRIPPER, cell), opening_width(dense, T, GRIPPER, cell)
        )
        np.testing.assert_array_equal(
            collides(fast, T, GRIPPER, 0.002, cell), collides(dense, T, GRIPPER, 0.002, cell)
        )
    assert np.all(d <= APPROACH.d_max_m) and np.any(d < 0) and np.any(d == APPROACH.d_max_m)


def test_width_is_the_symmetric_stroke_around_the_points_between_the_fingers() -> None:
    cloud = box_scene(0.03, half_x=0.012)
    p = np.array([[0.003, 0.0, 0.03]])  # off-centre: the far side is 15 mm away
    d = approach_distance(CloudIndex(cloud), p, UP, X, GRIPPER, APPROACH)
    T = grasp_frames(p, UP, X, d)
    assert opening_width(CloudIndex(cloud), T, GRIPPER)[0] == pytest.approx(2 * 0.015)
    empty = grasp_frames(np.array([[0.5, 0.5, 0.0]]), UP, X, 0.0)
    assert opening_width(CloudIndex(cloud), empty, GRIPPER)[0] == GRIPPER.max_opening_m


def test_collision_filter_flags_a_finger_box_holding_points() -> None:
    cloud = box_scene(0.03)
    p = np.array([[0.0, 0.0, 0.03], [0.0, 0.0, 0.03]])
    T = grasp_frames(p, np.repeat(UP, 2, 0), np.repeat(X, 2, 0), np.array([0.03, 0.035]))
    # at d = 0.03 the fingertips rest on the ground (a touch, not a collision); 5 mm deeper
    # they are inside it
    assert collides(CloudIndex(cloud), T, GRIPPER).tolist() == [False, True]
    assert collides(CloudIndex(cloud), T[:1], GRIPPER, margin_m=0.001).tolist() == [True]


def test_config_errors() -> None:
    with pytest.raises(InferenceConfigError):
        ApproachConfig(d_max_m=40.0)  # millimetres
    with pytest.raises(InferenceConfigError):
        ApproachConfig(cell_m=0.0)
    with pytest.raises(InferenceConfigError):
        PredictorConfig(category_threshold=1.5)
    with pytest.raises(InferenceConfigError):
        PredictorConfig(max_candidates=0)


# --------------------------------------------------------------------------- selection
def test_nms_keeps_the_best_of_near_duplicates_with_r_sign_symmetry() -> None:
    a = np.radians(10)
    points = np.array(
        [[0, 0, 0], [0.005, 0, 0], [0.05, 0, 0], [0.002, 0, 0], [0.001, 0, 0], [0.003, 0, 0]]
    )
    approach = np.array(
        [[0, 0, 1], [np.sin(a), 0, np.cos(a)], [0, 0, 1], [0, 0, 1], [0, 0, 1], [1, 0, 0]]
    )
    opening = np.array(
        [[1, 0, 0], [np.cos(a), 0, -np.sin(a)], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, 0, 1]],
        dtype=float,
    )
    score = np.array([0.9, 0.8, 0.7, 0.6, 0.5, 0.4])
    kept = non_maximum_suppression(points, approach, opening, score, 0.01, 30.0)
    # 1: near 0, 10 deg off -> dropped; 2: far; 3: opening turned 90 deg; 4: r = -r of 0 ->
    # dropped; 5: approach turned 90 deg
    assert kept.tolist() == [0, 2, 3, 5]
    shuffled = np.array([3, 0, 5, 1, 4, 2])
    kept = non_maximum_suppression(
        points[shuffled], approach[shuffled], opening[shuffled], score[shuffled], 0.01, 30.0
    )
    assert sorted(shuffled[kept].tolist()) == [0, 2, 3, 5]


# --------------------------------------------------------------------------- predictor
@pytest.fixture
def scene_cloud() -> np.ndarray:
    rng = np.random.default_rng(0)
    cloud = box_scene(0.03, half_x=0.02, half_y=0.03)
    return cloud[rng.choice(len(cloud), 3000, replace=False)]


def test_outputs_are_orthonormal_sorted_and_thresholded(scene_cloud) -> None:
    net = StandInNet()
    predictor = GraspPredictor(net, small_config(category_threshold=0.6))
    grasps = predictor.predict(scene_cloud)
    points_net = net.seen[-1][0].numpy()
    prob = 1.0 / (1.0 + np.exp(-4.0 * points_net[:, 1].astype(np.float64)))
    # every point above the threshold becomes a grasp, but where no ground point lies beyond
    # the cloud's border to stop the fingers (postprocess.below_ground): those are dropped
    above = scene_cloud[predictor.prepare(scene_cloud).index[prob > 0.6]]
    assert len(grasps) > 0.9 * len(above) > 0
    made = set(map(tuple, grasps.points))
    dropped = np.array([p for p in map(tuple, above) if p not in made]).reshape(-1, 3)
    border = np.abs(dropped[:, :2]).max(axis=1) > np.abs(scene_cloud[:, :2]).max() - 0.02
    assert len(made) == len(grasps) and np.all(border & (dropped[:, 2] < 1e-9))
    assert np.all(grasps.category_prob > 0.6)
    np.testing.assert_allclose(np.sum(grasps.approach * grasps.opening, axis=1), 0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(grasps.opening, axis=1), 1, atol=1e-12)
    R = grasps.poses[:, :3, :3]
    np.testing.assert_allclose(
        R.transpose(0, 2, 1) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(R), 1, atol=1e-12)
    assert np.all(np.diff(grasps.score) <= 0)
    assert grasps.best().score == grasps.score.max() == grasps[0].score
    # grasp points are input points; fingertips at p - d n
    assert set(map(tuple, grasps.points)) <= set(map(tuple, scene_cloud))
    np.testing.assert_allclose(
        grasps.poses[:, :3, 3], grasps.points - grasps.depth[:, None] * grasps.approach
    )
    # the tilted prediction was projected: r lies in the ground plane here
    np.testing.assert_allclose(grasps.opening[:, 2], 0, atol=1e-12)
    assert np.all(grasps.depth <= 0.04) and np.all(grasps.width <= GRIPPER.max_opening_m)


def test_max_candidates_max_grasps_and_nms(scene_cloud) -> None:
    base = GraspPredictor(StandInNet(), small_config(category_threshold=0.1)).predict(scene_cloud)
    capped = GraspPredictor(
        StandInNet(), small_config(category_threshold=0.1, max_candidates=20)
    ).predict(scene_cloud)
    # the 20 best candidates, less those whose fingers would pass below the ground
    assert 15 <= len(capped) <= 20
    np.testing.assert_array_equal(capped.score, base.score[: len(capped)])
    few = GraspPredictor(StandInNet(), small_config(category_threshold=0.1, max_grasps=5))
    assert len(few.predict(scene_cloud)) == 5
    # the network's openings kept (no refinement), so all grasps share n and r
    nms = GraspPredictor(
        StandInNet(), small_config(category_threshold=0.1, nms=True, refine_rotation=False)
    )
    thinned = nms.predict(scene_cloud)
    assert 0 < len(thinned) < len(base)
    assert thinned.best().score == base.best().score
    # all grasps share approach and opening here, so kept points are >= 1 cm apart
    gaps = np.linalg.norm(thinned.points[:, None] - thinned.points[None], axis=2)
    assert np.all(gaps[~np.eye(len(thinned), dtype=bool)] >= 0.01 - 1e-12)


def test_predictor_collision_filter_drops_grasps_with_points_in_the_gripper() -> None:
    # a point 5 mm above the box top, under the +x finger: eq. 4 with reach_above_m = 0 does
    # not look above p, so only the collision filter sees it
    cloud = np.concatenate([box_scene(0.03), [[0.034, 0.0, 0.035]]])
    net = StandInNet(opening=(1.0, 0.0, 0.0))
    approach = ApproachConfig(reach_above_m=0.0)
    kwargs = dict(category_threshold=0.0, approach=approach, geometry_max_points=None)
    # enough network points that some stand on the 8 x 18 mm patch under the finger
    kwargs.update(preprocess=PreprocessConfig(num_points=4096), max_candidates=None)
    free = GraspPredictor(net, small_config(**kwargs)).predict(cloud)
    checked = GraspPredictor(net, small_config(collision_check=True, **kwargs)).predict(cloud)
    near = np.all(np.abs(free.points - [0.0, 0.0, 0.03]) < [0.004, 0.009, 1e-9], axis=1)
    assert near.any() and len(checked) < len(free)
    remaining = np.all(np.abs(checked.points - [0.0, 0.0, 0.03]) < [0.004, 0.009, 1e-9], axis=1)
    assert not remaining.any()


@pytest.mark.parametrize("num_input", [300, 5000])
def test_preprocessing_is_the_training_preprocessing_without_jitter(num_input) -> None:
    sample = random_scene_sample(np.random.default_rng(3), num_points=num_input)
    config = PreprocessConfig(num_points=1024)
    predictor = GraspPredictor(StandInNet(), PredictorConfig(preprocess=config, seed=7))
    mine = predictor.prepare(sample.points_world.astype(np.float64))
    theirs = preprocess(sample, config, np.random.default_rng(7), train=False)
    np.testing.assert_array_equal(mine.points_net, theirs.points)
    np.testing.assert_array_equal(mine.index, theirs.index)
    np.testing.assert_array_equal(mine.centroid_m, theirs.centroid_world)
    assert mine.scale_m == theirs.scale == 0.33
    # and exactly that is what the network receives, then (the default's second symmetry
    # pass) the same cloud turned by a half turn about the vertical
    predictor.predict(sample.points_world.astype(np.float64))
    assert len(predictor.net.seen) == PredictorConfig().symmetry_passes == 2
    np.testing.assert_array_equal(predictor.net.seen[0][0].numpy(), theirs.points)
    turned = theirs.points * np.array([-1.0, -1.0, 1.0], dtype=np.float32)
    np.testing.assert_allclose(predictor.net.seen[1][0].numpy(), turned, atol=1e-7)


def test_timings_and_determinism(scene_cloud) -> None:
    predictor = GraspPredictor(StandInNet(), small_config(category_threshold=0.2))
    a, timings = predictor.predict_timed(scene_cloud)
    b = predictor.predict(scene_cloud)
    np.testing.assert_array_equal(a.poses, b.poses)
    parts = timings.preprocess_ms + timings.network_ms + timings.approach_ms + timings.selection_ms
    assert timings.total_ms == pytest.approx(parts, rel=1e-6)
    assert timings.num_grasps == len(a)


@pytest.mark.parametrize(
    "points, words",
    [
        (np.zeros((0, 3)), "empty"),
        (np.array([[0.0, 0.0, np.nan], [0.0, 0.0, 0.0]]), "NaN"),
        (np.array([[0.0, 0.0, np.inf], [0.0, 0.0, 0.0]]), "NaN"),
        (np.zeros((5, 2)), "(N, 3)"),
        (np.zeros((5, 3), dtype=np.int32), "integer"),
        (np.array([["a", "b", "c"]]), "dtype"),
        ("box_mm", "millimetres"),
        ("far", "scene origin"),
        ("camera", "scene-frame"),
    ],
)
def test_clear_errors_for_bad_clouds(points, words) -> None:
    cloud = box_scene(0.03)
    if isinstance(points, str):
        points = {
            "box_mm": cloud * 1000.0,
            "far": cloud + [3.0, 0.0, 0.0],
            "camera": cloud[:, [0, 1, 2]] * [1, 1, -1] + [0, 0, 0.7],
        }[points]
    predictor = GraspPredictor(StandInNet(), small_config())
    with pytest.raises(CloudError) as info:
        predictor.predict(points)
    assert isinstance(info.value, Graspnet2Error) and isinstance(info.value, ValueError)
    assert words in str(info.value)


# --------------------------------------------------------------------------- GraspSet
def known_grasp() -> GraspSet:
    return GraspSet.create(
        points=[[0.1, 0.2, 0.3], [0.0, 0.0, 0.05]],
        approach=[[0.0, 0.0, 2.0], [1.0, 0.0, 0.0]],  # normalised by create
        opening=[[1.0, 0.0, 0.5], [0.0, 1.0, 0.0]],  # orthogonalised by create
        depth=[0.02, 0.01],
        width=[0.05, 0.06],
        score=[0.9, 0.95],
        category_prob=[0.8, 0.7],
    )


def test_graspset_sorting_indexing_and_best() -> None:
    grasps = known_grasp()
    assert grasps.score.tolist() == [0.95, 0.9]
    assert grasps.best().score == 0.95 and grasps[1].category_prob == 0.8
    assert len(grasps[grasps.score > 0.92]) == 1 and len(grasps.top(5)) == 2
    with pytest.raises(GraspSetError, match="no grasps"):
        GraspSet.empty().best()


@pytest.mark.parametrize("suffix", [".npz", ".json"])
def test_graspset_round_trip(tmp_path, suffix, rng) -> None:
    K = 7
    n = rng.normal(size=(K, 3))
    grasps = GraspSet.create(
        rng.normal(size=(K, 3)) * 0.1,
        n,
        rng.normal(size=(K, 3)),
        rng.uniform(0, 0.04, K),
        rng.uniform(0, 0.06, K),
        rng.uniform(size=K),
        rng.uniform(size=K),
        frame="scene",
    )
    loaded = GraspSet.load(grasps.save(tmp_path / f"grasps{suffix}"))
    for name in (
        "poses",
        "points",
        "approach",
        "opening",
        "depth",
        "width",
        "score",
        "category_prob",
    ):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(grasps, name))
    assert loaded.frame == "scene"
    empty = GraspSet.load(GraspSet.empty().save(tmp_path / f"empty{suffix}"))
    assert len(empty) == 0


def test_graspset_file_errors(tmp_path) -> None:
    with pytest.raises(GraspSetError, match="does not exist"):
        GraspSet.load(tmp_path / "missing.npz")
    (tmp_path / "other.json").write_text(json.dumps({"format": "something else"}))
    with pytest.raises(GraspSetError, match="not a graspnet2 grasp set"):
        GraspSet.load(tmp_path / "other.json")
    with pytest.raises(GraspSetError, match=".npz or .json"):
        known_grasp().save(tmp_path / "grasps.csv")


def test_pose_convention_of_a_known_grasp() -> None:
    g = known_grasp()[1]  # p = (0.1, 0.2, 0.3), n = +z, r = +x, d = 0.02
    expected = np.array(
        [[1, 0, 0, 0.1], [0, -1, 0, 0.2], [0, 0, -1, 0.28], [0, 0, 0, 1.0]]
    )  # x = r, z = -n, y = z x x, origin at the fingertips p - d n
    np.testing.assert_allclose(g.pose, expected, atol=1e-15)


def test_acronym_export_puts_the_franka_hand_base_behind_the_fingertips(tmp_path) -> None:
    grasps = known_grasp()
    T = grasps.acronym_transforms()[1]
    expected = np.array(
        [[1, 0, 0, 0.1], [0, -1, 0, 0.2], [0, 0, -1, 0.28 + 0.1034], [0, 0, 0, 1.0]]
    )
    np.testing.assert_allclose(T, expected, atol=1e-15)
    assert FRANKA_HAND_TO_TCP_M == 0.1034
    # the fingertip centre is 0.1034 m along the hand's z
    np.testing.assert_allclose((T @ [0, 0, 0.1034, 1])[:3], grasps.poses[1, :3, 3], atol=1e-15)
    with np.load(grasps.save_acronym(tmp_path / "acronym.npz")) as data:
        np.testing.assert_array_equal(data["grasps/transforms"], grasps.acronym_transforms())
        np.testing.assert_array_equal(data["grasps/qualities/graspnet2/score"], grasps.score)


def test_graspnet1b_export_matches_graspnetapi_conventions(tmp_path) -> None:
    grasps = known_grasp()
    row = grasps.graspnet1b_array()[1]
    # x = approach (-n), y = closing (r), z = x x y; t = the grasp point; depth = d
    R = np.array([[0, 1, 0], [0, 0, -1], [-1, 0, 0]], dtype=float)
    np.testing.assert_allclose(row[4:13], R.reshape(-1), atol=1e-15)
    np.testing.assert_allclose(row[[0, 1, 2, 3]], [0.9, 0.05, 0.02, 0.02])
    np.testing.assert_allclose(row[13:16], [0.1, 0.2, 0.3])
    assert row[16] == -1 and np.linalg.det(R) == pytest.approx(1.0)
    # graspnetAPI draws the fingertips at t + depth * x: our fingertip centre
    tips = row[13:16] + row[3] * row[4:13].reshape(3, 3)[:, 0]
    np.testing.assert_allclose(tips, grasps.poses[1, :3, 3], atol=1e-15)
    back = GraspSet.from_graspnet1b_array(grasps.graspnet1b_array(), grasps.category_prob)
    np.testing.assert_allclose(back.poses, grasps.poses, atol=1e-12)
    loaded = np.load(grasps.save_graspnet1b(tmp_path / "g1b.npy"))
    assert loaded.shape == (2, 17) and loaded.dtype == np.float32


# --------------------------------------------------------------------------- checkpoints
def tiny_net():
    config_path = REPO / "conf" / "model" / "tiny.yaml"
    if not config_path.is_file():
        pytest.skip("conf/model/tiny.yaml not found: no tiny network to checkpoint")
    from graspnet2.nn import GraspNet, GraspNetConfig

    torch.manual_seed(0)
    return GraspNet(GraspNetConfig.from_yaml(config_path)).eval()


def save_lightning_like(path: Path, net, hyper_parameters: dict) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {f"net.{k}": v for k, v in net.state_dict().items()}
    torch.save({"state_dict": state, "hyper_parameters": hyper_parameters, "epoch": 3}, path)
    return path


def test_checkpoint_with_net_config_in_hyper_parameters(tmp_path, scene_cloud) -> None:
    net = tiny_net()
    ckpt = save_lightning_like(tmp_path / "a.ckpt", net, {"net_config": net.config.to_dict()})
    config = small_config(category_threshold=0.0)
    loaded = GraspPredictor.from_checkpoint(ckpt, config=config)
    direct = GraspPredictor(net, config)
    np.testing.assert_array_equal(
        loaded.predict(scene_cloud).poses, direct.predict(scene_cloud).poses
    )
    assert GraspPredictor.from_checkpoint(ckpt).config.category_threshold == 0.5
    override = GraspPredictor.from_checkpoint(ckpt, category_threshold=0.573)
    assert override.config.category_threshold == 0.573
    # a release file (scripts/export_checkpoint.py) records the threshold to use
    hparams = {
        "net_config": net.config.to_dict(),
        "category_threshold": 0.61,
        "preprocess": {"num_points": 256, "scale_m": 0.33},
    }
    release = save_lightning_like(tmp_path / "release.ckpt", net, hparams)
    loaded = GraspPredictor.from_checkpoint(release)
    assert loaded.config.category_threshold == 0.61
    assert loaded.config.preprocess.num_points == 256
    with pytest.raises(InferenceConfigError, match="unknown PredictorConfig"):
        GraspPredictor.from_checkpoint(ckpt, threshold=0.5)


def test_checkpoint_with_a_sidecar_config_of_the_training_run(tmp_path) -> None:
    import yaml

    net = tiny_net()
    run_dir = tmp_path / "run"
    ckpt = save_lightning_like(run_dir / "checkpoints" / "last.ckpt", net, {"lr": 1e-3})
    (run_dir / "config.yaml").write_text(
        yaml.safe_dump(
            {
                "model": net.config.to_dict(),
                "data": {
                    "config": {
                        "preprocess": {
                            "_target_": "x",
                            "num_points": 256,
                            "scale_m": 0.3,
                            "jitter_std_m": 0.001,
                        }
                    }
                },
                "gripper": {**GripperSpec(name="test", max_opening_m=0.05).to_dict()},
            }
        )
    )
    predictor = GraspPredictor.from_checkpoint(ckpt)
    assert predictor.config.preprocess.num_points == 256
    assert predictor.config.preprocess.scale_m == 0.3
    assert predictor.gripper.name == "test"


def test_checkpoint_errors(tmp_path) -> None:
    net = tiny_net()
    with pytest.raises(CheckpointError, match="does not exist"):
        GraspPredictor.from_checkpoint(tmp_path / "missing.ckpt")
    bare = save_lightning_like(tmp_path / "bare" / "x.ckpt", net, {})
    with pytest.raises(CheckpointError, match="net_config"):
        GraspPredictor.from_checkpoint(bare)
    other = net.config.to_dict()
    other["head"]["hidden"] = 8
    wrong = save_lightning_like(tmp_path / "wrong" / "x.ckpt", net, {"net_config": other})
    with pytest.raises(CheckpointError, match="do not fit"):
        GraspPredictor.from_checkpoint(wrong)
    (tmp_path / "junk.ckpt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError):
        GraspPredictor.from_checkpoint(tmp_path / "junk.ckpt")


class NotPlainData:
    """Something a weights_only load must refuse (it could run code when unpickled)."""


def test_checkpoint_loading_is_weights_only_unless_trusted(tmp_path) -> None:
    net = tiny_net()
    # graspnet2 dataclasses and paths are plain data: allowed
    hparams = {
        "net_config": net.config,
        "preprocess": PreprocessConfig(num_points=128),
        "out_dir": Path("/somewhere"),
    }
    ok = save_lightning_like(tmp_path / "ok" / "x.ckpt", net, hparams)
    assert GraspPredictor.from_checkpoint(ok).config.preprocess.num_points == 128
    unsafe = save_lightning_like(
        tmp_path / "unsafe" / "x.ckpt", net, {**hparams, "thing": NotPlainData()}
    )
    with pytest.raises(CheckpointError, match="trusted=True"):
        GraspPredictor.from_checkpoint(unsafe)
    assert GraspPredictor.from_checkpoint(unsafe, trusted=True).config.preprocess.num_points == 128


@probe_group
def test_inference_does_not_import_heavy_optional_packages() -> None:
    forbidden = {"open3d", "rerun", "hydra", "lightning", "pybullet"}
    assert not (forbidden & packages_loaded_by("graspnet2.inference", forbidden))


def test_a_small_cloud_gives_one_grasp_per_input_point() -> None:
    cloud = box_scene(0.03)[::40]  # fewer points than the 512 the network sees
    assert len(cloud) < 512
    grasps = GraspPredictor(StandInNet(), small_config(category_threshold=0.0)).predict(cloud)
    assert len(np.unique(grasps.points, axis=0)) == len(grasps) > 0


def test_min_depth_drops_shallow_grasps(scene_cloud) -> None:
    every = GraspPredictor(StandInNet(), small_config(category_threshold=0.0)).predict(scene_cloud)
    deep = GraspPredictor(
        StandInNet(), small_config(category_threshold=0.0, min_depth_m=0.02)
    ).predict(scene_cloud)
    assert np.any(every.depth < 0.02) and np.all(deep.depth >= 0.02)
    assert len(deep) == int(np.sum(every.depth >= 0.02))
