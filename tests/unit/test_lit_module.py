"""GraspLitModule: training through Lightning, logged terms, masked metrics, optimisers."""

from __future__ import annotations

import math
from pathlib import Path

import lightning as L
import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.data import DataLoader, Dataset

from graspnet2.data.datamodule import SceneBatch, collate_scenes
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
from graspnet2.data.synthetic import random_scene_sample
from graspnet2.data.transforms import PreprocessConfig, preprocess, sample_rng
from graspnet2.lit import (
    GraspLitModule,
    GraspMetrics,
    LitConfigError,
    OptimizerConfig,
    SchedulerConfig,
    normal_angle_deg,
    rotation_angle_deg,
)
from graspnet2.losses import LossConfig, LossWeights
from graspnet2.nn import GraspNetOutput

LOSS_KEYS = ("loss", "loss_score", "loss_category", "loss_normal", "loss_rotation")
METRIC_KEYS = GraspMetrics.NAMES


# ------------------------------------------------------------------------------ stand-ins
class StandInNet(nn.Module):
    """A per-point MLP on random Fourier features of xyz: enough to memorise one batch."""

    def __init__(self, hidden: int = 128, num_freq: int = 64, sigma: float = 10.0) -> None:
        super().__init__()
        g = torch.Generator().manual_seed(0)
        self.register_buffer("freq", 2 * math.pi * sigma * torch.randn(3, num_freq, generator=g))
        self.mlp = nn.Sequential(
            nn.Linear(2 * num_freq, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, 9),
        )

    def forward(self, points: torch.Tensor) -> GraspNetOutput:
        z = points @ self.freq
        h = self.mlp(torch.cat([z.sin(), z.cos()], dim=-1))
        normal = F.normalize(h[..., 3:6], dim=-1)
        rotation = F.normalize(h[..., 6:9], dim=-1)
        projected = F.normalize(
            rotation - (rotation * normal).sum(-1, keepdim=True) * normal, dim=-1
        )
        return GraspNetOutput(torch.sigmoid(h[..., 0]), h[..., 1:3], normal, rotation, projected)


class FixedNet(nn.Module):
    """Returns a preset output whatever the points (one parameter, so optimisers have work)."""

    def __init__(self, output: GraspNetOutput) -> None:
        super().__init__()
        self.output = output
        self.dummy = nn.Parameter(torch.zeros(()))

    def forward(self, points: torch.Tensor) -> GraspNetOutput:
        return self.output


class _Repeat(Dataset):
    def __init__(self, batch: SceneBatch, times: int) -> None:
        self.batch, self.times = batch, times

    def __len__(self) -> int:
        return self.times

    def __getitem__(self, index: int) -> SceneBatch:
        return self.batch


def _loader(batch: SceneBatch, times: int = 1) -> DataLoader:
    return DataLoader(_Repeat(batch, times), batch_size=None, collate_fn=lambda b: b)


def _trainer(**kwargs) -> L.Trainer:
    defaults = dict(
        accelerator="cpu",
        devices=1,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        num_sanity_val_steps=0,
    )
    defaults.update(kwargs)
    return L.Trainer(**defaults)


def synthetic_batch(batch_size: int = 2, num_points: int = 128, seed: int = 0) -> SceneBatch:
    rng = np.random.default_rng(seed)
    # with rotation-bin targets, so that the rotation validity is measured too
    config = PreprocessConfig(num_points=num_points, rotation_bins=12)
    samples = [
        preprocess(
            random_scene_sample(rng, scene_id=f"s{i:08d}", num_points=num_points),
            config,
            sample_rng(seed, f"s{i:08d}_00"),
            train=False,
        )
        for i in range(batch_size)
    ]
    return collate_scenes(samples)


def hand_batch(labels: torch.Tensor, masks: torch.Tensor) -> SceneBatch:
    b, n = labels.shape[:2]
    return SceneBatch(
        points=torch.zeros(b, n, 3),
        labels=labels,
        masks=masks,
        source=torch.zeros(b, n, dtype=torch.int64),
        segment=torch.zeros(b, n, dtype=torch.int64),
        centroid=torch.zeros(b, 3),
        scale=torch.ones(b),
        scene_id=[f"s{i}" for i in range(b)],
        view_index=[0] * b,
    )


