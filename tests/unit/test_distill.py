"""Self-distillation of the symmetry average (lit/distill.py, ``lit.distill`` of train.py)."""

from __future__ import annotations

import dataclasses

import pytest
import torch
from hydra import compose, initialize_config_dir

from graspnet2.lit import DistillConfig, GraspLitModule, LitConfigError, OptimizerConfig
from graspnet2.lit.distill import distill_term, freeze
from graspnet2.nn import GraspNet
from graspnet2.nn.symmetries import symmetric_output
from graspnet2.pipelines.config import ConfigError
from graspnet2.pipelines.paths import CONFIG_DIR
from graspnet2.pipelines.train import build_module
from graspnet2.pipelines.weights import attach_distill_teacher
from tests.unit.test_rotation_head import _bins_config, bin_batch
from tests.unit.test_symmetries import _cloud, _input_x, _OpeningRule, _radial

CONFIG = DistillConfig(weight=1.0, teacher_checkpoint="teacher.ckpt", passes=4)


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


def test_the_target_is_the_teachers_average_over_the_turns() -> None:
    # a teacher that prefers its input's x axis: one pass says x, the four turns' average
    # says x and y alike (test_symmetries), and that average is what the student is pulled to
    teacher, points = _OpeningRule(_input_x), _cloud()
    one = teacher(points)
    along_x, along_y = 5, 0  # the bins 7.5 deg off +x and off -y (frame e1 = -y, e2 = +x)
    p = torch.sigmoid(one.rotation_bin_logits)
    assert torch.all(p[..., along_x] > p[..., along_y] + 0.5)
    masks = torch.ones(1, points.shape[1], 4)
    # (the term is a mean over 64 points x 12 bins: a gradient element is (p - target) / 768)
    # the student that says the teacher's single pass is pulled away from it ...
    logits = one.rotation_bin_logits.clone().requires_grad_(True)
    distill_term(
        dataclasses.replace(one, rotation_bin_logits=logits), teacher, points, masks, CONFIG
    ).backward()
    assert logits.grad is not None and logits.grad.abs().max() > 1e-4
    # ... towards the hand-made average of the four turned answers, where it is at rest
    mean = symmetric_output(teacher, points, 4)
    target = torch.sigmoid(mean.rotation_bin_logits)
    assert torch.allclose(target[..., along_x], target[..., along_y], atol=1e-5)
    at_rest = torch.logit(target).clone().requires_grad_(True)
    distill_term(
        dataclasses.replace(one, rotation_bin_logits=at_rest), teacher, points, masks, CONFIG
    ).backward()
    assert at_rest.grad is not None and at_rest.grad.abs().max() < 1e-7
    # with two passes (identity and half turn, both keep the x line) the target is x again
    two = dataclasses.replace(CONFIG, passes=2)
    logits.grad = None
    distill_term(
        dataclasses.replace(one, rotation_bin_logits=logits), teacher, points, masks, two
    ).backward()
    assert logits.grad.abs().max() < 1e-7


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
    batch = bin_batch(2)
    student, teacher = GraspNet(_bins_config(12)), GraspNet(_bins_config(12))
    config = dataclasses.replace(CONFIG, weight=2.0)
    module = GraspLitModule(student, optimizer=OptimizerConfig(name="adam"), distill=config)
    with pytest.raises(LitConfigError, match="no teacher is attached"):
        module.train().training_step(batch, 0)
    module.attach_teacher(teacher)
    module.train()  # as Lightning does at fit start and after each validation
    assert not teacher.training
    assert not any(k.startswith("_teacher") for k in module.state_dict())
    assert {id(p) for p in module.parameters()}.isdisjoint(id(q) for q in teacher.parameters())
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
    overrides = ["model=tiny", "+model.head.rotation_bins=12"]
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


def test_a_regression_head_is_refused_before_training(tmp_path) -> None:
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(
            "train",
            ["model=tiny", "lit.distill.weight=1.0", f"lit.distill.teacher_checkpoint={tmp_path}"],
        )
        module = build_module(cfg)
    with pytest.raises(ConfigError, match="model=bins"):
        attach_distill_teacher(module)
