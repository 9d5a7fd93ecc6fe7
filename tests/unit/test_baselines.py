"""Sampling baselines: samplers, features, networks, CEM, planners and a tiny training run."""

from __future__ import annotations

import dataclasses
import math

import lightning as L
import numpy as np
import pytest
import torch
from torch import nn

from graspnet2.baselines import (
    AntipodalConfig,
    DepthCropConfig,
    GPGConfig,
    PointCloudFeatureConfig,
    TopDownConfig,
    gqcnn_features,
    pointnetgpd_features,
    render_topdown,
    sample_antipodal,
    sample_gpg,
)
from graspnet2.baselines.antipodal import antipodal_pairs
from graspnet2.baselines.candidate_data import CandidateDataModule, CandidateDataset
from graspnet2.baselines.candidates import (
    CandidateDataConfig,
    concatenate_candidates,
    load_candidates,
    observed_cloud,
    view_candidates,
)
from graspnet2.baselines.errors import BaselineError
from graspnet2.baselines.gpg import local_frames
from graspnet2.baselines.networks import GQCNN, GQCNNConfig, PointNetClassifier, build_baseline_net
from graspnet2.baselines.planners import (
    CEMConfig,
    GQCNNPlanner,
    PointNetGPDPlanner,
    cross_entropy_search,
    fit_gmm,
    load_baseline,
    planner_from_checkpoint,
)
from graspnet2.baselines.sampling import gripper_corners
from graspnet2.baselines.training import CandidateLitModule
from graspnet2.eval.errors import EvaluationError
from graspnet2.eval.grasp_planner import PlannerInput, call_planner
from graspnet2.eval.judges.analytic import GraspCheck, Outcome
from graspnet2.geometry.approach import CloudIndex, collides
from graspnet2.geometry.grasp import GraspBatch
from graspnet2.geometry.grasp_set import GraspSet
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.geometry.normals import oriented_normals
from graspnet2.lit.errors import LitConfigError
from tests.conftest import random_rotation
from tests.import_probe import packages_loaded_by, probe_group

GRIPPER = GripperSpec()
PX = 0.002


def _grid(x0, x1, y0, y1, step):
    xs = np.arange(x0, x1 + 1e-9, step)
    ys = np.arange(y0, y1 + 1e-9, step)
    return np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)


def box_on_ground(half=(0.015, 0.04), height=0.04, step=0.003) -> np.ndarray:
    """Ground (+-0.1 m, z = 0) without the box footprint, the box top and its four sides."""
    hx, hy = half
    g = _grid(-0.1, 0.1, -0.1, 0.1, step)
    g = g[(np.abs(g[:, 0]) > hx) | (np.abs(g[:, 1]) > hy)]
    parts = [np.column_stack([g, np.zeros(len(g))])]
    top = _grid(-hx, hx, -hy, hy, step)
    parts.append(np.column_stack([top, np.full(len(top), height)]))
    zs = np.arange(step, height, step)
    for sx in (-hx, hx):
        ys = np.arange(-hy, hy + 1e-9, step)
        yy, zz = np.meshgrid(ys, zs)
        parts.append(np.column_stack([np.full(yy.size, sx), yy.ravel(), zz.ravel()]))
    for sy in (-hy, hy):
        xs = np.arange(-hx, hx + 1e-9, step)
        xx, zz = np.meshgrid(xs, zs)
        parts.append(np.column_stack([xx.ravel(), np.full(xx.size, sy), zz.ravel()]))
    return np.concatenate(parts)


@pytest.fixture(scope="module")
def cloud() -> np.ndarray:
    return box_on_ground()


# ------------------------------------------------------------------------------- samplers
def test_normals_and_curvature_axis_of_a_cylinder() -> None:
    # a horizontal cylinder along y (radius 25 mm): normals radial, curvature axis along y
    t = np.linspace(0.2, math.pi - 0.2, 60)
    y = np.linspace(-0.04, 0.04, 40)
    tt, yy = np.meshgrid(t, y)
    pts = np.column_stack([0.025 * np.cos(tt.ravel()), yy.ravel(), 0.025 * np.sin(tt.ravel())])
    mid = np.flatnonzero(np.abs(pts[:, 1]) < 0.02)
    normals = oriented_normals(pts, np.arange(len(pts)), 12, np.array([0.0, 0.0, 1.0]))
    radial = pts.copy()
    radial[:, 1] = 0
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    assert np.min(np.sum(normals[mid] * radial[mid], axis=1)) > 0.99
    frames = local_frames(pts, normals, mid, 30)
    assert np.min(np.abs(frames.axis[:, 1])) > 0.95
    for v in (frames.normal, frames.axis, frames.binormal):
        np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-9)
    np.testing.assert_allclose(np.sum(frames.normal * frames.axis, axis=1), 0.0, atol=1e-9)