def _example() -> tuple[torch.Tensor, torch.Tensor]:
    """6 points: label n = +z, r = +x; Q_b = [1, 1, 0, 0, 1, 0]; scores 0.1 ... 0.6."""
    labels = torch.zeros(1, 6, 8)
    labels[..., LABEL_NORMAL] = torch.tensor([0.0, 0.0, 1.0])
    labels[..., LABEL_ROTATION] = torch.tensor([1.0, 0.0, 0.0])
    labels[..., LABEL_CATEGORY] = torch.tensor([1.0, 1.0, 0.0, 0.0, 1.0, 0.0])
    labels[..., LABEL_SCORE] = torch.linspace(0.1, 0.6, 6)
    masks = torch.ones(1, 6, 4)
    return labels, masks


def _output(labels: torch.Tensor, **changes: torch.Tensor) -> GraspNetOutput:
    """The perfect prediction for ``labels``, with some fields replaced."""
    q = labels[..., LABEL_CATEGORY]
    fields = dict(
        score=labels[..., LABEL_SCORE].clone(),
        category_logits=torch.stack([-10 * (2 * q - 1), 10 * (2 * q - 1)], -1),
        normal=labels[..., LABEL_NORMAL].clone(),
        rotation=labels[..., LABEL_ROTATION].clone(),
        rotation_projected=labels[..., LABEL_ROTATION].clone(),
    )
    fields.update(changes)
    return GraspNetOutput(**fields)


# ------------------------------------------------------------------------------ training
def test_one_batch_is_overfit_through_training_step():
    torch.manual_seed(0)
    batch = synthetic_batch()
    module = GraspLitModule(StandInNet(), optimizer=OptimizerConfig(name="adam", lr=3e-3))
    with torch.no_grad():
        before = float(module.model_step(batch)[1].total)
    trainer = _trainer(max_steps=150, limit_val_batches=0)
    trainer.fit(module, train_dataloaders=_loader(batch, 150))
    with torch.no_grad():
        after = module.model_step(batch)[1]
    assert trainer.global_step == 150
    assert float(after.total) < 0.1 * before, (before, after)
    for key in LOSS_KEYS:  # every term logged on the step
        assert f"train/{key}" in trainer.callback_metrics


def test_validation_and_test_log_loss_terms_and_metrics():
    batch = synthetic_batch(seed=1)
    module = GraspLitModule(StandInNet())
    trainer = _trainer()
    (val,) = trainer.validate(module, dataloaders=_loader(batch, 2), verbose=False)
    (test,) = trainer.test(module, dataloaders=_loader(batch, 2), verbose=False)
    for stage, row in (("val", val), ("test", test)):
        for key in (*LOSS_KEYS, *METRIC_KEYS):
            assert f"{stage}/{key}" in row, f"{stage}/{key} not logged"
            assert math.isfinite(row[f"{stage}/{key}"])
    with torch.no_grad():
        loss = module.model_step(batch)[1]
    assert math.isclose(val["val/loss"], float(loss.total), rel_tol=1e-5)
    assert math.isclose(test["test/loss_normal"], float(loss.normal), rel_tol=1e-5)


def test_validation_metrics_of_a_hand_made_batch():
    labels, masks = _example()
    orthogonal = torch.tensor([1.0, 0.0, 0.0]).expand(1, 6, 3)
    net = FixedNet(_output(labels, normal=orthogonal, rotation_projected=-labels[..., 3:6]))
    (row,) = _trainer().validate(
        GraspLitModule(net), dataloaders=_loader(hand_batch(labels, masks)), verbose=False
    )
    assert row["val/category_accuracy"] == pytest.approx(1.0)
    assert row["val/normal_angle_deg"] == pytest.approx(90.0, abs=1e-4)
    assert row["val/rotation_angle_deg"] == pytest.approx(0.0, abs=1e-2)
    assert row["val/score_mae"] == pytest.approx(0.0, abs=1e-6)
    assert row["val/loss_normal"] == pytest.approx(1.0, abs=1e-6)


