"""inference/workspace.py and the predictor's windows: ground, objects, windows, ownership, the
below-threshold fall-back and the notes of empty results (analytic clouds, a stand-in net)."""

from __future__ import annotations

import numpy as np
import pytest

from graspnet2.data.transforms import PreprocessConfig
from graspnet2.geometry.grasp_set import GraspSet
from graspnet2.inference import CloudError, GraspPredictor, InferenceConfigError, PredictorConfig
from graspnet2.inference.workspace import (
    WorkspaceConfig,
    find_workspace,
    ground_plane_scene,
)
from tests.unit.test_inference import StandInNet, grid

CONFIG = WorkspaceConfig()


def ground(half: float, step: float = 0.004, z: float = 0.0) -> np.ndarray:
    return grid((-half, half), (-half, half), z, step)


def box(centre_xy, half=(0.02, 0.02), height=0.05, step=0.003) -> np.ndarray:
    """The top of a box standing on the ground."""
    cx, cy = centre_xy
    return grid((cx - half[0], cx + half[0]), (cy - half[1], cy + half[1]), height, step)


# ----------------------------------------------------------------------------- ground plane
def test_the_ground_plane_is_found_at_its_height_and_tilt() -> None:
    flat = np.concatenate([ground(0.3, z=0.004), box((0, 0))])
    plane = ground_plane_scene(flat, CONFIG)
    assert plane.found and plane.offset == pytest.approx(-0.004, abs=1e-6)
    assert plane.normal[2] == pytest.approx(1.0, abs=1e-9)
    tilted = ground(0.3)
    tilted[:, 2] = np.tan(np.radians(3.0)) * tilted[:, 0] * 0.1  # 0.3 deg: within the slab
    plane = ground_plane_scene(tilted, CONFIG)
    assert plane.found
    assert np.degrees(np.arccos(plane.normal[2])) == pytest.approx(0.3, abs=0.01)


def test_a_cloud_without_ground_keeps_z_zero() -> None:
    plane = ground_plane_scene(box((0, 0)), CONFIG)
    assert not plane.found and plane.offset == 0.0
    assert np.array_equal(plane.normal, [0.0, 0.0, 1.0])


def test_a_box_top_near_the_ground_does_not_beat_the_ground() -> None:
    # a 2 cm high box inside the search slab: the ground has more points
    cloud = np.concatenate([ground(0.2), box((0, 0), half=(0.05, 0.05), height=0.02)])
    plane = ground_plane_scene(cloud, CONFIG)
    assert plane.offset == pytest.approx(0.0, abs=1e-6)


# ----------------------------------------------------------------------------- windows
def test_a_training_sized_cloud_is_one_whole_window() -> None:
    cloud = np.concatenate([ground(0.1), box((0.03, -0.02))])
    ws = find_workspace(cloud, 0.2, CONFIG)
    assert ws.whole_cloud and len(ws.windows) == 1
    assert np.array_equal(ws.window_points(cloud, 0), np.arange(len(cloud)))


@pytest.mark.parametrize("centre", [(0.0, 0.0), (0.3, -0.25)])
def test_a_pile_in_a_wide_cloud_gets_a_window_centred_on_it(centre) -> None:
    cloud = np.concatenate([ground(0.5), box(centre, half=(0.04, 0.03))])
    ws = find_workspace(cloud, 0.2, CONFIG)
    assert not ws.whole_cloud and len(ws.windows) == 1
    assert np.allclose(ws.windows[0].centre_xy, centre, atol=0.003)
    assert ws.windows[0].half_m == pytest.approx(0.1)


def test_piles_apart_get_a_window_each_and_each_point_its_nearest() -> None:
    cloud = np.concatenate([ground(0.5), box((-0.3, 0.0)), box((0.3, 0.2))])
    ws = find_workspace(cloud, 0.2, CONFIG)
    assert ws.num_clusters == 2 and len(ws.windows) == 2
    owner = ws.owner(cloud)
    for k, window in enumerate(ws.windows):
        mine = cloud[owner == k]
        inside = mine[window.contains(mine)]
        # the points a window answers for lie nearer its centre than any other's
        others = [w for i, w in enumerate(ws.windows) if i != k]
        for other in others:
            gap_mine = np.abs(inside[:, :2] - window.centre_xy).max(axis=1)
            gap_other = np.abs(inside[:, :2] - other.centre_xy).max(axis=1)
            assert np.all(gap_mine <= gap_other)


