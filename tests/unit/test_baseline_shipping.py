"""The shipped baselines: slim checkpoints, config defaults that work from any directory, clear
errors for a missing checkpoint, and baseline training through the train pipeline."""

from __future__ import annotations

from pathlib import Path

import lightning as L
import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from graspnet2.baselines.candidate_data import CandidateDataModule, CandidateDataset
from graspnet2.baselines.candidates import CandidateDataConfig
from graspnet2.baselines.errors import BaselineError
from graspnet2.baselines.export import MAX_SHIPPED_BYTES, export_baseline
from graspnet2.baselines.networks import PointNetClassifier
from graspnet2.baselines.planners import (
    GQCNNPlanner,
    PointNetGPDPlanner,
    load_baseline,
    planner_from_checkpoint,
)
from graspnet2.baselines.training import CandidateLitModule
from graspnet2.eval.grasp_planner import PlannerInput
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.pipelines.config import ConfigError
from graspnet2.pipelines.grasp_planners import build_planner
from graspnet2.pipelines.paths import CONFIG_DIR, ROOT_DIR

GRIPPER = GripperSpec()


def _compose(name: str, overrides: list[str]):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(config_name=name, overrides=overrides)


def _tiny_training_checkpoint(tmp_path: Path) -> Path:
    rng = np.random.default_rng(0)
    arrays = {
        "points": rng.uniform(-1, 1, (64, 16, 3)).astype(np.float32),
        "label": (rng.random(64) < 0.5).astype(np.float32),
    }
    dm = CandidateDataModule(CandidateDataConfig(root=tmp_path, kind="pointnetgpd", batch_size=16))
    dm.data = {k: CandidateDataset(arrays, "pointnetgpd") for k in ("train", "val")}
    dm.gripper = GRIPPER.to_dict()
    module = CandidateLitModule(PointNetClassifier(), optimizer={"name": "adam", "lr": 1e-3})
    trainer = L.Trainer(
        max_steps=2,
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        num_sanity_val_steps=0,
        limit_val_batches=1,
    )
    trainer.fit(module, datamodule=dm)
    path = tmp_path / "train.ckpt"
    trainer.save_checkpoint(path)
    return path


def test_export_keeps_the_network_drops_the_optimiser_and_loads_weights_only(tmp_path) -> None:
    src = _tiny_training_checkpoint(tmp_path)
    assert "optimizer_states" in torch.load(src, weights_only=True)
    dst = tmp_path / "models" / "pointnetgpd.ckpt"
    export_baseline(src, dst, metrics={"val/ap": 0.5}, provenance={"run": "x"})
    slim = torch.load(dst, map_location="cpu", weights_only=True)
    assert set(slim) == {"state_dict", "baseline", "metrics", "provenance"}
    assert slim["metrics"] == {"val/ap": 0.5} and slim["provenance"]["run"] == "x"
    assert dst.stat().st_size < src.stat().st_size
    a, _ = load_baseline(src)
    b, spec = load_baseline(dst, "pointnetgpd")
    assert spec["gripper"] == GRIPPER.to_dict()
    x = torch.zeros(2, 16, 3)
    torch.testing.assert_close(a(x), b(x))
    assert isinstance(planner_from_checkpoint(dst, num_samples=5), PointNetGPDPlanner)


def test_export_refuses_a_file_over_the_limit_and_a_foreign_file(tmp_path) -> None:
    src = _tiny_training_checkpoint(tmp_path)
    with pytest.raises(BaselineError, match="allowed"):
        export_baseline(src, tmp_path / "big.ckpt", max_bytes=1000)
    assert not (tmp_path / "big.ckpt").exists()
    torch.save({"state_dict": {}}, tmp_path / "foreign.ckpt")
    with pytest.raises(BaselineError, match="not a baseline checkpoint"):
        export_baseline(tmp_path / "foreign.ckpt", tmp_path / "out.ckpt")


@pytest.mark.parametrize("kind", ["pointnetgpd", "gqcnn"])
def test_missing_checkpoint_is_a_clear_config_error(kind: str, tmp_path) -> None:
    cfg = _compose(
        "evaluate", [f"grasp_planner={kind}", f"grasp_planner.checkpoint={tmp_path}/none.ckpt"]
    )
    with pytest.raises(ConfigError, match=f"no {kind} checkpoint at .*none.ckpt.*baseline_{kind}"):
        build_planner(cfg.grasp_planner)


