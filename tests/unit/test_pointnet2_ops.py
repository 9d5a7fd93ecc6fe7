"""PointNet++ ops: the fast CPU path against the pure-torch reference, and the ops' contracts."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from graspnet2.nn import OpsError
from graspnet2.nn import pointnet2_ops as ops


def cloud(batch: int, n: int, seed: int, dtype=torch.float64) -> torch.Tensor:
    """Points spread like a scaled tote scene: 1.8 x 1.8 x 0.5 units."""
    g = torch.Generator().manual_seed(seed)
    extent = torch.tensor([1.8, 1.8, 0.5], dtype=dtype)
    return (torch.rand(batch, n, 3, generator=g, dtype=dtype) - 0.5) * extent


def brute_ball_query(xyz: np.ndarray, centroids: np.ndarray, radius: float, k: int) -> list:
    """The contract, written out: per centroid the sorted set of the k nearest within r, or
    the nearest point when none is within r; returned as sets per (b, s)."""
    out = []
    for b in range(xyz.shape[0]):
        d = np.linalg.norm(centroids[b][:, None] - xyz[b][None], axis=-1)
        rows = []
        for s in range(d.shape[0]):
            order = np.argsort(d[s], kind="stable")
            inside = [j for j in order[:k] if d[s, j] < radius]
            rows.append(set(inside) if inside else {int(order[0])})
        out.append(rows)
    return out


def centroids_of(xyz: torch.Tensor, s: int) -> torch.Tensor:
    return ops.gather_points(xyz, ops.farthest_point_sample(xyz, s, impl="torch"))


# ------------------------------------------------------------------------------------------
# Ball query


@pytest.mark.parametrize(("radius", "nsample"), [(0.1, 32), (0.3, 16), (0.02, 8), (5.0, 64)])
def test_ball_query_paths_agree_exactly(radius: float, nsample: int) -> None:
    xyz = cloud(2, 2048, seed=1)
    c = centroids_of(xyz, 128)
    fast = ops.ball_query(xyz, c, radius, nsample, impl="fast")
    ref = ops.ball_query(xyz, c, radius, nsample, impl="torch")
    assert fast.dtype == ref.dtype == torch.int64
    assert fast.shape == ref.shape == (2, 128, nsample)
    assert torch.equal(fast, ref)


def test_ball_query_float32_agrees_up_to_boundary_rounding() -> None:
    xyz = cloud(2, 4096, seed=2, dtype=torch.float32)
    c = centroids_of(xyz, 256)
    fast = ops.ball_query(xyz, c, 0.1, 32, impl="fast")
    ref = ops.ball_query(xyz, c, 0.1, 32, impl="torch")
    assert (fast != ref).float().mean().item() < 1e-3


def test_ball_query_matches_the_written_contract() -> None:
    xyz = cloud(2, 600, seed=3)
    far = torch.tensor([[[10.0, 10.0, 10.0]], [[-5.0, 0.0, 0.0]]], dtype=torch.float64)
    c = torch.cat([centroids_of(xyz, 40), far], dim=1)  # two centroids with no neighbour
    radius, k = 0.15, 12
    expected = brute_ball_query(xyz.numpy(), c.numpy(), radius, k)
    for impl in ("fast", "torch"):
        idx = ops.ball_query(xyz, c, radius, k, impl=impl)
        d = torch.linalg.norm(ops.group_points(xyz, idx) - c.unsqueeze(2), dim=-1)
        for b in range(2):
            for s in range(c.shape[1]):
                assert set(idx[b, s].tolist()) == expected[b][s], (impl, b, s)
                n_in = len(expected[b][s])
                assert (d[b, s, 1:n_in] >= d[b, s, : n_in - 1]).all()  # nearest first
                assert (idx[b, s, n_in:] == idx[b, s, 0]).all()  # padded with the nearest


def test_ball_query_pads_when_nsample_exceeds_points() -> None:
    xyz = cloud(1, 10, seed=4)
    c = xyz[:, :3]
    for impl in ("fast", "torch"):
        idx = ops.ball_query(xyz, c, 10.0, 16, impl=impl)
        assert idx.shape == (1, 3, 16)
        assert all(len(set(row.tolist())) == 10 for row in idx[0])
        assert (idx[..., 10:] == idx[..., :1]).all()


def test_ball_query_rejects_bad_inputs() -> None:
    xyz = cloud(1, 10, seed=5)
    with pytest.raises(OpsError, match="radius"):
        ops.ball_query(xyz, xyz, 0.0, 4)
    with pytest.raises(OpsError, match="nsample"):
        ops.ball_query(xyz, xyz, 0.1, 0)
    with pytest.raises(OpsError, match="batch size"):
        ops.ball_query(cloud(2, 10, seed=6), xyz, 0.1, 4)
    with pytest.raises(OpsError, match=r"\(B, N, 3\)"):
        ops.ball_query(xyz[..., :2], xyz, 0.1, 4)


# ------------------------------------------------------------------------------------------
# 3-NN, weights, interpolation


def test_three_nn_paths_agree_exactly_and_are_sorted() -> None:
    unknown = cloud(3, 3000, seed=7)
    known = centroids_of(unknown, 300)
    fast = ops.three_nn(unknown, known, impl="fast")
    ref = ops.three_nn(unknown, known, impl="torch")
    assert fast.shape == (3, 3000, 3)
    assert torch.equal(fast, ref)
    d = torch.linalg.norm(ops.group_points(known, fast) - unknown.unsqueeze(2), dim=-1)
    assert (d[..., 1:] >= d[..., :-1]).all()
    brute = torch.cdist(unknown, known).argsort(dim=-1)[..., :3]
    assert torch.equal(fast, brute)


def test_three_nn_with_fewer_than_three_known_points() -> None:
    unknown = cloud(1, 50, seed=8)
    known = unknown[:, :2]
    for impl in ("fast", "torch"):
        idx = ops.three_nn(unknown, known, impl=impl)
        assert idx.shape == (1, 50, 2)
        w = ops.interpolation_weights(unknown, known, idx)
        assert torch.allclose(w.sum(-1), torch.ones(1, 50, dtype=w.dtype))


def test_interpolation_weights_are_inverse_squared_distances() -> None:
    unknown = cloud(2, 500, seed=9)
    known = centroids_of(unknown, 64)
    idx = ops.three_nn(unknown, known)
    w = ops.interpolation_weights(unknown, known, idx)
    assert (w >= 0).all()
    torch.testing.assert_close(w.sum(-1), torch.ones(2, 500, dtype=w.dtype))
    d2 = ((ops.group_points(known, idx) - unknown.unsqueeze(2)) ** 2).sum(-1)
    # w_i d_i^2 is the same for every neighbour of a point (away from coinciding points)
    mask = d2.min(-1).values > 1e-6
    prod = (w * d2)[mask]
    torch.testing.assert_close(prod, prod[:, :1].expand_as(prod), rtol=1e-9, atol=0)
    # a point that coincides with a known point takes (nearly) all of the weight
    coincide = ~mask
    assert coincide.sum() >= 64
    assert (w[coincide][:, 0] > 1 - 1e-6).all()


def test_interpolation_agrees_between_paths_with_gradients() -> None:
    unknown = cloud(2, 1000, seed=10)
    known = centroids_of(unknown, 100)
    g = torch.Generator().manual_seed(0)
    feats0 = torch.randn(2, 100, 16, generator=g, dtype=torch.float64)
    grad_out = torch.randn(2, 1000, 16, generator=g, dtype=torch.float64)
    results = {}
    for impl in ("fast", "torch"):
        feats = feats0.clone().requires_grad_()
        with ops.use_impl(impl):
            idx = ops.three_nn(unknown, known)
        w = ops.interpolation_weights(unknown, known, idx)
        out = ops.three_interpolate(feats, idx, w)
        out.backward(grad_out)
        results[impl] = (idx, w, out.detach(), feats.grad)
    for a, b in zip(results["fast"], results["torch"], strict=True):
        assert torch.equal(a, b)


def dense_interpolate(features: torch.Tensor, idx: torch.Tensor, weight: torch.Tensor):
    """Reference: advanced indexing and a reduction over the neighbours."""
    b = torch.arange(features.shape[0]).view(-1, 1, 1)
    return (features[b, idx] * weight.unsqueeze(-1)).sum(2)


def test_three_interpolate_matches_dense_reference_and_gradcheck() -> None:
    g = torch.Generator().manual_seed(1)
    feats = torch.randn(2, 7, 5, generator=g, dtype=torch.float64, requires_grad=True)
    idx = torch.randint(0, 7, (2, 11, 3), generator=g)
    w = torch.rand(2, 11, 3, generator=g, dtype=torch.float64, requires_grad=True)
    torch.testing.assert_close(
        ops.three_interpolate(feats, idx, w), dense_interpolate(feats, idx, w)
    )
    assert torch.autograd.gradcheck(lambda f, ww: ops.three_interpolate(f, idx, ww), (feats, w))


def test_group_points_matches_indexing_and_gradcheck() -> None:
    g = torch.Generator().manual_seed(2)
    feats = torch.randn(3, 9, 4, generator=g, dtype=torch.float64, requires_grad=True)
    idx = torch.randint(0, 9, (3, 5, 6), generator=g)
    b = torch.arange(3).view(-1, 1, 1)
    torch.testing.assert_close(ops.group_points(feats, idx), feats[b, idx])
    assert torch.autograd.gradcheck(lambda f: ops.group_points(f, idx), (feats,))
    cidx = idx[..., 0]
    torch.testing.assert_close(ops.gather_points(feats, cidx), feats[b[..., 0], cidx])


def test_interpolation_weights_gradcheck() -> None:
    unknown = cloud(1, 12, seed=11).requires_grad_()
    known = cloud(1, 5, seed=12).requires_grad_()
    idx = ops.three_nn(unknown, known)
    assert torch.autograd.gradcheck(
        lambda u, k: ops.interpolation_weights(u, k, idx), (unknown, known)
    )


# ------------------------------------------------------------------------------------------
# Farthest point sampling


def coverage(xyz: torch.Tensor, idx: torch.Tensor) -> float:
    """The largest distance from a point to its nearest centroid (smaller is better spread)."""
    c = ops.gather_points(xyz, idx)
    return torch.cdist(xyz, c).min(-1).values.max().item()


def test_fps_exact_paths_agree_below_the_bucket_threshold() -> None:
    xyz = cloud(2, 2048, seed=13, dtype=torch.float32)
    assert xyz.shape[1] < ops.FPS_BUCKET_MIN_POINTS
    fast = ops.farthest_point_sample(xyz, 256, impl="fast")
    ref = ops.farthest_point_sample(xyz, 256, impl="torch")
    assert torch.equal(fast, ref)


def test_bucket_fps_covers_as_well_as_exact_fps() -> None:
    xyz = cloud(1, 8192, seed=14, dtype=torch.float32)
    fast = ops.farthest_point_sample(xyz, 1024, impl="fast")
    ref = ops.farthest_point_sample(xyz, 1024, impl="torch")
    assert not torch.equal(fast, ref)  # bucket FPS picks another, equally spread, set
    assert coverage(xyz, fast) <= 1.5 * coverage(xyz, ref)
    # both are far better spread than a random subset
    rand = torch.randperm(8192, generator=torch.Generator().manual_seed(0))[:1024].unsqueeze(0)
    assert coverage(xyz, ref) < coverage(xyz, fast) * 1.5 < coverage(xyz, rand) * 1.5


@pytest.mark.parametrize(("impl", "n"), [("fast", 5000), ("fast", 1000), ("torch", 5000)])
def test_fps_indices_are_unique_and_deterministic(impl: str, n: int) -> None:
    xyz = cloud(2, n, seed=15, dtype=torch.float32)
    a = ops.farthest_point_sample(xyz, 300, impl=impl)
    b = ops.farthest_point_sample(xyz, 300, impl=impl)
    assert a.dtype == torch.int64 and a.shape == (2, 300)
    assert torch.equal(a, b)
    if impl == "torch" or n < ops.FPS_BUCKET_MIN_POINTS:  # exact FPS starts at point 0
        assert (a[:, 0] == 0).all()
    assert all(len(set(row.tolist())) == 300 for row in a)
    all_idx = ops.farthest_point_sample(xyz[:, :40], 40, impl=impl)
    assert sorted(all_idx[0].tolist()) == list(range(40))


def test_fps_rejects_npoint_out_of_range() -> None:
    with pytest.raises(OpsError, match="npoint"):
        ops.farthest_point_sample(cloud(1, 10, seed=16), 11)


# ------------------------------------------------------------------------------------------
# Path selection


def test_impl_switch_and_context_manager() -> None:
    cpu = torch.zeros(1, 4, 3)
    meta = torch.zeros(1, 4, 3, device="meta")
    assert ops.get_impl() == "auto"
    assert ops.resolve_impl(cpu) == "fast"
    assert ops.resolve_impl(meta) == "torch"
    with ops.use_impl("torch"):
        assert ops.resolve_impl(cpu) == "torch"
        assert ops.resolve_impl(cpu, "fast") == "fast"  # an explicit impl wins
    assert ops.get_impl() == "auto"
    with pytest.raises(OpsError, match="CPU tensors only"):
        ops.resolve_impl(meta, "fast")
    with pytest.raises(OpsError, match="unknown op path"):
        ops.set_impl("cuda")  # type: ignore[arg-type]
    with pytest.raises(RuntimeError), ops.use_impl("torch"):
        raise RuntimeError
    assert ops.get_impl() == "auto"


def test_index_ops_run_without_gradient() -> None:
    xyz = cloud(1, 300, seed=17).requires_grad_()
    idx = ops.farthest_point_sample(xyz, 30)
    c = ops.gather_points(xyz, idx)
    for impl in ("fast", "torch"):
        assert not ops.ball_query(xyz, c, 0.2, 8, impl=impl).requires_grad
        assert not ops.three_nn(xyz, c, impl=impl).requires_grad
    assert c.requires_grad  # the gather stays differentiable