def test_a_wide_pile_is_tiled_by_overlapping_windows_that_cover_it() -> None:
    pile = box((0.0, 0.0), half=(0.17, 0.05))  # 0.34 m long
    cloud = np.concatenate([ground(0.5), pile])
    ws = find_workspace(cloud, 0.2, CONFIG)
    assert ws.num_clusters == 1 and len(ws.windows) == 3  # ceil((0.34 - 0.2) / 0.1) + 1
    covered = np.zeros(len(pile), dtype=bool)
    for window in ws.windows:
        covered |= window.contains(pile)
    assert covered.all()


def test_ground_alone_has_no_windows() -> None:
    ws = find_workspace(ground(0.4), 0.2, CONFIG)
    assert ws.empty and ws.num_object_points == 0


def test_more_windows_than_allowed_is_refused() -> None:
    cloud = np.concatenate([ground(0.5)] + [box((x, 0.0)) for x in (-0.4, -0.1, 0.2, 0.45)])
    with pytest.raises(CloudError, match="max_windows"):
        find_workspace(cloud, 0.2, WorkspaceConfig(max_windows=3))


@pytest.mark.parametrize(
    "field, value",
    [("window_m", 0.0), ("overlap", 1.0), ("min_object_points", 0), ("cluster_gap_m", -1.0)],
)
def test_bad_workspace_settings_are_named(field, value) -> None:
    with pytest.raises(InferenceConfigError, match=field):
        WorkspaceConfig(**{field: value})


# ----------------------------------------------------------------------------- the predictor
def small(**kw) -> PredictorConfig:
    # ranked by score, which the grasp set carries, so that its order can be checked; one
    # network pass per window, so that the stand-in sees each window once
    unfiltered = {
        "min_depth_m": None,
        "collision_check": False,
        "nms": False,
        "rank_by": "score",
        "symmetry_passes": 1,
    }
    return PredictorConfig(preprocess=PreprocessConfig(num_points=512), **{**unfiltered, **kw})


def test_the_network_sees_windows_of_the_training_size() -> None:
    cloud = np.concatenate([ground(0.5), box((-0.3, 0.0)), box((0.3, 0.2))])
    net = StandInNet()
    grasps, timings = GraspPredictor(net, small(category_threshold=0.0)).predict_timed(cloud)
    assert timings.num_windows == 2 and len(net.seen) == 2
    for seen in net.seen:  # scaled by M = 0.33, centred: a 0.2 m window spans <= 0.2 / 0.33
        span = seen[0, :, :2].max(0).values - seen[0, :, :2].min(0).values
        assert float(span.max()) <= 0.2 / 0.33 + 1e-6
    # grasps on both piles (the stand-in passes every point at threshold 0)
    assert (grasps.points[:, 0] < 0).any() and (grasps.points[:, 0] > 0).any()


def test_a_checkpoints_training_window_sets_the_window_size() -> None:
    cloud = np.concatenate([ground(0.5), box((0.0, 0.0), half=(0.1, 0.03))])
    preprocess = PreprocessConfig(num_points=512, window_m=0.1)
    net = StandInNet()
    config = PredictorConfig(preprocess=preprocess, category_threshold=0.0, nms=False)
    _, timings = GraspPredictor(net, config).predict_timed(cloud)
    assert timings.num_windows == 3  # a 0.2 m box in windows of 0.1 m, half overlapping
    wider = PredictorConfig(
        preprocess=preprocess, category_threshold=0.0, workspace=WorkspaceConfig(window_m=0.3)
    )
    assert GraspPredictor(StandInNet(), wider).predict_timed(cloud)[1].num_windows == 1


def test_no_grasp_above_the_threshold_returns_the_best_below_it_marked() -> None:
    cloud = np.concatenate([ground(0.1), box((0.02, 0.03))])
    # the stand-in's category logit is 4 y (scaled): nothing passes 0.999
    strict = GraspPredictor(StandInNet(), small(category_threshold=0.999))
    grasps = strict.predict(cloud)
    assert len(grasps) > 0 and grasps.below_threshold
    assert "below it" in grasps.note and "0.999" in grasps.note
    assert np.all(grasps.points[:, 2] > 0.01)  # on the box, not the ground
    assert np.all(np.diff(grasps.score) <= 0)
    off = GraspPredictor(
        StandInNet(), small(category_threshold=0.999, below_threshold_fallback=False)
    )
    empty = off.predict(cloud)
    assert len(empty) == 0 and "below_threshold_fallback is off" in empty.note
    # a normal answer is not marked
    normal = GraspPredictor(StandInNet(), small(category_threshold=0.0)).predict(cloud)
    assert len(normal) and not normal.below_threshold and normal.note == ""