def test_gpg_frames_are_orthonormal_collision_free_and_seeded(cloud) -> None:
    cfg = GPGConfig(num_samples=40)
    c = sample_gpg(cloud, GRIPPER, cfg, np.random.default_rng(0))
    assert 0 < len(c) <= 40
    T = c.poses()
    R = T[:, :3, :3]
    np.testing.assert_allclose(
        R.transpose(0, 2, 1) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-9
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)
    np.testing.assert_allclose(T[:, :3, 2], -c.grasps.approach, atol=1e-12)
    np.testing.assert_allclose(
        T[:, :3, 3], c.grasps.points - c.grasps.depth[:, None] * c.grasps.approach
    )
    assert not collides(CloudIndex(cloud), T, GRIPPER).any()
    assert np.all(c.grasps.depth >= cfg.min_depth_m)
    assert np.all(gripper_corners(T, GRIPPER)[..., 2].min(axis=1) > cfg.ground_clearance_m)
    assert np.all((c.width >= 0) & (c.width <= GRIPPER.max_opening_m))
    again = sample_gpg(cloud, GRIPPER, cfg, np.random.default_rng(0))
    np.testing.assert_array_equal(again.poses(), T)
    other = sample_gpg(cloud, GRIPPER, cfg, np.random.default_rng(1))
    assert not np.array_equal(other.poses()[: len(T)], T[: len(other)])


def test_antipodal_pairs_lie_in_the_friction_cone_and_fit_the_opening(cloud) -> None:
    cfg = AntipodalConfig(num_samples=50)
    image = render_topdown(cloud, cfg.topdown)
    pairs = antipodal_pairs(image, GRIPPER, cfg, np.random.default_rng(0))
    assert len(pairs) > 0
    v = pairs.c2 - pairs.c1
    width = np.linalg.norm(v, axis=1)
    v /= width[:, None]
    cos = math.cos(math.atan(0.2))
    assert np.all(np.sum(pairs.n1 * -v, axis=1) >= cos - 1e-12)
    assert np.all(np.sum(pairs.n2 * v, axis=1) >= cos - 1e-12)
    assert np.all(width <= GRIPPER.max_opening_m - 2 * cfg.width_margin_m + 1e-12)
    # the 30 x 80 mm box only fits the 60 mm gripper across x
    assert np.all(np.abs(v[:, 0]) > 0.95)


def test_antipodal_grasps_are_top_down_above_the_ground_and_seeded(cloud) -> None:
    cfg = AntipodalConfig(num_samples=30)
    c, params = sample_antipodal(cloud, GRIPPER, cfg, np.random.default_rng(0))
    assert len(c) == len(params) > 0
    np.testing.assert_allclose(c.grasps.approach, np.tile([0.0, 0.0, 1.0], (len(c), 1)))
    np.testing.assert_allclose(c.grasps.opening[:, 2], 0.0, atol=1e-12)
    tips = c.grasps.points[:, 2] - c.grasps.depth
    assert np.all(tips >= cfg.ground_clearance_m - 1e-9)
    assert np.all(c.grasps.depth <= cfg.depth_offset_range_m[1] + 1e-12)
    assert np.allclose(np.abs(c.grasps.opening[:, 0]), 1.0, atol=0.05)  # across the box
    assert not collides(CloudIndex(cloud), c.poses(), GRIPPER).any()
    again, _ = sample_antipodal(cloud, GRIPPER, cfg, np.random.default_rng(0))
    np.testing.assert_array_equal(again.poses(), c.poses())


def test_config_errors() -> None:
    with pytest.raises(EvaluationError):
        GPGConfig(num_samples=0)
    with pytest.raises(EvaluationError):
        GPGConfig(offset_m=10.0)
    with pytest.raises(EvaluationError):
        AntipodalConfig(friction_coef=0.0)
    with pytest.raises(EvaluationError):
        TopDownConfig(pixel_m=0.0)
    with pytest.raises(EvaluationError):
        CEMConfig(elite_fraction=0.0)


