"""The multi-mask loss (paper V, eqs. 5-9): masking, identities, symmetries, normalisation."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from graspnet2.data.schema import (
    LABEL_CATEGORY,
    LABEL_NORMAL,
    LABEL_ROTATION,
    LABEL_SCORE,
    MASK_CATEGORY,
    MASK_NORMAL,
    MASK_ROTATION,
    MASK_SCORE,
)
from graspnet2.losses import (
    CATEGORY_LOSSES,
    NORMALIZATIONS,
    LossConfig,
    LossConfigError,
    LossInputError,
    LossWeights,
    MultiMaskLossFn,
    category_term,
    multi_mask_loss,
    normal_term,
    rotation_term,
)
from graspnet2.nn import GraspNetOutput
from tests.import_probe import packages_loaded_by, probe_group

TERM_MASK = {
    "score": MASK_SCORE,
    "category": MASK_CATEGORY,
    "normal": MASK_NORMAL,
    "rotation": MASK_ROTATION,
}
PRED_FIELDS = ("score", "category_logits", "normal", "rotation")


# ----------------------------------------------------------------------------------- helpers
def _unit(v: torch.Tensor) -> torch.Tensor:
    return v / v.norm(dim=-1, keepdim=True)


def _orthogonal(n: torch.Tensor, g: torch.Generator) -> torch.Tensor:
    r = torch.randn(n.shape, generator=g, dtype=n.dtype)
    return _unit(r - (r * n).sum(-1, keepdim=True) * n)


def _labels_masks(b: int, n: int, g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Random schema-valid labels (unit n, r orthogonal to n) and masks (m_rotation => m_normal)."""
    normal = _unit(torch.randn(b, n, 3, generator=g))
    labels = torch.cat(
        [
            normal,
            _orthogonal(normal, g),
            torch.randint(0, 2, (b, n, 1), generator=g).float(),
            torch.rand(b, n, 1, generator=g),
        ],
        dim=-1,
    )
    masks = torch.randint(0, 2, (b, n, 4), generator=g).float()
    masks[..., MASK_NORMAL] = torch.maximum(masks[..., MASK_NORMAL], masks[..., MASK_ROTATION])
    return labels, masks


def _prediction(b: int, n: int, g: torch.Generator, requires_grad: bool = False) -> GraspNetOutput:
    score = torch.rand(b, n, generator=g)
    logits = torch.randn(b, n, 2, generator=g)
    normal = _unit(torch.randn(b, n, 3, generator=g))
    rotation = _unit(torch.randn(b, n, 3, generator=g))
    tensors = [t.requires_grad_(requires_grad) for t in (score, logits, normal, rotation)]
    return GraspNetOutput(*tensors, rotation_projected=_unit(rotation.detach()))


def _perfect(labels: torch.Tensor) -> GraspNetOutput:
    q_b = labels[..., LABEL_CATEGORY]
    logits = torch.stack([30.0 * (1 - 2 * q_b), 30.0 * (2 * q_b - 1)], dim=-1)
    r = labels[..., LABEL_ROTATION]
    return GraspNetOutput(labels[..., LABEL_SCORE], logits, labels[..., LABEL_NORMAL], r, r)


@pytest.fixture
def gen() -> torch.Generator:
    return torch.Generator().manual_seed(7)


# -------------------------------------------------------------------------------- masking
@pytest.mark.parametrize("normalization", NORMALIZATIONS)
@pytest.mark.parametrize("category_loss", CATEGORY_LOSSES)
@pytest.mark.parametrize("term", sorted(TERM_MASK))
def test_term_gradient_reaches_only_its_masked_points(gen, term, category_loss, normalization):
    labels, masks = _labels_masks(2, 50, gen)
    pred = _prediction(2, 50, gen, requires_grad=True)
    config = LossConfig(category_loss=category_loss, normalization=normalization)
    value = getattr(multi_mask_loss(pred, labels, masks, config), term)
    grads = torch.autograd.grad(value, [getattr(pred, f) for f in PRED_FIELDS], allow_unused=True)
    by_field = dict(zip(PRED_FIELDS, grads, strict=True))
    own = {"score": "score", "category": "category_logits"}.get(term, term)
    mask = masks[..., TERM_MASK[term]].bool()
    g_own = by_field[own].reshape(2, 50, -1).abs().sum(-1)
    assert torch.all(g_own[~mask] == 0), "gradient at points whose mask is 0"
    assert (g_own[mask] > 0).float().mean() > 0.9, "the masked points should get gradient"
    for name, g in by_field.items():  # a term reads only its own prediction
        if name != own:
            assert g is None or torch.all(g == 0), f"{term} term has gradient in {name}"


