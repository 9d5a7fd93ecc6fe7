"""Self-distillation of the symmetry average (lit/distill.py, ``lit.distill`` of train.py)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from graspnet2.data.datamodule import collate_scenes
from graspnet2.data.synthetic import random_scene_sample
from graspnet2.data.transforms import PreprocessConfig, preprocess, sample_rng
from graspnet2.lit import DistillConfig, GraspLitModule, LitConfigError, OptimizerConfig
from graspnet2.lit.distill import distill_term, freeze
from graspnet2.nn import GraspNet
from graspnet2.pipelines.config import ConfigError
from graspnet2.pipelines.paths import CONFIG_DIR
from graspnet2.pipelines.train import attach_distill_teacher, build_module
from tests.unit.test_rotation_head import _bins_config
from tests.unit.test_symmetries import _cloud, _OpeningRule, _radial

CONFIG = DistillConfig(weight=1.0, teacher_checkpoint="teacher.ckpt", passes=4)


def _batch(n: int = 2):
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


def test_the_settings_are_checked() -> None:
    assert DistillConfig().weight == 0  # off by default
    with pytest.raises(LitConfigError, match="teacher_checkpoint"):
        DistillConfig(weight=1.0)
    with pytest.raises(LitConfigError, match="passes"):
        DistillConfig(weight=1.0, teacher_checkpoint="t.ckpt", passes=1)


def test_an_equivariant_teacher_pulls_nowhere_when_the_student_says_the_same() -> None:
    # the averaged answer of an equivariant network is its one-pass answer: a student that
    # says exactly that gets no gradient from the term (sigmoid(l) - target = 0)
    teacher, points = _OpeningRule(_radial), _cloud()
    out = teacher(points)
    logits = out.rotation_bin_logits.clone().requires_grad_(True)
    student = dataclasses.replace(out, rotation_bin_logits=logits)
    masks = torch.ones(1, points.shape[1], 4)
    distill_term(student, teacher, points, masks, CONFIG).backward()
    assert logits.grad is not None and logits.grad.abs().max() < 1e-6
    # another student is pulled towards the teacher's bins
    other = dataclasses.replace(out, rotation_bin_logits=torch.zeros_like(logits))
    assert distill_term(other, teacher, points, masks, CONFIG) > 0.1


def test_only_labelled_or_confident_points_count() -> None:
    teacher, points = _OpeningRule(_radial), _cloud()
    out = teacher(points)
    wrong = dataclasses.replace(out, rotation_bin_logits=-out.rotation_bin_logits)
    masks = torch.zeros(1, points.shape[1], 4)
    strict = dataclasses.replace(CONFIG, min_teacher_prob=0.999)
    # no rotation label and no confident point: nothing to distil, a zero that keeps the graph
    assert float(distill_term(wrong, teacher, points, masks, strict)) == 0.0
    masks[0, :5, 1] = 1.0  # MASK_ROTATION at five points
    assert float(distill_term(wrong, teacher, points, masks, strict)) > 0.1


def test_the_module_adds_the_weighted_term_and_the_teacher_stays_frozen() -> None:
    torch.manual_seed(0)
    batch = _batch()
    student, teacher = GraspNet(_bins_config(12)), GraspNet(_bins_config(12))
    config = dataclasses.replace(CONFIG, weight=2.0)
    module = GraspLitModule(student, optimizer=OptimizerConfig(name="adam"), distill=config)
    module.train()
    with pytest.raises(LitConfigError, match="no teacher is attached"):
        module.training_step(batch, 0)
    module.attach_teacher(teacher)
    assert not any(k.startswith("_teacher") for k in module.state_dict())
    assert all(p is not q for p in module.parameters() for q in teacher.parameters())
    before = {k: v.clone() for k, v in teacher.state_dict().items()}
    total = module.training_step(batch, 0)
    output, loss = module.model_step(batch)
    term = distill_term(output, freeze(teacher), batch.points, batch.masks, config)
    assert torch.allclose(total, loss.total + 2.0 * term, atol=1e-5)
    assert not teacher.training
    total.backward()
    assert all(p.grad is None for p in teacher.parameters())
    for k, v in teacher.state_dict().items():  # eval mode: no BatchNorm statistics moved
        assert torch.equal(v, before[k]), k


def test_train_py_attaches_the_teacher_from_its_checkpoint(tmp_path) -> None:
    overrides = ["model=tiny"]
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        torch.manual_seed(1)
        saved = build_module(compose("train", overrides))
        path = tmp_path / "teacher.ckpt"
        torch.save({"state_dict": saved.state_dict()}, path)
        torch.manual_seed(2)
        cfg = compose(
            "train",
            [*overrides, "lit.distill.weight=1.0", f"lit.distill.teacher_checkpoint={path}"],
        )
        module = build_module(cfg)
        broken = build_module(
            compose(
                "train",
                [*overrides, "lit.distill.weight=1.0", "lit.distill.teacher_checkpoint=nope"],
            )
        )
    attach_distill_teacher(module)
    (teacher,) = module._teacher
    for k, v in teacher.state_dict().items():
        assert torch.equal(v, saved.net.state_dict()[k]), k
    assert any(
        not torch.equal(v, teacher.state_dict()[k]) for k, v in module.net.state_dict().items()
    )
    with pytest.raises(ConfigError, match="lit.distill.teacher_checkpoint=nope"):
        attach_distill_teacher(broken)