# ------------------------------------------------------------------------------- features
def test_pointnetgpd_features_shape_range_and_rigid_invariance(cloud, rng) -> None:
    c = sample_gpg(cloud, GRIPPER, GPGConfig(num_samples=20), np.random.default_rng(0))
    cfg = PointCloudFeatureConfig(num_points=128)
    f = pointnetgpd_features(CloudIndex(cloud), c.poses(), GRIPPER, cfg, np.random.default_rng(5))
    assert f.points.shape == (len(c), 128, 3) and f.points.dtype == np.float32
    assert np.all(np.abs(f.points) <= 1.0 + 1e-5)
    assert np.all(f.count > 0)
    T = np.eye(4)
    T[:3, :3] = random_rotation(rng)
    T[:3, 3] = rng.uniform(-1, 1, 3)
    moved = cloud @ T[:3, :3].T + T[:3, 3]
    g = pointnetgpd_features(
        CloudIndex(moved), T[None] @ c.poses(), GRIPPER, cfg, np.random.default_rng(5)
    )
    np.testing.assert_array_equal(g.count, f.count)
    np.testing.assert_allclose(g.points, f.points, atol=1e-5)


def test_pointnetgpd_features_of_an_empty_region_are_zero(cloud) -> None:
    T = np.eye(4)[None].copy()
    T[0, :3, 3] = (0.0, 0.0, 0.5)  # in the air
    f = pointnetgpd_features(
        CloudIndex(cloud),
        T,
        GRIPPER,
        PointCloudFeatureConfig(num_points=16),
        np.random.default_rng(0),
    )
    assert f.count[0] == 0 and not f.points.any()


def test_depth_map_and_crops_turn_with_the_scene() -> None:
    # points on cell centres: a 90 degree turn about z and a whole-pixel shift keep the grid
    cells = _grid(-0.1 + PX / 2, 0.1 - PX / 2, -0.1 + PX / 2, 0.1 - PX / 2, PX)
    z = np.where((np.abs(cells[:, 0]) < 0.015) & (np.abs(cells[:, 1]) < 0.04), 0.04, 0.0)
    z += 0.01 * (cells[:, 0] > 0.03)  # a step, so that the crop is not symmetric
    pts = np.column_stack([cells, z])
    cfg = DepthCropConfig()
    grasps = GraspBatch.create(
        np.array([[0.0 + PX / 2, 0.004 + PX / 2, 0.04], [0.01 + PX / 2, -0.02 + PX / 2, 0.04]]),
        np.tile([0.0, 0.0, 1.0], (2, 1)),
        np.array([[1.0, 0.0, 0.0], [0.6, 0.8, 0.0]]),
        np.array([0.02, 0.03]),
    )
    f = gqcnn_features(render_topdown(pts, cfg.topdown), grasps, cfg)
    assert f.image.shape == (2, 1, 32, 32) and f.gripper_depth.shape == (2, 1)
    np.testing.assert_allclose(f.gripper_depth[:, 0], [0.4, 0.6], rtol=1e-6)
    assert f.image[0, 0, 16, 16] == pytest.approx(0.0, abs=1e-6)  # p lies on the box top
    T = np.eye(4)
    T[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = (3 * PX, -5 * PX, 0.0)
    moved_pts = pts @ T[:3, :3].T + T[:3, 3]
    g = gqcnn_features(render_topdown(moved_pts, cfg.topdown), grasps.transformed(T), cfg)
    np.testing.assert_allclose(g.image, f.image, atol=1e-5)


# ------------------------------------------------------------------------------- networks
def test_networks_map_batches_to_one_logit_each() -> None:
    net = PointNetClassifier().eval()
    pts = torch.randn(3, 64, 3)
    out = net(pts)
    assert out.shape == (3,)
    torch.testing.assert_close(net(pts[:, torch.randperm(64)]), out)  # order invariant
    cnn = GQCNN(GQCNNConfig(crop_px=32)).eval()
    assert cnn(torch.randn(2, 1, 32, 32), torch.randn(2, 1)).shape == (2,)
    with pytest.raises(ValueError):
        cnn(torch.randn(2, 1, 16, 16), torch.randn(2, 1))
    assert isinstance(build_baseline_net("gqcnn", {"fc": 32}), GQCNN)
    with pytest.raises(ValueError):
        build_baseline_net("vgn")


# ------------------------------------------------------------------------------- GMM / CEM
def test_cem_narrows_towards_high_scores() -> None:
    target = np.array([0.03, -0.02, 1.0, 0.0, 0.02])
    rng = np.random.default_rng(0)
    x0 = rng.uniform([-0.1, -0.1, -1, -1, 0], [0.1, 0.1, 1, 1, 0.04], size=(200, 5))
    scale = np.array([1.0, 1.0, 0.05, 0.05, 1.0])

    def score(x):
        return x, -np.linalg.norm((x - target) * scale, axis=1)

    rounds = cross_entropy_search(x0, score, 200, CEMConfig(iterations=3), rng)
    assert len(rounds) == 4
    dist = [float(np.median(-s)) for _, s in rounds]
    assert all(b < a for a, b in zip(dist, dist[1:], strict=False))
    assert dist[-1] < 0.5 * dist[0]


def test_gmm_finds_two_clusters() -> None:
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.normal(-1, 0.1, (200, 2)), rng.normal(2, 0.1, (100, 2))])
    gmm = fit_gmm(x, 2, rng, np.full(2, 1e-3), iterations=30)
    order = np.argsort(gmm.means[:, 0])
    np.testing.assert_allclose(gmm.means[order, 0], [-1, 2], atol=0.05)
    np.testing.assert_allclose(gmm.weights[order], [2 / 3, 1 / 3], atol=0.03)
    assert gmm.sample(10, rng).shape == (10, 2)