def test_predict_step_returns_the_network_output():
    batch = synthetic_batch(seed=2)
    module = GraspLitModule(StandInNet())
    out = module.predict_step(batch, 0)
    assert isinstance(out, GraspNetOutput)
    assert out.score.shape == (2, 128) and out.rotation_projected.shape == (2, 128, 3)
    assert torch.equal(module.predict_step(batch.points, 0).score, out.score)


@pytest.mark.xfail(
    not hasattr(GraspNetOutput, "to"),
    reason="Trainer.predict moves predictions to the CPU with apply_to_collection, which refuses "
    "a frozen dataclass without a .to(device) method",
    raises=ValueError,
    strict=True,
)
def test_trainer_predict_collects_network_outputs():
    batch = synthetic_batch(seed=2)
    module = GraspLitModule(StandInNet())
    (predicted,) = _trainer().predict(module, dataloaders=_loader(batch))
    assert torch.allclose(predicted.normal, module.predict_step(batch, 0).normal)


def test_checkpoint_round_trip_keeps_configs_and_weights(tmp_path: Path):
    loss = LossConfig(category_loss="squared_ll", normalization="mask", weights=(1, 2, 3, 4))
    optimizer = OptimizerConfig(name="adam", lr=1e-3, weight_decay=0.0, betas=(0.8, 0.99))
    scheduler = SchedulerConfig(name="step", step_size=5, gamma=0.5)
    module = GraspLitModule(StandInNet(), loss, optimizer, scheduler, category_threshold=0.3)
    trainer = _trainer(max_steps=2, limit_val_batches=0)
    trainer.fit(module, train_dataloaders=_loader(synthetic_batch(), 2))
    path = tmp_path / "module.ckpt"
    trainer.save_checkpoint(path)
    restored = GraspLitModule.load_from_checkpoint(path, net=StandInNet())
    assert restored.hparams["loss"] == loss
    assert restored.hparams["optimizer"] == optimizer
    assert restored.hparams["scheduler"] == scheduler
    assert restored.hparams["category_threshold"] == 0.3
    assert restored.loss_fn.config.weights == LossWeights(1.0, 2.0, 3.0, 4.0)
    for key, value in module.state_dict().items():
        assert torch.equal(value, restored.state_dict()[key]), key


def test_hyperparameters_reach_a_logger(tmp_path: Path):
    from lightning.pytorch.loggers import CSVLogger

    logger = CSVLogger(tmp_path, name="csv")
    trainer = _trainer(max_steps=2, limit_val_batches=0, logger=logger, log_every_n_steps=1)
    trainer.fit(GraspLitModule(StandInNet()), train_dataloaders=_loader(synthetic_batch(), 2))
    text = (Path(logger.log_dir) / "hparams.yaml").read_text()
    assert "category_loss" in text and "weight_decay" in text
    assert "train/loss_rotation" in (Path(logger.log_dir) / "metrics.csv").read_text()


def test_module_takes_only_typed_configs():
    with pytest.raises(TypeError, match="loss"):
        GraspLitModule(StandInNet(), loss={"category_loss": "bce"})  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="optimizer"):
        GraspLitModule(StandInNet(), optimizer={"lr": 1e-3})  # type: ignore[arg-type]
    with pytest.raises(LitConfigError):
        GraspLitModule(StandInNet(), category_threshold=1.0)


# ------------------------------------------------------------------------------- metrics
def test_angle_functions():
    z = torch.tensor([0.0, 0.0, 1.0])
    x = torch.tensor([1.0, 0.0, 0.0])
    assert float(normal_angle_deg(z, z)) == pytest.approx(0.0, abs=1e-2)
    assert float(normal_angle_deg(3 * x, z)) == pytest.approx(90.0)
    assert float(normal_angle_deg(-z, z)) == pytest.approx(180.0)
    assert float(rotation_angle_deg(-x, x)) == pytest.approx(0.0, abs=1e-2)
    assert float(rotation_angle_deg(z, x)) == pytest.approx(90.0)
    tilted = torch.tensor([-math.cos(math.radians(150)), 0.0, math.sin(math.radians(150))])
    assert float(rotation_angle_deg(-tilted, x)) == pytest.approx(30.0, abs=1e-4)


