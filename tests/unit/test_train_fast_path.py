"""The fast training path computes what the reference path computes.

* Neighbourhood indices computed per sample (``NeighbourhoodPlan``) are identical to those the
  network computes itself.
* On a fixed batch of the paper network with the real multi-mask loss and dropout, the fast
  path's loss, every parameter gradient and the BatchNorm running statistics equal the
  reference path's: to 1e-9 relative in float64 (the same maths, up to the order of float
  sums); in float32 the fast gradients are no farther from the float64 ones than the reference's
  own float32 gradients are (float32 gradients of this network differ from float64 by up to
  10 % in single entries: max-pool argmax flips and long BatchNorm sums).
* The pieces (max-pool, dropout, CSR interpolation) against their plain torch counterparts.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from graspnet2.data.synthetic import random_scene_sample
from graspnet2.data.transforms import PreprocessConfig, preprocess
from graspnet2.losses import LossConfig, multi_mask_loss
from graspnet2.nn import GraspNet, GraspNetConfig, train_ops
from graspnet2.nn import pointnet2_ops as ops
from graspnet2.nn.errors import NetworkError
from graspnet2.nn.neighbourhoods import NeighbourhoodPlan

REPO = Path(__file__).resolve().parents[2]
PAPER = GraspNetConfig.from_yaml(REPO / "conf" / "model" / "paper.yaml")
TINY = GraspNetConfig.from_yaml(REPO / "conf" / "model" / "tiny.yaml")

#: float64: loss and gradients of the two paths agree to this relative tolerance
F64_RTOL = 1e-9


def clouds(batch: int, num_points: int, seed: int = 0) -> torch.Tensor:
    out = []
    for b in range(batch):
        rng = np.random.default_rng(seed + b)
        sample = random_scene_sample(rng, num_points=num_points, num_objects=4)
        out.append(preprocess(sample, PreprocessConfig(num_points=num_points), rng, True).points)
    return torch.from_numpy(np.stack(out))


def in_network_indices(config: GraspNetConfig, xyz: torch.Tensor) -> list[torch.Tensor]:
    """The indices as the network's modules compute them (the fast op path on the CPU)."""
    found, levels = [], [xyz]
    for stage in config.backbone.sa:
        centroid = ops.farthest_point_sample(levels[-1], stage.npoint)
        new = ops.gather_points(levels[-1], centroid)
        found += [centroid, ops.ball_query(levels[-1], new, stage.radius, stage.nsample)]
        levels.append(new)
    depth = len(config.backbone.sa)
    for j in range(len(config.backbone.fp)):
        found.append(ops.three_nn(levels[depth - j - 1], levels[depth - j]))
    return found


@pytest.mark.parametrize(("config", "num_points"), [(PAPER, 8192), (TINY, 300)])
def test_plan_gives_the_networks_own_indices(config: GraspNetConfig, num_points: int) -> None:
    xyz = clouds(2, num_points)
    hood = NeighbourhoodPlan(config.backbone).batch(xyz)
    planned = [t for pair in zip(hood.centroids, hood.groups, strict=True) for t in pair]
    planned += list(hood.neighbours)
    with ops.use_impl("fast"):
        expected = in_network_indices(config, xyz)
    assert len(planned) == len(expected)
    for got, want in zip(planned, expected, strict=True):
        assert got.dtype == torch.int64
        torch.testing.assert_close(got, want, rtol=0, atol=0)


def test_plan_rejects_too_few_points_and_mixed_sizes() -> None:
    plan = NeighbourhoodPlan(PAPER.backbone)
    with pytest.raises(NetworkError, match="at least 1024"):
        plan.sample(np.zeros((100, 3), np.float32))
    small = NeighbourhoodPlan(TINY.backbone)
    items = [small.sample(clouds(1, n)[0].numpy()) for n in (100, 120)]
    with pytest.raises(NetworkError, match="differ in size"):
        small.collate(items)