# ------------------------------------------------------------------------------- planners
class HighIsGood(nn.Module):
    """Scripted PointNet stand-in: prefers candidates whose points sit deep between the fingers."""

    config = None

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        return -points[..., 2].mean(dim=1) * 3.0


class DeepIsGood(nn.Module):
    """Scripted GQ-CNN stand-in: prefers deeper grasps."""

    def forward(self, image: torch.Tensor, gripper_depth: torch.Tensor) -> torch.Tensor:
        return 10.0 * gripper_depth[:, 0] - 2.0


def _check_grasp_set(grasps: GraspSet, limit: int) -> None:
    assert isinstance(grasps, GraspSet) and 0 < len(grasps) <= limit
    assert grasps.frame == "scene"
    assert np.all(np.diff(grasps.category_prob) <= 0)  # best first
    np.testing.assert_array_equal(grasps.score, grasps.category_prob)
    assert np.all((grasps.category_prob >= 0) & (grasps.category_prob <= 1))
    np.testing.assert_allclose(grasps.poses[:, :3, 2], -grasps.approach, atol=1e-12)
    np.testing.assert_allclose(
        grasps.poses[:, :3, 3], grasps.points - grasps.depth[:, None] * grasps.approach, atol=1e-12
    )


def test_pointnetgpd_planner_returns_a_sorted_grasp_set(cloud) -> None:
    planner = PointNetGPDPlanner(HighIsGood(), GRIPPER, GPGConfig(), num_samples=30)
    result = call_planner(planner, PlannerInput(cloud, seed=4))
    assert result.ok, result.error
    _check_grasp_set(result.grasps, 30)
    again = planner(PlannerInput(cloud, seed=4))
    np.testing.assert_array_equal(again.poses, result.grasps.poses)


def test_gqcnn_planner_refines_with_cem_and_returns_a_sorted_grasp_set(cloud) -> None:
    planner = GQCNNPlanner(DeepIsGood(), GRIPPER, AntipodalConfig(), num_samples=40)
    grasps = planner(PlannerInput(cloud, seed=1))
    _check_grasp_set(grasps, 40)
    np.testing.assert_allclose(grasps.approach, np.tile([0.0, 0.0, 1.0], (len(grasps), 1)))
    single = GQCNNPlanner(
        DeepIsGood(), GRIPPER, AntipodalConfig(), num_samples=40, cem=CEMConfig(iterations=0)
    )(PlannerInput(cloud, seed=1))
    # the scorer likes depth: CEM moves the samples deeper
    assert np.mean(grasps.depth) > np.mean(single.depth)
    assert len(GQCNNPlanner(DeepIsGood(), GRIPPER)(PlannerInput(cloud[cloud[:, 2] < 0.001]))) == 0