def test_masked_out_degenerate_predictions_stay_finite(gen):
    """Zero vectors, rotations along the label normal and zero labels where masks are 0."""
    labels, masks = _labels_masks(1, 20, gen)
    labels[:, :10] = 0.0
    masks[:, :10] = 0.0
    pred = _prediction(1, 20, gen)
    normal = pred.normal.clone()
    rotation = pred.rotation.clone()
    normal[:, :5] = 0.0
    rotation[:, :5] = 0.0
    rotation[:, 10:15] = labels[:, 10:15, LABEL_NORMAL]  # P_proj = 0: supervised but degenerate
    masks[:, 10:15] = 1.0
    logits = pred.category_logits.clone()
    logits[:, :3] = torch.tensor([1e4, -1e4])
    tensors = [pred.score.clone(), logits, normal, rotation]
    for t in tensors:
        t.requires_grad_(True)
    for kind in CATEGORY_LOSSES:
        loss = multi_mask_loss(
            GraspNetOutput(*tensors, rotation_projected=rotation),
            labels,
            masks,
            LossConfig(category_loss=kind),
        )
        grads = torch.autograd.grad(loss.total, tensors)
        assert torch.isfinite(loss.total)
        assert all(torch.isfinite(g).all() for g in grads)


# ------------------------------------------------------------------------- identities
@pytest.mark.parametrize("normalization", NORMALIZATIONS)
@pytest.mark.parametrize("category_loss", CATEGORY_LOSSES)
def test_perfect_prediction_gives_zero_loss(gen, category_loss, normalization):
    labels, masks = _labels_masks(3, 40, gen)
    config = LossConfig(category_loss=category_loss, normalization=normalization)
    loss = multi_mask_loss(_perfect(labels), labels, masks, config)
    for name, value in loss.as_dict().items():
        assert abs(float(value)) < 1e-6, name


def test_squared_ll_at_exact_probabilities_is_the_clamp_residual():
    """Eq. 6 with P = L exactly: ln(1 - eps)^2 after clamping, never ln(0)."""
    logits = torch.tensor([[[-math.inf, 0.0], [0.0, -math.inf]]])  # P = 1, then P = 0
    label = torch.tensor([[1.0, 0.0]])
    value = category_term(logits, label, kind="squared_ll", eps=1e-6)
    assert torch.allclose(value, torch.full_like(value, math.log1p(-1e-6) ** 2))


def test_category_terms_match_their_formulas(gen):
    logits = 3.0 * torch.randn(2, 30, 2, generator=gen)
    label = torch.randint(0, 2, (2, 30), generator=gen).float()
    p = torch.softmax(logits.double(), -1)[..., 1].clamp(1e-6, 1 - 1e-6)
    eq6 = (label * p.log() + (1 - label) * (1 - p).log()).square()
    assert torch.allclose(category_term(logits, label, kind="squared_ll").double(), eq6, atol=1e-5)
    ce = F.cross_entropy(logits.reshape(-1, 2), label.long().reshape(-1), reduction="none")
    assert torch.allclose(category_term(logits, label, kind="bce"), ce.reshape(2, 30), atol=1e-6)
    half = torch.zeros(1, 1, 2)  # P = 0.5
    one = torch.ones(1, 1)
    assert math.isclose(float(category_term(half, one, kind="squared_ll")), math.log(2) ** 2)
    assert math.isclose(float(category_term(half, one, kind="bce")), math.log(2), rel_tol=1e-6)