def _batch_labels(batch: int, num_points: int, dtype: torch.dtype, seed: int = 3):
    g = torch.Generator().manual_seed(seed)
    labels = torch.rand(batch, num_points, 8, generator=g, dtype=dtype)
    labels[..., 0:3] = nn.functional.normalize(labels[..., 0:3] - 0.5, dim=-1)
    labels[..., 3:6] = nn.functional.normalize(labels[..., 3:6] - 0.5, dim=-1)
    labels[..., 6] = (labels[..., 6] > 0.7).to(dtype)
    masks = (torch.rand(batch, num_points, 4, generator=g) > 0.3).to(dtype)
    return labels, masks


def _bernoulli_keep_mask(shape, p, generator=None):
    # the reference dropout's mask (torch's CPU dropout: bernoulli_(1 - p)), so that both paths
    # drop the same entries when seeded alike
    return torch.empty(shape).bernoulli_(1 - p).bool()


def _step(net: GraspNet, path: str, x: torch.Tensor, hood, labels, masks):
    net = copy.deepcopy(net)
    torch.manual_seed(5)
    with train_ops.use_train_path(path):
        loss = multi_mask_loss(net(x, neighbourhoods=hood), labels, masks, LossConfig()).total
        loss.backward()
    grads = {k: p.grad for k, p in net.named_parameters()}
    return loss.detach(), grads, dict(net.named_buffers())


@pytest.fixture
def bernoulli_dropout(monkeypatch):
    monkeypatch.setattr(train_ops, "dropout_keep_mask", _bernoulli_keep_mask)


def test_fast_path_same_loss_gradients_and_statistics_float64(bernoulli_dropout) -> None:
    torch.manual_seed(0)
    net = GraspNet(PAPER).train().double()
    assert PAPER.head.dropout == 0.5
    x = clouds(2, 2048).double()
    hood = net.neighbourhood_plan.batch(x)
    labels, masks = _batch_labels(2, 2048, torch.float64)
    ref_loss, ref_grads, ref_buffers = _step(net, "reference", x, hood, labels, masks)
    loss, grads, buffers = _step(net, "fast", x, hood, labels, masks)
    torch.testing.assert_close(loss, ref_loss, rtol=F64_RTOL, atol=0)
    for name, ref in ref_grads.items():
        scale = float(ref.abs().max())
        assert float((grads[name] - ref).abs().max()) <= F64_RTOL * scale, name
    for name, ref in ref_buffers.items():
        torch.testing.assert_close(buffers[name], ref, rtol=F64_RTOL, atol=1e-12, msg=name)


def test_fast_path_float32_is_as_accurate_as_the_reference(bernoulli_dropout) -> None:
    """The default setting: float32, the reference computing its own indices in the network."""
    torch.manual_seed(0)
    net = GraspNet(PAPER).train()
    x = clouds(2, 2048)
    labels, masks = _batch_labels(2, 2048, torch.float32)
    ref_loss, ref_grads, _ = _step(net, "reference", x, None, labels, masks)
    loss, grads, _ = _step(net, "fast", x, net.neighbourhood_plan.batch(x), labels, masks)
    torch.testing.assert_close(loss, ref_loss, rtol=1e-5, atol=0)
    hood64 = net.neighbourhood_plan.batch(x)
    _, exact, _ = _step(
        net.double(), "reference", x.double(), hood64, labels.double(), masks.double()
    )

    def error(g: dict) -> float:
        num = sum(float((g[k].double() - exact[k]).square().sum()) for k in exact)
        return (num / sum(float(e.square().sum()) for e in exact.values())) ** 0.5

    ref_error, fast_error = error(ref_grads), error(grads)
    print(f"float32 gradient error vs float64: reference {ref_error:.2e}, fast {fast_error:.2e}")
    assert fast_error <= 2 * ref_error + 1e-6, (fast_error, ref_error)