@pytest.mark.parametrize("kind", ["pointnetgpd", "gqcnn"])
def test_shipped_checkpoints_are_the_defaults_from_any_directory(
    kind: str, tmp_path, monkeypatch
) -> None:
    monkeypatch.chdir(tmp_path)  # the config must not depend on the working directory
    cfg = _compose("evaluate", [f"grasp_planner={kind}", "grasp_planner.num_samples=20"])
    path = Path(cfg.grasp_planner.checkpoint)
    assert path.is_absolute() and path == ROOT_DIR / "models" / "baselines" / f"{kind}.ckpt"
    assert path.is_file() and path.stat().st_size <= MAX_SHIPPED_BYTES
    slim = torch.load(path, map_location="cpu", weights_only=True)
    assert "optimizer_states" not in slim and "val/ap" in slim["metrics"]
    planner = build_planner(cfg.grasp_planner)
    assert isinstance(planner, PointNetGPDPlanner if kind == "pointnetgpd" else GQCNNPlanner)
    rng = np.random.default_rng(0)
    ground = np.column_stack([rng.uniform(-0.1, 0.1, (2000, 2)), np.zeros(2000)])
    box = rng.uniform([-0.015, -0.03, 0.0], [0.015, 0.03, 0.04], (3000, 3))
    grasps = planner(PlannerInput(np.concatenate([ground, box]), seed=0))
    assert np.all(np.diff(grasps.category_prob) <= 0)


def test_train_pipeline_fits_a_baseline(tmp_path, monkeypatch) -> None:
    """train.py +experiment=baseline_pointnetgpd runs end to end (the scene datamodule's
    neighbourhood plan must not be passed to the candidate datamodule)."""
    import graspnet2.baselines.candidate_data as lb
    import graspnet2.pipelines.train as train_pipeline
    from graspnet2.pipelines.train import run

    rng = np.random.default_rng(0)

    def fake_candidates(config, split):
        return {
            "points": rng.uniform(-1, 1, (48, 16, 3)).astype(np.float32),
            "label": (rng.random(48) < 0.5).astype(np.float32),
            "gripper": np.array(__import__("json").dumps(GRIPPER.to_dict())),
        }

    monkeypatch.setattr(lb, "load_candidates", fake_candidates)
    monkeypatch.setattr(lb.CandidateDataModule, "_has_split", lambda self, split: True)
    monkeypatch.setattr(train_pipeline, "ensure_dataset", lambda cfg: Path(cfg.data.config.root))
    cfg = _compose(
        "train",
        [
            "+experiment=baseline_pointnetgpd",
            f"paths.output_dir={tmp_path}",
            f"run_dir={tmp_path}/run",
            f"data.config.root={tmp_path}",
            "data.config.batch_size=16",
            "trainer.max_epochs=1",
            "test=false",
            "logger={}",
        ],
    )
    metrics = run(cfg)
    assert "val/ap" in metrics
    last = tmp_path / "run" / "checkpoints" / "last.ckpt"
    export_baseline(last, tmp_path / "slim.ckpt")
    assert isinstance(planner_from_checkpoint(tmp_path / "slim.ckpt"), PointNetGPDPlanner)


def test_the_shipped_cascade_reads_its_own_classifier_with_the_grown_region(
    tmp_path, monkeypatch
) -> None:
    from graspnet2.baselines.cascade import CascadePlanner

    monkeypatch.chdir(tmp_path)
    cfg = _compose("evaluate", ["grasp_planner=cascade"])
    path = Path(cfg.grasp_planner.rerank.classifier_checkpoint)
    assert path == ROOT_DIR / "models" / "baselines" / "cascade_classifier.ckpt"
    assert path.is_file() and path.stat().st_size <= MAX_SHIPPED_BYTES
    planner = build_planner(cfg.grasp_planner)
    assert isinstance(planner, CascadePlanner)
    # trained on the network's proposals with the region grown by 2 cm: the planner must read
    # its grasps' points the same way
    stage = planner.reranker
    assert stage.features.context_m == pytest.approx(0.02)
    assert stage.top_k == 32 and stage.classifier_weight == 16.0
    # predict.py applies the same stage by default (one group, conf/rerank/cascade.yaml)
    assert OmegaConf.to_container(_compose("predict", []).rerank, resolve=True) == (
        OmegaConf.to_container(cfg.grasp_planner.rerank, resolve=True)
    )


def test_a_cascade_without_its_classifier_stage_says_which_planner_to_use(
    tmp_path, monkeypatch
) -> None:
    from graspnet2.pipelines.config import ConfigError

    monkeypatch.chdir(tmp_path)
    cfg = _compose("evaluate", ["grasp_planner=cascade", "rerank@grasp_planner.rerank=none"])
    # the name no longer needs the stage's keys to resolve
    assert OmegaConf.to_container(cfg.grasp_planner, resolve=True)["name"] == (
        "graspnet2_cascade_knone_wnone"
    )
    with pytest.raises(ConfigError, match="for the network alone use grasp_planner=network"):
        build_planner(cfg.grasp_planner)