# ------------------------------------------------------------------------------- training
class StandInChecker:
    """A stand-in for the analytic judge: positive when the fingertips end above 1 cm."""

    def check(self, grasps: GraspBatch) -> GraspCheck:
        ok = (grasps.points[:, 2] - grasps.depth) > 0.01
        K = len(grasps)
        outcome = np.where(ok, Outcome.POSITIVE, Outcome.NO_FORCE_CLOSURE).astype(np.int8)
        return GraspCheck(
            np.zeros(K, bool), np.zeros(K, np.int64), ok * 1.0, ok * 1.0, np.zeros(K), outcome
        )


def test_view_candidates_from_a_sample(tmp_path) -> None:
    from graspnet2.data.synthetic import random_scene_sample

    sample = random_scene_sample(np.random.default_rng(0), num_points=3000)
    for kind in ("pointnetgpd", "gqcnn"):
        cfg = CandidateDataConfig(root=tmp_path, kind=kind, candidates_per_view=16)
        out = view_candidates(sample, cfg, GRIPPER, StandInChecker(), np.random.default_rng(0))
        assert len(out["label"]) > 0 and set(np.unique(out["label"])) <= {0.0, 1.0}
        assert out["source"].max() == 1  # label grasps are in
        keys = ("points",) if kind == "pointnetgpd" else ("image", "gripper_depth")
        assert all(len(out[k]) == len(out["label"]) for k in keys)


def test_candidate_cache_is_built_once(tmp_path, monkeypatch) -> None:
    import graspnet2.baselines.candidates as lb

    calls = []

    def fake_build(config, split, root_index=0):
        calls.append((split, root_index))
        return {
            "label": np.array([0.0, 1.0], np.float32),
            "points": np.zeros((2, 4, 3), np.float16),
            "view": np.array([0, 1], np.int32),
            "num_views": np.array(3),
        }

    monkeypatch.setattr(lb, "build_candidates", fake_build)
    monkeypatch.setattr(lb, "load_manifest", lambda root: _Manifest())
    cfg = CandidateDataConfig(root=tmp_path / "a", cache_dir=tmp_path / "cache")
    a = load_candidates(cfg, "train")
    b = load_candidates(cfg, "train")
    assert calls == [("train", 0)] and cfg.cache_path("train").is_file()
    np.testing.assert_array_equal(a["label"], b["label"])
    other = dataclasses.replace(cfg, candidates_per_view=8)
    assert other.cache_path("train") != cfg.cache_path("train")
    # a root added later is cached on its own: the first root's cache is read, not rebuilt,
    # under the key a single-root config had before caches were per root (format 1)
    more = dataclasses.replace(cfg, extra_roots=(tmp_path / "b",))
    assert more.cache_path("train", 0) == cfg.cache_path("train")
    assert cfg.cache_key("train") == _single_root_key_before(cfg, "train")
    both = load_candidates(more, "train")
    assert calls == [("train", 0), ("train", 1)]
    assert more.cache_paths("train")[1].is_file()
    np.testing.assert_array_equal(both["view"], [0, 1, 3, 4])  # the second root's views follow
    assert int(both["num_views"]) == 6 and len(both["points"]) == 4


def _single_root_key_before(config: CandidateDataConfig, split: str) -> str:
    """The cache key as it was computed before the caches were per root (one root)."""
    import hashlib
    import json

    from graspnet2.baselines.candidates import CACHE_FORMAT
    from graspnet2.plain import to_plain

    data = {
        "format": CACHE_FORMAT,
        "split": split,
        "roots": [str(config.root.resolve())],
        "kind": config.kind,
        "views": getattr(config.max_views, split),
        "per_view": config.candidates_per_view,
        "labels": config.include_label_grasps,
        "sampler": to_plain(config.sampler),
        "features": to_plain(config.features),
        "seed": config.seed,
    }
    return hashlib.sha1(json.dumps(data, sort_keys=True).encode()).hexdigest()[:12]


class _Manifest:
    """A dataset manifest with views in every split (load_candidates skips empty splits)."""

    def num_samples(self, split: str) -> int:
        return 1