def test_nothing_above_the_ground_is_an_empty_answer_that_says_so() -> None:
    net = StandInNet()
    grasps = GraspPredictor(net, small(category_threshold=0.0)).predict(ground(0.3))
    assert len(grasps) == 0 and "nothing stands above the ground plane" in grasps.note
    assert net.seen == []  # the network was not run


# ----------------------------------------------------------------------------- GraspSet status
def test_the_status_survives_files_slices_and_frames(tmp_path) -> None:
    grasps = GraspSet.create(
        np.zeros((3, 3)),
        np.tile([0.0, 0.0, 1.0], (3, 1)),
        np.tile([1.0, 0.0, 0.0], (3, 1)),
        0.02,
        0.05,
        np.array([0.3, 0.2, 0.1]),
    ).with_status(True, "the best below category_threshold = 0.5")
    for suffix in (".npz", ".json"):
        back = GraspSet.load(grasps.save(tmp_path / f"g{suffix}"))
        assert back.below_threshold and back.note == grasps.note
    assert grasps[:2].below_threshold and grasps.top(1).note == grasps.note
    assert grasps.transformed(np.eye(4), "camera").below_threshold
    empty = GraspSet.empty(note="nothing stands above the ground plane")
    assert GraspSet.load(empty.save(tmp_path / "e.json")).note == empty.note
    with pytest.raises(Exception, match="nothing stands above"):
        empty.best()


# ----------------------------------------------------------------------- degenerate clouds
@pytest.mark.parametrize("n", [1, 10, 31])
def test_a_cloud_too_small_to_be_a_scene_is_refused(n) -> None:
    cloud = np.concatenate([ground(0.1), box((0.0, 0.0))])
    cloud = cloud[np.random.default_rng(0).choice(len(cloud), n, replace=False)]
    net = StandInNet()
    with pytest.raises(CloudError, match=f"the cloud has {n} point.*min_points = 32"):
        GraspPredictor(net, small(category_threshold=0.0)).predict(cloud)
    assert net.seen == []


def test_a_cloud_smaller_than_a_grasp_footprint_is_refused() -> None:
    speck = grid((0.0, 0.01), (0.0, 0.01), 0.02, 0.001)  # 100+ points in 1 cm x 1 cm
    with pytest.raises(CloudError, match="min_extent_m"):
        GraspPredictor(StandInNet(), small()).predict(speck)


@pytest.mark.parametrize("tilt", [False, True])
def test_an_upside_down_cloud_is_refused_not_answered_empty(tilt) -> None:
    cloud = np.concatenate([ground(0.15), box((0.0, 0.0)), box((0.08, 0.05), height=0.03)])
    flipped = cloud * [1.0, 1.0, -1.0]
    if tilt:  # a camera frame rolled over: the same, rotated 5 degrees about x
        a = np.deg2rad(5.0)
        flipped = flipped @ np.array(
            [[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]]
        )
    with pytest.raises(CloudError, match="upside down"):
        find_workspace(flipped, 0.2, CONFIG)
    with pytest.raises(CloudError, match="upside down"):
        GraspPredictor(StandInNet(), small(category_threshold=0.0)).predict(flipped)
    # the cloud the right way up is answered
    assert len(GraspPredictor(StandInNet(), small(category_threshold=0.0)).predict(cloud))


def test_no_grasp_has_fingers_below_the_ground_plane() -> None:
    from graspnet2.geometry.gripper import GripperSpec
    from graspnet2.inference.postprocess import below_ground

    # a box top 35 mm up and no ground points: nothing in the cloud stops a 40 mm descent
    cloud = box((0.0, 0.0), height=0.035)
    gripper = GripperSpec()
    plane = find_workspace(cloud, 0.2, CONFIG).plane  # none found: z = 0
    unguarded = GraspPredictor(StandInNet(), small(category_threshold=0.0, ground_tolerance_m=1.0))
    reaching = below_ground(unguarded.predict(cloud).poses, gripper, plane, 0.003)
    assert reaching.sum() > 0  # without the filter some fingers pass below the ground
    config = small(category_threshold=0.0)
    grasps = GraspPredictor(StandInNet(), config).predict(cloud)
    assert len(grasps) == (~reaching).sum()
    assert not below_ground(grasps.poses, gripper, plane, config.ground_tolerance_m).any()
    # the test itself: a top-down grasp 4 cm deep on a 2 cm object reaches below the ground
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # approach -z
    T[2, 3] = 0.02 - 0.04
    assert below_ground(T[None], gripper, plane, 0.003).all()
    T[2, 3] = 0.02 - 0.015
    assert not below_ground(T[None], gripper, plane, 0.003).any()
