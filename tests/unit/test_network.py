"""The network: config from YAML, modules against plain references, shapes and output geometry."""

from __future__ import annotations

import io
import json

import pytest
import torch

from graspnet2.nn import (
    BackboneSpec,
    FeaturePropagation,
    FPStageSpec,
    GraspNet,
    GraspNetConfig,
    GraspNetOutput,
    HeadSpec,
    NetworkConfigError,
    NetworkError,
    SAStageSpec,
    SetAbstraction,
    SharedMLP,
    count_parameters,
    fold_batchnorm,
)
from graspnet2.nn import pointnet2_ops as ops
from tests.import_probe import packages_loaded_by, probe_group

PAPER_SPEC = BackboneSpec(
    sa=(
        SAStageSpec(npoint=1024, radius=0.1, nsample=32, mlp=(32, 32, 64)),
        SAStageSpec(npoint=256, radius=0.3, nsample=32, mlp=(64, 64, 128)),
        SAStageSpec(npoint=64, radius=0.5, nsample=32, mlp=(128, 128, 256)),
        SAStageSpec(npoint=16, radius=1.0, nsample=32, mlp=(256, 256, 512)),
    ),
    fp=(
        FPStageSpec(mlp=(256, 256)),
        FPStageSpec(mlp=(256, 256)),
        FPStageSpec(mlp=(256, 128)),
        FPStageSpec(mlp=(128, 128, 128)),
    ),
)
#: Trainable parameters of the paper stack with bias-free 1x1 convolutions + BatchNorm
#: (docs/network.md): 0.96 M, so the paper's "11.6M weight size" is not a parameter count.
PAPER_PARAMETERS = 963_625


@pytest.fixture(scope="module")
def paper_config(repo_root) -> GraspNetConfig:
    return GraspNetConfig.from_yaml(repo_root / "conf" / "model" / "paper.yaml")


@pytest.fixture(scope="module")
def tiny_config(repo_root) -> GraspNetConfig:
    return GraspNetConfig.from_yaml(repo_root / "conf" / "model" / "tiny.yaml")


def scene_points(batch: int, n: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(batch, n, 3, generator=g) - 0.5) * torch.tensor([1.8, 1.8, 0.5])


def randomize_batchnorm(module: torch.nn.Module, seed: int = 0) -> None:
    """Non-trivial running statistics and affine parameters, so that folding is exercised."""
    g = torch.Generator().manual_seed(seed)
    for m in module.modules():
        if isinstance(m, torch.nn.BatchNorm1d):
            c = m.num_features
            m.running_mean.copy_(torch.rand(c, generator=g) - 0.5)
            m.running_var.copy_(torch.rand(c, generator=g) + 0.5)
            with torch.no_grad():
                m.weight.copy_(torch.rand(c, generator=g) + 0.5)
                m.bias.copy_(torch.rand(c, generator=g) - 0.5)


# ------------------------------------------------------------------------------------------
# Config


def test_paper_yaml_equals_the_declared_stack(paper_config: GraspNetConfig) -> None:
    assert paper_config.backbone == PAPER_SPEC
    assert paper_config.head == HeadSpec(hidden=128, dropout=0.5)
    assert GraspNetConfig.from_plain(paper_config.to_dict()) == paper_config


def test_tiny_yaml_loads(tiny_config: GraspNetConfig) -> None:
    assert len(tiny_config.backbone.sa) == len(tiny_config.backbone.fp) == 2
    assert tiny_config.backbone.min_points() == 64


def _paper_dict(paper_config: GraspNetConfig) -> dict:
    return json.loads(json.dumps(paper_config.to_dict()))


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda d: d.update(heads={}), r"model: unknown key\(s\) \['heads'\]"),
        (lambda d: d["backbone"].update(dropout=0.1), r"model.backbone: unknown key\(s\)"),
        (
            lambda d: d["backbone"]["sa"][1].update(radius_m=0.3),
            r"model.backbone.sa\[1\]: unknown key\(s\) \['radius_m'\]; valid keys",
        ),
        (lambda d: d["backbone"]["fp"][0].update(bn=True), r"model.backbone.fp\[0\]: unknown"),
        (lambda d: d["head"].update(width=3), r"model.head: unknown key\(s\) \['width'\]"),
        (lambda d: d["backbone"].pop("fp"), r"model.backbone: missing key\(s\) \['fp'\]"),
        (lambda d: d["backbone"]["fp"].pop(), "4 SA stages need as many FP stages"),
        (lambda d: d["backbone"]["sa"][0].update(radius=-1), r"sa\[0\]: SAStageSpec.radius"),
        (lambda d: d["backbone"]["sa"][2].update(mlp=[]), r"sa\[2\]: SAStageSpec.mlp"),
        (lambda d: d["backbone"]["sa"][1].update(npoint=2048), "exceeds the previous level"),
        (lambda d: d["backbone"]["sa"][3].update(npoint=None), "group-all stage"),
        (lambda d: d["head"].update(dropout=1.0), r"HeadSpec.dropout must be in \[0, 1\)"),
        (
            lambda d: d["backbone"].update(sa={"npoint": 4}),
            "model.backbone.sa: expected a list of SAStageSpec mappings",
        ),
    ],
)
def test_bad_config_raises_a_clear_error(paper_config, edit, match) -> None:
    d = _paper_dict(paper_config)
    edit(d)
    with pytest.raises(NetworkConfigError, match=match):
        GraspNetConfig.from_plain(d)