def test_a_root_without_the_split_is_skipped_and_keeps_the_others_keys(
    tmp_path, monkeypatch
) -> None:
    import graspnet2.baselines.candidates as lb

    built = []

    def fake_build(config, split, root_index=0):
        built.append(root_index)
        return {"label": np.ones(1, np.float32), "view": np.zeros(1, np.int32)}

    class _NoVal:
        def __init__(self, root):
            self.root = root

        def num_samples(self, split: str) -> int:  # root "a" has no validation views
            return 0 if (split == "val" and self.root.name == "a") else 1

    monkeypatch.setattr(lb, "build_candidates", fake_build)
    monkeypatch.setattr(lb, "load_manifest", _NoVal)
    cfg = CandidateDataConfig(
        root=tmp_path / "a", extra_roots=(tmp_path / "b",), cache_dir=tmp_path / "cache"
    )
    load_candidates(cfg, "val")
    assert built == [1]  # root b, still as the second root (its key and random stream)
    assert cfg.cache_paths("val")[1].is_file() and not cfg.cache_paths("val")[0].exists()
    monkeypatch.setattr(
        lb, "load_manifest", lambda root: type("M", (), {"num_samples": lambda s, x: 0})()
    )
    with pytest.raises(LitConfigError, match="no test views"):
        load_candidates(cfg, "test")


def test_concatenated_candidates_must_share_gripper_and_features() -> None:
    part = {
        "label": np.zeros(2, np.float32),
        "view": np.zeros(2, np.int32),
        "gripper": np.array('{"width": 0.08}'),
        "features": np.array('{"num_points": 512}'),
    }
    other = {**part, "gripper": np.array('{"width": 0.1}')}
    with pytest.raises(LitConfigError, match="gripper"):
        concatenate_candidates([part, other])
    joined = concatenate_candidates([part, part])
    assert len(joined["label"]) == 4 and str(joined["gripper"]) == '{"width": 0.08}'
    np.testing.assert_array_equal(joined["view"], [0, 0, 1, 1])


def _separable(rng: np.random.Generator, n: int = 256, p: int = 32) -> dict[str, np.ndarray]:
    label = (rng.random(n) < 0.3).astype(np.float32)
    pts = rng.uniform(-1, 1, (n, p, 3)).astype(np.float32)
    pts[label > 0, :, 2] *= 0.2  # positives: flat between the fingers
    return {"points": pts, "label": label}


def test_a_few_training_steps_lower_the_loss_and_the_checkpoint_builds_a_planner(
    tmp_path, cloud
) -> None:
    torch.manual_seed(0)
    arrays = _separable(np.random.default_rng(0))
    cfg = CandidateDataConfig(
        root=tmp_path,
        kind="pointnetgpd",
        batch_size=32,
        max_views={"train": 1, "val": 1, "test": 0},
    )
    dm = CandidateDataModule(cfg)
    dm.data = {
        "train": CandidateDataset(arrays, "pointnetgpd"),
        "val": CandidateDataset(arrays, "pointnetgpd"),
    }
    dm.gripper = GRIPPER.to_dict()
    net = PointNetClassifier()
    module = CandidateLitModule(net, optimizer={"name": "adam", "lr": 3e-3, "weight_decay": 0.0})
    batch = dm.data["train"].__getitems__(list(range(256)))
    with torch.no_grad():
        module.eval()
        before = float(module._loss(module(batch), batch["label"]))
    module.train()
    trainer = L.Trainer(
        max_steps=40,
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        num_sanity_val_steps=0,
        limit_val_batches=2,
    )
    trainer.fit(module, datamodule=dm)
    with torch.no_grad():
        module.eval()
        after = float(module._loss(module(batch), batch["label"]))
    assert after < 0.7 * before
    assert "val/ap" in trainer.callback_metrics
    path = tmp_path / "pointnetgpd.ckpt"
    trainer.save_checkpoint(path)
    net2, spec = load_baseline(path, "pointnetgpd")
    assert spec["gripper"] == GRIPPER.to_dict()
    module.net.eval()
    torch.testing.assert_close(net2(batch["points"][:4]), module.net(batch["points"][:4]))
    planner = planner_from_checkpoint(path, num_samples=10)
    assert isinstance(planner, PointNetGPDPlanner)
    _check_grasp_set(planner(PlannerInput(cloud, seed=0)), 10)
    with pytest.raises(EvaluationError):
        GQCNNPlanner.from_checkpoint(path)


