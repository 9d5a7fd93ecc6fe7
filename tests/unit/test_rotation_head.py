"""The rotation-bin head: K bin logits instead of a regressed r, decoded to the most likely
bin's centre in the predicted normal's tangent frame, trained multi-label on the valid bins."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from graspnet2.data.rotation_bins import bin_masks, bin_of
from graspnet2.geometry.tangent import angles_about, tangent_frames
from graspnet2.losses import LossConfig
from graspnet2.losses.errors import LossConfigError, LossInputError
from graspnet2.losses.multi_mask import multi_mask_loss, rotation_bins_term
from graspnet2.nn import GraspNet, GraspNetConfig
from graspnet2.nn.heads import bin_centre_openings, tangent_frames_torch

REPO = Path(__file__).resolve().parents[2]


def _bins_config(k: int = 12) -> GraspNetConfig:
    tiny = GraspNetConfig.from_yaml(REPO / "conf" / "model" / "tiny.yaml")
    return dataclasses.replace(tiny, head=dataclasses.replace(tiny.head, rotation_bins=k))


def test_the_torch_frame_is_the_labels_frame() -> None:
    rng = np.random.default_rng(0)
    n = rng.normal(size=(300, 3))
    n[:3] = [[1, 0, 0], [0.95, 0.3, 0.0], [0, 0, 1]]
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    e1, e2 = tangent_frames(n)
    t1, t2 = tangent_frames_torch(torch.from_numpy(n))
    np.testing.assert_allclose(t1.numpy(), e1, atol=1e-12)
    np.testing.assert_allclose(t2.numpy(), e2, atol=1e-12)
    # a decoded bin is that bin again in numpy
    bins = torch.from_numpy(rng.integers(0, 12, 300))
    r = bin_centre_openings(torch.from_numpy(n), bins, 12).numpy()
    np.testing.assert_array_equal(bin_of(angles_about(n, r), 12), bins.numpy())


def test_the_bin_head_outputs_logits_and_a_valid_opening() -> None:
    torch.manual_seed(0)
    config = _bins_config(12)
    assert GraspNetConfig.from_plain(config.to_dict()) == config  # recorded in checkpoints
    net = GraspNet(config).eval()
    points = (torch.rand(2, 512, 3) - 0.5) * torch.tensor([1.8, 1.8, 0.5])
    with torch.no_grad():
        out = net(points)
    assert out.rotation_bin_logits is not None and tuple(out.rotation_bin_logits.shape) == (
        2,
        512,
        12,
    )
    r, n = out.rotation, out.normal
    torch.testing.assert_close(r.norm(dim=-1), torch.ones(2, 512), atol=1e-5, rtol=0)
    torch.testing.assert_close((r * n).sum(-1), torch.zeros(2, 512), atol=1e-5, rtol=0)
    expected = bin_centre_openings(n, out.rotation_bin_logits.argmax(-1), 12)
    torch.testing.assert_close(r, expected)
    torch.testing.assert_close(out.rotation_projected, r)
    # the paper's head regresses r and has no logits
    plain = GraspNet(GraspNetConfig.from_yaml(REPO / "conf" / "model" / "tiny.yaml")).eval()
    with torch.no_grad():
        assert plain(points).rotation_bin_logits is None


def _labels(n: int, rng):
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    e1, e2 = tangent_frames(normals)
    phi = rng.uniform(0, np.pi, n)
    openings = np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2
    labels = np.zeros((1, n, 8), np.float32)
    labels[0, :, 0:3], labels[0, :, 3:6] = normals, openings
    masks = np.zeros((1, n, 4), np.float32)
    masks[0, : n // 2, 1] = 1  # half the points carry a rotation label
    sets = np.where(masks[0, :, 1] > 0, np.uint64(1 | (1 << 12)), np.uint64(0)).astype(np.uint64)
    bins = bin_masks(normals, openings, sets, masks[0, :, 1] > 0, 36, 12)
    return torch.from_numpy(labels), torch.from_numpy(masks), torch.from_numpy(bins)[None]


class _Output:
    def __init__(self, n: int, logits: torch.Tensor) -> None:
        self.score = torch.zeros(1, n)
        self.category_logits = torch.zeros(1, n, 2)
        self.normal = torch.zeros(1, n, 3)
        self.normal[..., 2] = 1
        self.rotation = torch.zeros(1, n, 3)
        self.rotation[..., 0] = 1
        self.rotation_bin_logits = logits


def test_the_loss_is_multi_label_over_the_valid_bins() -> None:
    rng = np.random.default_rng(1)
    labels, masks, bins = _labels(64, rng)
    bits = torch.arange(12)
    targets = ((bins[..., None] >> bits) & 1).float()
    assert torch.all(targets[0, :32].sum(-1) == 2) and torch.all(targets[0, 32:] == 0)
    right = _Output(64, 20 * (2 * targets - 1))  # confident on every valid bin, off elsewhere
    wrong = _Output(64, -20 * (2 * targets - 1))
    only = LossConfig(weights=(0.0, 0.0, 0.0, 1.0))
    good = multi_mask_loss(right, labels, masks, only, bins)
    bad = multi_mask_loss(wrong, labels, masks, only, bins)
    assert float(good.rotation) < 1e-6 < 1.0 < float(bad.rotation)
    # the unlabelled half does not count: changing its logits changes nothing
    noisy = right.rotation_bin_logits.clone()
    noisy[0, 32:] = torch.randn(32, 12)
    again = multi_mask_loss(_Output(64, noisy), labels, masks, only, bins)
    torch.testing.assert_close(again.rotation, good.rotation)
    per_point = rotation_bins_term(right.rotation_bin_logits, bins)
    assert tuple(per_point.shape) == (1, 64)
    with pytest.raises(LossInputError, match="preprocess.rotation_bins"):
        multi_mask_loss(right, labels, masks, only)


def test_the_valid_mass_loss_wants_any_valid_bin_on_top() -> None:
    """``rotation_bins_loss="valid_mass"``: -log of the softmax mass on the valid bins. One
    valid bin far ahead is enough (either of two), a wrong bin on top costs, unlabelled points
    give 0 (not NaN) whatever their logits, and gradients stay finite."""
    rng = np.random.default_rng(1)
    labels, masks, bins = _labels(64, rng)
    bits = torch.arange(12)
    targets = ((bins[..., None] >> bits) & 1).float()
    first_valid = torch.nn.functional.one_hot(targets.argmax(-1), 12).float()
    only = LossConfig(weights=(0.0, 0.0, 0.0, 1.0), rotation_bins_loss="valid_mass")
    one_ahead = _Output(64, 20 * first_valid)  # one of the two valid bins on top, alone
    wrong = _Output(64, 20 * (1 - targets))  # every invalid bin ahead
    good = multi_mask_loss(one_ahead, labels, masks, only, bins)
    bad = multi_mask_loss(wrong, labels, masks, only, bins)
    assert float(good.rotation) < 1e-6 < 10.0 < float(bad.rotation)
    logits = torch.randn(1, 64, 12, requires_grad=True)
    loss = multi_mask_loss(_Output(64, logits), labels, masks, only, bins)
    loss.total.backward()
    assert torch.isfinite(loss.total) and torch.isfinite(logits.grad).all()
    assert torch.all(logits.grad[0, 32:] == 0)  # the unlabelled half does not count
    with pytest.raises(LossConfigError, match="rotation_bins_loss"):
        LossConfig(rotation_bins_loss="softmax")


def bin_batch(n: int):
    """A collated batch of ``n`` synthetic 256-point views with 12-bin rotation targets."""
    from graspnet2.data.datamodule import collate_scenes
    from graspnet2.data.synthetic import random_scene_sample
    from graspnet2.data.transforms import PreprocessConfig, preprocess, sample_rng

    rng = np.random.default_rng(0)
    config = PreprocessConfig(num_points=256, rotation_bins=12)
    samples = [
        preprocess(
            random_scene_sample(rng, scene_id=f"s{i:08d}", num_points=256),
            config,
            sample_rng(0, f"s{i:08d}_00"),
            train=False,
        )
        for i in range(n)
    ]
    return collate_scenes(samples)


def test_a_bin_head_trains_through_the_lightning_module() -> None:
    from graspnet2.lit import GraspLitModule, OptimizerConfig

    torch.manual_seed(0)
    batch = bin_batch(2)
    assert batch.rotation_bins is not None and int((batch.rotation_bins != 0).sum()) > 0
    module = GraspLitModule(
        GraspNet(_bins_config(12)), optimizer=OptimizerConfig(name="adam", lr=3e-3)
    )
    optimizer = torch.optim.Adam(module.parameters(), lr=3e-3)
    module.train()
    first = float(module.model_step(batch)[1].rotation)
    for _ in range(100):
        optimizer.zero_grad()
        loss = module.model_step(batch)[1]
        loss.total.backward()
        optimizer.step()
    assert float(module.model_step(batch)[1].rotation) < 0.6 * first


def test_model_bins_is_the_bin_head_and_the_data_follow_it() -> None:
    from hydra import compose, initialize_config_dir

    from graspnet2.pipelines.paths import CONFIG_DIR
    from graspnet2.pipelines.train import build_module

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        bins = compose("train", ["model=bins"])
        paper = compose("train", ["model=paper"])
    assert bins.data.config.preprocess.rotation_bins == 12
    assert paper.data.config.preprocess.rotation_bins is None
    assert build_module(bins).net.config.head.rotation_bins == 12
    assert build_module(paper).net.config.head.rotation_bins is None


def test_rotation_validity_counts_predictions_in_a_valid_bin() -> None:
    from graspnet2.lit.metrics import GraspMetrics, rotation_validity

    rng = np.random.default_rng(4)
    labels, masks, bins = _labels(64, rng)  # valid: the label r's bin and the one 60 deg on
    n = labels[..., 0:3].double()
    r = labels[..., 3:6].double()
    valid, counted = rotation_validity(r, labels.double(), bins, 12)
    assert torch.all(valid[counted] == 1) and int(counted.sum()) == 32
    e1, e2 = tangent_frames_torch(n)
    phi = torch.atan2((r * e2).sum(-1), (r * e1).sum(-1))
    turned = (
        torch.cos(phi + math.pi / 2)[..., None] * e1 + torch.sin(phi + math.pi / 2)[..., None] * e2
    )
    assert torch.all(rotation_validity(turned, labels.double(), bins, 12)[0][counted] == 0)
    sixty = (
        torch.cos(phi + math.pi / 3)[..., None] * e1 + torch.sin(phi + math.pi / 3)[..., None] * e2
    )
    assert torch.all(rotation_validity(sixty, labels.double(), bins, 12)[0][counted] == 1)
    metrics = GraspMetrics()
    out = _Output(64, torch.zeros(1, 64, 12))
    out.rotation_projected = torch.where(
        (torch.arange(64) % 2 == 0)[None, :, None], r.float(), turned.float()
    )
    metrics.update(out, labels, masks, bins, 12)
    assert float(metrics.compute()["rotation_valid"]) == pytest.approx(0.5)