def test_metrics_of_perfect_predictions():
    labels, masks = _example()
    metrics = GraspMetrics()
    metrics.update(_output(labels), labels, masks)
    values = {k: float(v) for k, v in metrics.compute().items()}
    for key in ("category_accuracy", "category_precision", "category_recall"):
        assert values[key] == pytest.approx(1.0)
    for key in ("normal_angle_deg", "rotation_angle_deg", "score_mae"):
        assert values[key] == pytest.approx(0.0, abs=1e-2)


def test_metrics_of_orthogonal_and_flipped_predictions():
    labels, masks = _example()
    y = torch.tensor([0.0, 1.0, 0.0]).expand(1, 6, 3)
    metrics = GraspMetrics()
    metrics.update(_output(labels, normal=y, rotation_projected=y), labels, masks)
    values = metrics.compute()
    assert float(values["normal_angle_deg"]) == pytest.approx(90.0)
    assert float(values["rotation_angle_deg"]) == pytest.approx(90.0)
    metrics.reset()
    metrics.update(_output(labels, rotation_projected=-labels[..., LABEL_ROTATION]), labels, masks)
    assert float(metrics.compute()["rotation_angle_deg"]) == pytest.approx(0.0, abs=1e-2)


def test_metrics_count_only_masked_points():
    labels, masks = _example()
    # category P for Q_b = [1, 1, 0, 0, 1, 0]: point 1 missed, point 3 a false alarm,
    # point 5 a false alarm but without m_category
    prob = torch.tensor([0.9, 0.2, 0.1, 0.7, 0.8, 0.9])
    logits = torch.stack([torch.zeros(6), torch.logit(prob)], -1)[None]
    masks[0, 5, MASK_CATEGORY] = 0.0
    # a normal error of 60 degrees at point 0, 180 degrees at point 2 (mask 0)
    normal = labels[..., LABEL_NORMAL].clone()
    normal[0, 0] = torch.tensor([math.sin(math.radians(60)), 0.0, math.cos(math.radians(60))])
    normal[0, 2] = torch.tensor([0.0, 0.0, -1.0])
    masks[0, 2, MASK_NORMAL] = 0.0
    # a rotation error only where m_rotation = 0
    rotation = labels[..., LABEL_ROTATION].clone()
    rotation[0, 4] = torch.tensor([0.0, 1.0, 0.0])
    masks[0, 4, MASK_ROTATION] = 0.0
    # score errors 0.5 (point 1) and 0.3 (point 3, mask 0)
    score = labels[..., LABEL_SCORE].clone()
    score[0, 1] += 0.5
    score[0, 3] += 0.3
    masks[0, 3, MASK_SCORE] = 0.0
    metrics = GraspMetrics(threshold=0.5)
    out = _output(labels, score=score, category_logits=logits, normal=normal)
    metrics.update(
        GraspNetOutput(out.score, out.category_logits, out.normal, out.rotation, rotation),
        labels,
        masks,
    )
    values = {k: float(v) for k, v in metrics.compute().items()}
    # counted points 0..4: predictions [1, 0, 0, 1, 1] vs labels [1, 1, 0, 0, 1]
    assert values["category_accuracy"] == pytest.approx(3 / 5)
    assert values["category_precision"] == pytest.approx(2 / 3)
    assert values["category_recall"] == pytest.approx(2 / 3)
    assert values["normal_angle_deg"] == pytest.approx(60 / 5, abs=1e-3)
    assert values["rotation_angle_deg"] == pytest.approx(0.0, abs=1e-2)
    assert values["score_mae"] == pytest.approx(0.5 / 5, abs=1e-6)
    stricter = GraspMetrics(threshold=0.85)
    stricter.update(out, labels, masks)
    assert float(stricter.compute()["category_recall"]) == pytest.approx(1 / 3)