@probe_group
def test_baseline_networks_and_planners_do_not_import_lightning() -> None:
    modules = ["graspnet2.baselines.networks", "graspnet2.baselines.planners"]
    forbidden = {"lightning", "hydra", "pybullet"}
    assert not (forbidden & packages_loaded_by(modules, forbidden))


def test_every_baseline_kind_has_a_network_and_a_planner_config() -> None:
    from omegaconf import OmegaConf

    from graspnet2.baselines import BASELINE_KINDS
    from graspnet2.baselines.networks import BASELINE_NETS
    from graspnet2.pipelines.paths import CONFIG_DIR

    assert set(BASELINE_KINDS) == set(BASELINE_NETS)
    for kind in BASELINE_KINDS:
        node = OmegaConf.load(CONFIG_DIR / "grasp_planner" / f"{kind}.yaml")
        assert node._target_.endswith("Planner.from_checkpoint") and node._partial_


class _Proposer:
    """A stand-in network planner: 10 grasps above the sample's first points, best first."""

    def __init__(self) -> None:
        self.calls: list[np.ndarray] = []

    def __call__(self, observation: PlannerInput) -> GraspSet:
        self.calls.append(observation.points_scene)
        p = observation.points_scene[:10] + np.array([0.0, 0.0, 0.02])
        n = np.tile([0.0, 0.0, 1.0], (10, 1))
        r = np.tile([1.0, 0.0, 0.0], (10, 1))
        return GraspSet.create(p, n, r, 0.01, 0.05, score=np.linspace(1.0, 0.1, 10))


def test_view_candidates_can_be_the_networks_first_proposals(tmp_path) -> None:
    from graspnet2.data.synthetic import random_scene_sample

    sample = random_scene_sample(np.random.default_rng(0), num_points=3000)
    cfg = CandidateDataConfig(root=tmp_path, proposals_top_k=4, include_label_grasps=False)
    proposer = _Proposer()
    out = view_candidates(
        sample, cfg, GRIPPER, StandInChecker(), np.random.default_rng(0), proposer
    )
    # the proposer saw the observed cloud, and its first 4 grasps are the candidates
    assert len(proposer.calls) == 1
    np.testing.assert_array_equal(proposer.calls[0], observed_cloud(sample))
    assert len(out["label"]) == 4 and out["points"].shape[0] == 4
    assert (out["source"] == 0).all()
    first = proposer(PlannerInput(proposer.calls[0])).first(4)
    expected = StandInChecker().check(first.grasp_batch())
    np.testing.assert_array_equal(out["label"], expected.positive.astype(np.float32))
    np.testing.assert_allclose(out["rank_key"], first.score, rtol=1e-6)  # the network's key


def test_proposal_candidates_are_cached_apart_and_pointnetgpd_only(tmp_path) -> None:
    ckpt = tmp_path / "net.ckpt"
    ckpt.write_bytes(b"weights a")
    base = CandidateDataConfig(root=tmp_path)
    with_net = dataclasses.replace(base, proposals=ckpt).cache_key("train")
    assert with_net != base.cache_key("train")
    ckpt.write_bytes(b"weights b")  # other weights under the same name: other candidates
    assert dataclasses.replace(base, proposals=ckpt).cache_key("train") != with_net
    with pytest.raises(LitConfigError, match="proposals"):
        CandidateDataConfig(root=tmp_path, kind="gqcnn", proposals=ckpt)


def test_pointnetgpd_features_with_context_see_past_the_fingers(cloud, rng) -> None:
    # fingertips 6 cm above the 4 cm box: its closing region (4.5 cm up from the tips) holds
    # nothing, the box grown by 2 cm reaches the box top; the grown box's points are
    # normalised to it (within [-1, 1])
    index = CloudIndex(cloud)
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 0.1]
    bare = pointnetgpd_features(index, T[None], GRIPPER, PointCloudFeatureConfig(), rng)
    grown = pointnetgpd_features(
        index, T[None], GRIPPER, PointCloudFeatureConfig(context_m=0.02), rng
    )
    assert bare.count[0] == 0 and grown.count[0] > 0
    assert np.abs(grown.points).max() <= 1.0 + 1e-6
    with pytest.raises(BaselineError, match="context_m"):
        PointCloudFeatureConfig(context_m=-0.01)