def test_category_bce_is_stable_for_huge_logits():
    logits = torch.tensor([[[200.0, -200.0]]], requires_grad=True)  # P = e^-400, label 1
    value = category_term(logits, torch.ones(1, 1), kind="bce")
    (grad,) = torch.autograd.grad(value.sum(), logits)
    assert math.isclose(float(value.detach()), 400.0, rel_tol=1e-6)
    assert torch.allclose(grad, torch.tensor([[[1.0, -1.0]]]))


def test_normal_term_is_the_cosine_distance():
    label = torch.tensor([[[0.0, 0.0, 1.0]] * 4])
    pred = torch.tensor([[[0.0, 0.0, 2.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 1.0]]])
    expected = torch.tensor([[0.0, 1.0, 2.0, 1.0 - math.sqrt(0.5)]])
    assert torch.allclose(normal_term(pred, label), expected, atol=1e-6)


# ------------------------------------------------------------------------- rotation term
def test_rotation_term_is_symmetric_under_sign(gen):
    labels, masks = _labels_masks(2, 40, gen)
    pred = _prediction(2, 40, gen)
    flipped = GraspNetOutput(
        pred.score, pred.category_logits, pred.normal, -pred.rotation, -pred.rotation_projected
    )
    ln, lr = labels[..., LABEL_NORMAL], labels[..., LABEL_ROTATION]
    assert torch.allclose(
        rotation_term(pred.rotation, lr, ln), rotation_term(-pred.rotation, lr, ln)
    )
    a = multi_mask_loss(pred, labels, masks).rotation
    b = multi_mask_loss(flipped, labels, masks).rotation
    assert torch.allclose(a, b)
    perfect = _perfect(labels)
    assert float(rotation_term(-perfect.rotation, lr, ln).max()) < 1e-6


def test_rotation_term_ignores_the_component_along_the_label_normal(gen):
    labels, _ = _labels_masks(2, 40, gen)
    ln, lr = labels[..., LABEL_NORMAL], labels[..., LABEL_ROTATION]
    rotation = torch.randn(2, 40, 3, generator=gen)
    along = 5.0 * torch.randn(2, 40, 1, generator=gen) * ln
    assert torch.allclose(
        rotation_term(rotation, lr, ln), rotation_term(rotation + along, lr, ln), atol=1e-5
    )
    # a prediction tilted out of the plane but aligned within it costs nothing
    tilted = lr + 3.0 * ln
    assert float(rotation_term(tilted, lr, ln).abs().max()) < 1e-6


def test_rotation_term_values():
    ln = torch.tensor([[[0.0, 0.0, 1.0]] * 3])
    lr = torch.tensor([[[1.0, 0.0, 0.0]] * 3])
    c = math.cos(math.radians(30))
    pred = torch.tensor([[[0.0, 1.0, 0.0], [c, 0.5, 0.0], [0.0, 0.0, 1.0]]])
    # orthogonal: 1; at 30 degrees: sin^2 = 1/4; along the normal (P_proj = 0): 1
    expected = torch.tensor([[1.0, 0.25, 1.0]])
    assert torch.allclose(rotation_term(pred, lr, ln), expected, atol=1e-6)


def test_vector_term_gradients_match_finite_differences(gen):
    labels, _ = _labels_masks(1, 6, gen)
    ln = labels[..., LABEL_NORMAL].double()
    lr = labels[..., LABEL_ROTATION].double()
    rotation = torch.randn(1, 6, 3, generator=gen, dtype=torch.float64, requires_grad=True)
    normal = torch.randn(1, 6, 3, generator=gen, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda r: rotation_term(r, lr, ln), (rotation,))
    assert torch.autograd.gradcheck(lambda n: normal_term(n, ln), (normal,))