def test_metrics_report_fixed_thresholds_and_calibration_error():
    labels, masks = _example()
    labels[0, :, LABEL_CATEGORY] = torch.tensor([1.0, 1.0, 0.0, 0.0, 0.0, 1.0])
    prob = torch.tensor([0.95, 0.62, 0.35, 0.82, 0.1, 0.92])
    logits = torch.stack([torch.zeros(6), torch.logit(prob)], -1)[None]
    metrics = GraspMetrics()
    metrics.update(_output(labels, category_logits=logits), labels, masks)
    values = {k: float(v) for k, v in metrics.compute().items()}
    assert set(values) == set(GraspMetrics.NAMES)
    expected = {
        "t30": (3 / 5, 1.0),
        "t50": (3 / 4, 1.0),
        "t70": (2 / 3, 2 / 3),
        "t90": (1.0, 2 / 3),
    }
    for suffix, (precision, recall) in expected.items():
        assert values[f"category_precision_{suffix}"] == pytest.approx(precision)
        assert values[f"category_recall_{suffix}"] == pytest.approx(recall)
    # every point alone in its bin: the ECE is the mean |P - label|
    assert values["category_ece"] == pytest.approx(
        float((prob - labels[0, :, LABEL_CATEGORY]).abs().mean()), abs=1e-5
    )
    # a point without m_category is left out of the calibration error too
    masks[0, 1, MASK_CATEGORY] = 0.0
    metrics.reset()
    metrics.update(_output(labels, category_logits=logits), labels, masks)
    kept = torch.tensor([0, 2, 3, 4, 5])
    assert float(metrics.compute()["category_ece"]) == pytest.approx(
        float((prob[kept] - labels[0, kept, LABEL_CATEGORY]).abs().mean()), abs=1e-5
    )


# ---------------------------------------------------------------------------- optimisers
def test_configure_optimizers_returns_the_papers_sgd_by_default():
    optimizer = GraspLitModule(StandInNet()).configure_optimizers()
    assert type(optimizer) is torch.optim.SGD
    group = optimizer.param_groups[0]
    assert group["lr"] == 1e-4 and group["momentum"] == 0.9
    assert group["weight_decay"] == 2e-5 and group["nesterov"] is False


def test_configure_optimizers_uses_the_configured_values():
    net = StandInNet()
    config = OptimizerConfig(name="sgd", lr=0.01, momentum=0.5, weight_decay=1e-3, nesterov=True)
    optimizer = GraspLitModule(net, optimizer=config).configure_optimizers()
    group = optimizer.param_groups[0]
    assert (group["lr"], group["momentum"], group["weight_decay"]) == (0.01, 0.5, 1e-3)
    assert group["nesterov"] is True
    params = {id(p) for g in optimizer.param_groups for p in g["params"]}
    assert params == {id(p) for p in net.parameters()}
    adam = OptimizerConfig(name="adam", lr=1e-3, weight_decay=0.0, betas=[0.8, 0.9])
    optimizer = GraspLitModule(StandInNet(), optimizer=adam).configure_optimizers()
    assert type(optimizer) is torch.optim.Adam
    assert optimizer.param_groups[0]["betas"] == (0.8, 0.9)
    adamw = OptimizerConfig(name="adamw", lr=1e-3, weight_decay=0.05)
    optimizer = GraspLitModule(StandInNet(), optimizer=adamw).configure_optimizers()
    assert type(optimizer) is torch.optim.AdamW


def test_configure_optimizers_with_a_schedule():
    module = GraspLitModule(StandInNet(), scheduler=SchedulerConfig(name="cosine", t_max=10))
    config = module.configure_optimizers()
    assert isinstance(
        config["lr_scheduler"]["scheduler"], torch.optim.lr_scheduler.CosineAnnealingLR
    )
    assert config["lr_scheduler"]["interval"] == "epoch"
    module = GraspLitModule(
        StandInNet(), scheduler=SchedulerConfig(name="step", interval="step", step_size=3)
    )
    sched = module.configure_optimizers()["lr_scheduler"]
    assert isinstance(sched["scheduler"], torch.optim.lr_scheduler.StepLR)
    assert sched["interval"] == "step"
    with pytest.raises(LitConfigError, match="t_max"):  # no Trainer to give the run length
        GraspLitModule(
            StandInNet(), scheduler=SchedulerConfig(name="cosine")
        ).configure_optimizers()
    assert isinstance(
        GraspLitModule(StandInNet(), scheduler=SchedulerConfig()).configure_optimizers(),
        torch.optim.SGD,
    )