def test_yaml_error_names_the_file(tmp_path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("backbone: {sa: [], fp: []}\nextra: 1\n")
    with pytest.raises(NetworkConfigError, match=r"bad.yaml: model: unknown key\(s\) \['extra'\]"):
        GraspNetConfig.from_yaml(path)


# ------------------------------------------------------------------------------------------
# Modules against plain references


def test_batchnorm_folding_matches_eval_batchnorm() -> None:
    mlp = SharedMLP(7, [5, 4])
    randomize_batchnorm(mlp)
    mlp.eval()
    x = torch.randn(100, 7)
    ref = x
    for linear, norm in zip(mlp.linears, mlp.norms, strict=True):
        ref = torch.relu(norm(linear(ref)))
    torch.testing.assert_close(mlp(x), ref)
    w, b = fold_batchnorm(mlp.linears[0].weight, mlp.norms[0])
    torch.testing.assert_close(x @ w.t() + b, mlp.norms[0](mlp.linears[0](x)))


@pytest.mark.parametrize("training", [True, False])
def test_set_abstraction_preprojection_equals_grouped_concat(training: bool) -> None:
    """Applying the first layer before grouping computes exactly the naive SA stage."""
    torch.manual_seed(0)
    sa = SetAbstraction(SAStageSpec(npoint=64, radius=0.3, nsample=16, mlp=(8, 16)), 12)
    randomize_batchnorm(sa)
    sa.train(training)
    xyz = scene_points(2, 512, seed=1)
    feats = torch.randn(2, 512, 12)
    assert sa._preproject(512)
    new_xyz, out = sa(xyz, feats)
    idx = ops.ball_query(xyz, new_xyz, 0.3, 16)
    grouped = torch.cat(
        [ops.group_points(xyz, idx) - new_xyz.unsqueeze(2), ops.group_points(feats, idx)], -1
    )
    torch.testing.assert_close(out, sa.mlp(grouped).amax(2), rtol=1e-4, atol=1e-5)
    assert out.shape == (2, 64, 16)


@pytest.mark.parametrize("training", [True, False])
@pytest.mark.parametrize("skip", [0, 6])
def test_feature_propagation_preprojection_equals_interpolate_then_mlp(training, skip) -> None:
    torch.manual_seed(0)
    fp = FeaturePropagation(FPStageSpec(mlp=(10, 8)), known_channels=16, skip_channels=skip)
    randomize_batchnorm(fp)
    fp.train(training)
    fine = scene_points(2, 300, seed=2)
    coarse = ops.gather_points(fine, ops.farthest_point_sample(fine, 40))
    known = torch.randn(2, 40, 16)
    skip_f = torch.randn(2, 300, skip) if skip else None
    out = fp(fine, coarse, skip_f, known)
    idx = ops.three_nn(fine, coarse)
    interp = ops.three_interpolate(known, idx, ops.interpolation_weights(fine, coarse, idx))
    if skip_f is not None:
        interp = torch.cat([interp, skip_f], -1)
    torch.testing.assert_close(out, fp.mlp(interp), rtol=1e-4, atol=1e-5)


def test_group_all_stage_and_propagation_from_one_point() -> None:
    spec = BackboneSpec(
        sa=(
            SAStageSpec(npoint=32, radius=0.3, nsample=8, mlp=(8,)),
            SAStageSpec(npoint=None, radius=None, nsample=None, mlp=(16,)),
        ),
        fp=(FPStageSpec(mlp=(8,)), FPStageSpec(mlp=(8,))),
    )
    net = GraspNet(GraspNetConfig(backbone=spec, head=HeadSpec(hidden=8, dropout=0.0)))
    out = net(scene_points(2, 100, seed=3))
    assert out.score.shape == (2, 100)
    with pytest.raises(NetworkConfigError, match="group-all"):
        SAStageSpec(npoint=None, radius=0.1, nsample=None, mlp=(8,))


# ------------------------------------------------------------------------------------------
# The network


def check_output(out: GraspNetOutput, batch: int, n: int) -> None:
    assert out.score.shape == (batch, n)
    assert out.category_logits.shape == (batch, n, 2)
    for v in (out.normal, out.rotation, out.rotation_projected):
        assert v.shape == (batch, n, 3)
        assert v.dtype == torch.float32
        torch.testing.assert_close(v.norm(dim=-1), torch.ones(batch, n), atol=1e-5, rtol=0)
    assert ((out.score >= 0) & (out.score <= 1)).all()
    p = out.category_prob
    assert p.shape == (batch, n) and ((p >= 0) & (p <= 1)).all()
    torch.testing.assert_close(p, torch.softmax(out.category_logits, -1)[..., 1])
    dot = (out.rotation_projected * out.normal).sum(-1)
    assert dot.abs().max() < 1e-5
    # the projection keeps the predicted rotation's component in the plane
    assert ((out.rotation_projected * out.rotation).sum(-1) >= -1e-6).all()


def test_tiny_network_shapes_geometry_and_training_step(tiny_config) -> None:
    torch.manual_seed(0)
    net = GraspNet(tiny_config)
    points = scene_points(3, 200, seed=4)
    out = net(points)
    check_output(out, 3, 200)
    loss = out.score.mean() + out.category_logits.square().mean() + out.rotation_projected.sum()
    loss.backward()
    for name, p in net.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
    assert any(p.grad.abs().sum() > 0 for p in net.parameters())


def test_tiny_network_paths_agree(tiny_config) -> None:
    """Below the bucket-FPS threshold both op paths pick the same indices: same outputs."""
    torch.manual_seed(0)
    net = GraspNet(tiny_config)
    randomize_batchnorm(net)
    net.eval()
    points = scene_points(2, 500, seed=5)
    with torch.inference_mode():
        fast = net(points)
        with ops.use_impl("torch"):
            ref = net(points)
    for field in ("score", "category_logits", "normal", "rotation", "rotation_projected"):
        torch.testing.assert_close(getattr(fast, field), getattr(ref, field))


def test_eval_output_does_not_depend_on_the_batch(tiny_config) -> None:
    torch.manual_seed(0)
    net = GraspNet(tiny_config).eval()
    points = scene_points(3, 150, seed=6)
    with torch.inference_mode():
        batched = net(points)
        single = net(points[1:2])
    torch.testing.assert_close(batched.normal[1:2], single.normal)
    torch.testing.assert_close(batched.score[1:2], single.score)


def test_network_rejects_bad_points(tiny_config) -> None:
    net = GraspNet(tiny_config)
    with pytest.raises(NetworkError, match=r"\(B, N, 3\)"):
        net(torch.zeros(1, 100, 4))
    with pytest.raises(NetworkError, match="at least 64 points"):
        net(torch.zeros(1, 10, 3))
    with pytest.raises(NetworkError, match="floating point"):
        net(torch.zeros(1, 100, 3, dtype=torch.long))


def expected_parameters(config: GraspNetConfig) -> int:
    """Weights of bias-free 1x1 convolutions plus BatchNorm's gamma and beta, and the head."""

    def mlp(c_in: int, widths) -> int:
        total = 0
        for w in widths:
            total += c_in * w + 2 * w
            c_in = w
        return total

    spec = config.backbone
    channels = spec.level_channels()
    total = sum(mlp(3 + channels[i], s.mlp) for i, s in enumerate(spec.sa))
    known = channels[-1]
    for j, s in enumerate(spec.fp):
        total += mlp(known + channels[len(spec.sa) - j - 1], s.mlp)
        known = s.out_channels
    h = config.head.hidden
    return total + mlp(known, [h]) + h * 9 + 9


def test_paper_network_at_8192_points(paper_config) -> None:
    torch.manual_seed(0)
    net = GraspNet(paper_config)
    assert count_parameters(net) == expected_parameters(paper_config) == PAPER_PARAMETERS
    buf = io.BytesIO()
    torch.save(net.state_dict(), buf)
    assert 3.8e6 < buf.tell() < 4.0e6  # float32 weights + BN statistics: ~3.9 MB, not 11.6 MB
    net.eval()
    with torch.inference_mode():
        out = net(scene_points(1, 8192, seed=7))
    check_output(out, 1, 8192)


@probe_group
def test_nn_does_not_import_forbidden_packages() -> None:
    forbidden = {"lightning", "hydra", "omegaconf", "pybullet", "rerun"}
    assert not (forbidden & packages_loaded_by("graspnet2.nn", forbidden))