# ------------------------------------------------------------------------- normalisation
def _score_example() -> tuple[GraspNetOutput, torch.Tensor, torch.Tensor]:
    """Two samples of 4 points; score errors^2 [0, 1, 1, 0] / [1, 1, 1, 1]."""
    score = torch.tensor([[0.5, 1.0, 0.0, 0.2], [1.0, 1.0, 0.0, 0.0]])
    label_score = torch.tensor([[0.5, 0.0, 1.0, 0.2], [0.0, 0.0, 1.0, 1.0]])
    m_score = torch.tensor([[1.0, 1.0, 0.0, 0.0], [1.0, 1.0, 1.0, 1.0]])
    labels = torch.zeros(2, 4, 8)
    labels[..., LABEL_SCORE] = label_score
    masks = torch.zeros(2, 4, 4)
    masks[..., MASK_SCORE] = m_score
    z = torch.zeros(2, 4, 3)
    return GraspNetOutput(score, torch.zeros(2, 4, 2), z, z, z), labels, masks


def test_points_normalization_divides_by_the_number_of_points():
    pred, labels, masks = _score_example()
    loss = multi_mask_loss(pred, labels, masks, LossConfig(normalization="points"))
    # sample 0: (0 + 1) / 4 = 0.25; sample 1: 4 / 4 = 1; mean over the batch 0.625
    assert math.isclose(float(loss.score), 0.625, rel_tol=1e-6)
    one = multi_mask_loss(
        GraspNetOutput(*(getattr(pred, f)[:1] for f in (*PRED_FIELDS, "rotation_projected"))),
        labels[:1],
        masks[:1],
        LossConfig(normalization="points"),
    )
    assert math.isclose(float(one.score), 0.25, rel_tol=1e-6)


def test_mask_normalization_divides_by_the_mask_sum_with_a_floor():
    pred, labels, masks = _score_example()
    loss = multi_mask_loss(pred, labels, masks, LossConfig(normalization="mask"))
    assert math.isclose(float(loss.score), (1 + 4) / (2 + 4), rel_tol=1e-6)
    # no supervised point: 0, not NaN; a floor of 4 divides 1 supervised error by 4
    masks0 = torch.zeros_like(masks)
    assert float(multi_mask_loss(pred, labels, masks0, LossConfig(normalization="mask")).score) == 0
    masks1 = torch.zeros_like(masks)
    masks1[0, 1, MASK_SCORE] = 1.0
    floored = multi_mask_loss(pred, labels, masks1, LossConfig(normalization="mask", mask_floor=4))
    assert math.isclose(float(floored.score), 0.25, rel_tol=1e-6)


def test_total_is_the_weighted_sum(gen):
    labels, masks = _labels_masks(2, 30, gen)
    pred = _prediction(2, 30, gen)
    weights = LossWeights(score=2.0, category=0.5, normal=0.0, rotation=3.0)
    loss = multi_mask_loss(pred, labels, masks, LossConfig(weights=weights))
    expected = 2.0 * loss.score + 0.5 * loss.category + 3.0 * loss.rotation
    assert torch.allclose(loss.total, expected)
    unweighted = multi_mask_loss(pred, labels, masks)
    assert torch.allclose(unweighted.score, loss.score)
    fn = MultiMaskLossFn(LossConfig(weights=weights))
    assert torch.allclose(fn(pred, labels, masks).total, expected)


def test_loss_is_float32_for_low_precision_inputs(gen):
    labels, masks = _labels_masks(1, 10, gen)
    pred = _prediction(1, 10, gen)
    half = GraspNetOutput(
        *(getattr(pred, f).to(torch.bfloat16) for f in (*PRED_FIELDS, "rotation_projected"))
    )
    loss = multi_mask_loss(half, labels, masks)
    assert loss.total.dtype == torch.float32


# -------------------------------------------------------------------------- configuration
def test_loss_config_defaults_and_conversions():
    config = LossConfig()
    assert (config.category_loss, config.normalization) == ("bce", "points")
    assert config.weights.as_tuple() == (1.0, 1.0, 1.0, 1.0)
    assert LossConfig(weights=[1, 2, 3, 4]).weights == LossWeights(1.0, 2.0, 3.0, 4.0)
    assert LossConfig(weights={"rotation": 0.5}).weights == LossWeights(rotation=0.5)
    assert LossConfig(category_loss="squared_ll", normalization="mask").normalization == "mask"