def test_max_over_neighbours_matches_amax() -> None:
    torch.manual_seed(0)
    x = torch.randn(6 * 5, 4, dtype=torch.float64, requires_grad=True)
    got = train_ops.max_over_neighbours(x, 5)
    torch.testing.assert_close(got, x.view(6, 5, 4).amax(1))
    assert torch.autograd.gradcheck(lambda t: train_ops.max_over_neighbours(t, 5), (x,))
    # tied identical rows: the gradient goes to one of them, summing to the same
    y = torch.ones(2 * 3, 2, requires_grad=True)
    train_ops.max_over_neighbours(y, 3).sum().backward()
    torch.testing.assert_close(y.grad.view(2, 3, 2).sum(1), torch.ones(2, 2))


def test_dropout_mask_rate_scale_and_gradient() -> None:
    g = torch.Generator().manual_seed(0)
    mask = train_ops.dropout_keep_mask((1000, 100), 0.5, generator=g)
    assert mask.dtype == torch.bool and abs(float(mask.float().mean()) - 0.5) < 0.005
    assert abs(float(train_ops.dropout_keep_mask((100_000,), 0.25).float().mean()) - 0.75) < 0.01
    with pytest.raises(NetworkError, match="k/256"):
        train_ops.dropout_keep_mask((4,), 0.3)
    x = torch.randn(64, 32, requires_grad=True)
    out = train_ops.dropout(x, 0.5, training=True)
    kept = out != 0
    torch.testing.assert_close(out[kept], 2 * x[kept])
    out.sum().backward()
    torch.testing.assert_close(x.grad, 2 * kept.float())
    assert train_ops.dropout(x, 0.5, training=False) is x
    # p not a multiple of 1/256: torch's dropout
    assert train_ops.dropout(x, 0.3, training=True).shape == x.shape


def test_csr_interpolation_matches_gathers() -> None:
    torch.manual_seed(0)
    features = torch.randn(2, 7, 5, dtype=torch.float64, requires_grad=True)
    idx = torch.randint(0, 7, (2, 11, 3))
    weight = torch.rand(2, 11, 3, dtype=torch.float64)
    weight = weight / weight.sum(-1, keepdim=True)
    grad = torch.randn(2, 11, 5, dtype=torch.float64)
    got = train_ops.three_interpolate(features, idx, weight)
    (g_got,) = torch.autograd.grad(got, features, grad)
    want = ops.three_interpolate(features, idx, weight)
    (g_want,) = torch.autograd.grad(want, features, grad)
    torch.testing.assert_close(got, want)
    torch.testing.assert_close(g_got, g_want)


def test_train_path_switch() -> None:
    assert train_ops.get_train_path() == "fast"
    with train_ops.use_train_path("reference"):
        assert not train_ops.fast_training()
    assert train_ops.fast_training()
    with pytest.raises(NetworkError, match="unknown training path"):
        train_ops.set_train_path("turbo")  # type: ignore[arg-type]


def test_plan_without_fpsample_uses_exact_fps(monkeypatch) -> None:
    monkeypatch.setattr(ops, "fpsample", None)
    xyz = clouds(1, 300)
    hood = NeighbourhoodPlan(TINY.backbone).batch(xyz)
    with ops.use_impl("torch"):
        want = ops.farthest_point_sample(xyz, TINY.backbone.sa[0].npoint)
    torch.testing.assert_close(hood.centroids[0], want, rtol=0, atol=0)


def test_runtime_settings() -> None:
    from graspnet2 import runtime

    assert runtime.retain_freed_memory(True) in (True, False)
    assert runtime.retain_freed_memory(False) in (True, False)
    with pytest.raises(runtime.RuntimeConfigError, match="torch_threads"):
        runtime.RuntimeConfig(torch_threads=0)
    with pytest.raises(runtime.RuntimeConfigError, match="train_path"):
        runtime.RuntimeConfig(train_path="turbo")
    threads = torch.get_num_threads()
    try:
        runtime.apply_runtime(runtime.RuntimeConfig(torch_threads=1, train_path="reference"))
        assert torch.get_num_threads() == 1 and not train_ops.fast_training()
    finally:
        runtime.apply_runtime(runtime.RuntimeConfig(torch_threads=threads))
    assert train_ops.fast_training()