def test_cosine_schedule_spans_the_trainers_run():
    module = GraspLitModule(
        StandInNet(),
        optimizer=OptimizerConfig(lr=0.1),
        scheduler=SchedulerConfig(name="cosine", interval="step"),
    )
    trainer = _trainer(max_steps=4, limit_val_batches=0)
    trainer.fit(module, train_dataloaders=_loader(synthetic_batch(), 4))
    (config,) = trainer.lr_scheduler_configs
    assert config.scheduler.T_max == 4
    assert trainer.optimizers[0].param_groups[0]["lr"] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"name": "rmsprop"},
        {"lr": 0.0},
        {"lr": math.inf},
        {"momentum": 1.0},
        {"momentum": -0.1},
        {"weight_decay": -1e-5},
        {"weight_decay": "2^-5"},
        {"betas": (0.9,)},
        {"betas": (0.9, 1.0)},
        {"nesterov": True, "momentum": 0.0},
        {"nesterov": True, "name": "adam"},
    ],
)
def test_optimizer_config_rejects_bad_values(kwargs):
    with pytest.raises(LitConfigError):
        OptimizerConfig(**kwargs)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"name": "onecycle"},
        {"interval": "batch"},
        {"t_max": 0},
        {"step_size": 0},
        {"gamma": 0.0},
        {"gamma": 1.5},
        {"min_lr": -1.0},
    ],
)
def test_scheduler_config_rejects_bad_values(kwargs):
    with pytest.raises(LitConfigError):
        SchedulerConfig(**kwargs)


# -------------------------------------------------------------- with the real network
def test_training_step_with_the_tiny_graspnet(repo_root):
    nn_mod = pytest.importorskip("graspnet2.nn")
    if not hasattr(nn_mod, "GraspNet") or not (repo_root / "conf/model/tiny.yaml").is_file():
        pytest.skip("graspnet2.nn.GraspNet or conf/model/tiny.yaml is not there yet")
    torch.manual_seed(0)
    net = nn_mod.GraspNet(nn_mod.GraspNetConfig.from_yaml(repo_root / "conf/model/tiny.yaml"))
    module = GraspLitModule(net, optimizer=OptimizerConfig(name="adam", lr=1e-3))
    trainer = _trainer(max_steps=3, limit_val_batches=1)
    batch = synthetic_batch(num_points=128)
    trainer.fit(module, train_dataloaders=_loader(batch, 3), val_dataloaders=_loader(batch))
    assert math.isfinite(float(trainer.callback_metrics["train/loss"]))
    assert "val/rotation_angle_deg" in trainer.callback_metrics


def test_batches_with_neighbourhoods_reach_the_network():
    """SceneBatch.neighbourhoods (computed in the DataLoader workers) go to the GraspNet and
    give the same loss as the network computing them itself."""
    import dataclasses

    from graspnet2.nn import GraspNet, GraspNetConfig

    torch.manual_seed(0)
    net = GraspNet(GraspNetConfig.from_yaml(Path(__file__).parents[2] / "conf/model/tiny.yaml"))
    module = GraspLitModule(net).eval()
    batch = synthetic_batch(seed=4)
    with_hood = dataclasses.replace(
        batch, neighbourhoods=net.neighbourhood_plan.batch(batch.points)
    )
    _, plain = module.model_step(batch)
    _, given = module.model_step(with_hood)
    torch.testing.assert_close(given.total, plain.total, rtol=0, atol=0)
    module.train()
    torch.manual_seed(1)
    loss = module.training_step(with_hood, 0)
    loss.backward()
    assert all(p.grad is not None for p in net.parameters())