@pytest.mark.parametrize(
    "kwargs",
    [
        {"category_loss": "mse"},
        {"normalization": "batch"},
        {"weights": (1.0, 1.0, 1.0)},
        {"weights": {"grasp": 1.0}},
        {"weights": (1.0, -1.0, 1.0, 1.0)},
        {"weights": (1.0, math.nan, 1.0, 1.0)},
        {"weights": (1.0, True, 1.0, 1.0)},
        {"weights": "1111"},
        {"mask_floor": 0.0},
        {"eps": 0.0},
        {"eps": 0.5},
        {"eps": "small"},
        {"category_pos_weight": 0.0},
        {"category_pos_weight": math.inf},
        {"category_pos_weight": "100"},
    ],
)
def test_loss_config_rejects_bad_values(kwargs):
    with pytest.raises(LossConfigError):
        LossConfig(**kwargs)


def test_loss_config_error_is_a_value_error():
    assert issubclass(LossConfigError, ValueError)


def test_shape_mismatch_is_reported(gen):
    labels, masks = _labels_masks(2, 10, gen)
    pred = _prediction(2, 10, gen)
    with pytest.raises(LossInputError, match="normal"):
        bad = GraspNetOutput(
            pred.score, pred.category_logits, pred.normal[:, :5], pred.rotation, pred.rotation
        )
        multi_mask_loss(bad, labels, masks)
    with pytest.raises(LossInputError, match="labels"):
        multi_mask_loss(pred, labels[..., :7], masks)
    with pytest.raises(LossInputError, match="masks"):
        multi_mask_loss(pred, labels, masks[:1])


@probe_group
def test_losses_do_not_import_training_frameworks():
    forbidden = {"lightning", "pytorch_lightning", "hydra", "pybullet", "rerun"}
    assert not (forbidden & packages_loaded_by("graspnet2.losses", forbidden))


# ------------------------------------------------------------------- the default, measured
@pytest.mark.slow
def test_bce_is_calibrated_where_eq6_is_not():
    """docs/training.md: on noisy labels both reach the Bayes decision, only BCE is calibrated.

    Labels ~ Bernoulli(q(x)); after training, mean |P - q| is ~0.02 for BCE and ~0.13 for eq. 6
    (whose minimiser for q = 0.8 is P = 0.64).
    """

    def true_logit(x: torch.Tensor) -> torch.Tensor:
        return 3.0 * (x[:, 0] + 0.5 * torch.sin(2 * x[:, 1]) - 0.6)

    x_test = torch.randn(10000, 2, generator=torch.Generator().manual_seed(1))
    q_test = torch.sigmoid(true_logit(x_test))
    results = {}
    for kind in CATEGORY_LOSSES:
        torch.manual_seed(0)
        g = torch.Generator().manual_seed(0)
        net = torch.nn.Sequential(
            torch.nn.Linear(2, 64),
            torch.nn.ReLU(),
            torch.nn.Linear(64, 64),
            torch.nn.ReLU(),
            torch.nn.Linear(64, 2),
        )
        opt = torch.optim.Adam(net.parameters(), 1e-3)
        for _ in range(1500):
            x = torch.randn(256, 2, generator=g)
            y = torch.bernoulli(torch.sigmoid(true_logit(x)), generator=g)
            loss = category_term(net(x)[:, None], y[:, None], kind=kind).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            p = torch.softmax(net(x_test), -1)[:, 1]
        results[kind] = (
            float(((p > 0.5) == (q_test > 0.5)).float().mean()),
            float((p - q_test).abs().mean()),
        )
    assert results["bce"][0] > 0.95 and results["squared_ll"][0] > 0.95
    assert results["bce"][1] < 0.05 < 0.08 < results["squared_ll"][1]


def test_category_pos_weight_scales_only_positive_points() -> None:
    import torch

    from graspnet2.losses.multi_mask import category_term

    logits = torch.zeros(1, 4, 2)
    label = torch.tensor([[1.0, 0.0, 1.0, 0.0]])
    base = category_term(logits, label)
    weighted = category_term(logits, label, pos_weight=5.0)
    assert torch.allclose(weighted[label > 0], 5.0 * base[label > 0])
    assert torch.allclose(weighted[label == 0], base[label == 0])
