"""The one-GPU recipe: trainer=gpu composes, the resolved config stays in sync with
Hydra's composition, and on the CPU one training step runs through both entry points of
scripts/release_gpu.sh (train.py with Hydra; scripts/train_resolved.py without), then export."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from graspnet2.data.synthetic import write_synthetic_dataset
from graspnet2.pipelines.paths import CONFIG_DIR
from graspnet2.pipelines.plain import load_resolved, run_resolved
from tests.apps import run_app

RESOLVED = CONFIG_DIR / "resolved" / "release_gpu.yaml"
RESOLVE_OVERRIDES = [
    "+experiment=release_gpu",
    "paths.output_dir=outputs",
    "paths.root_dir=.",
    "run_dir=outputs/release_gpu/run",
]
# CPU, tiny, one step: what the test changes in the GPU recipe
TINY_STEP = [
    "trainer.accelerator=cpu",
    "trainer.max_steps=1",
    "trainer.max_epochs=1",
    "data.config.batch_size=2",
    "data.config.preprocess.num_points=256",
    "callbacks.rerun_predictions=null",
    "test=false",
]


def _compose(overrides: list[str]):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(config_name="train", overrides=overrides)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("synthetic")
    write_synthetic_dataset(root, scenes={"train": 2, "val": 1, "test": 1}, num_points=400)
    return root


def test_gpu_trainer_composes() -> None:
    cfg = _compose(["trainer=gpu"])
    assert (cfg.trainer.accelerator, cfg.trainer.devices, cfg.trainer.precision) == (
        "gpu",
        1,
        "32-true",
    )
    assert cfg.precompute_neighbourhoods and cfg.runtime.train_path == "fast"
    release = _compose(RESOLVE_OVERRIDES)
    assert release.trainer.accelerator == "gpu" and release.data.config.batch_size == 8


def test_resolved_config_is_what_hydra_composes() -> None:
    composed = OmegaConf.to_container(_compose(RESOLVE_OVERRIDES), resolve=True)
    assert load_resolved(RESOLVED) == composed, (
        "conf/resolved/release_gpu.yaml is stale: regenerate it (command in its header)"
    )


def test_one_step_without_hydra_then_export(dataset: Path, tmp_path: Path, repo_root) -> None:
    run_dir = tmp_path / "run"
    cfg = load_resolved(
        RESOLVED,
        [
            f"data.config.root={dataset}",
            "data.config.extra_roots=[]",
            "data.config.num_workers=1",  # the neighbourhoods are computed in a worker
            f"run_dir={run_dir}",
            *TINY_STEP,
        ],
    )
    assert cfg["callbacks"]["model_checkpoint"]["dirpath"] == str(run_dir / "checkpoints")
    cfg["model"] = yaml.safe_load((CONFIG_DIR / "model" / "tiny.yaml").read_text())
    run_resolved(cfg)
    last = run_dir / "checkpoints" / "last.ckpt"
    assert torch.load(last, weights_only=False)["global_step"] == 1
    out = tmp_path / "model.ckpt"
    done = run_app(repo_root / "scripts" / "export_checkpoint.py", last, out)
    assert done.returncode == 0, done.stderr[-2000:]
    assert out.is_file()


@pytest.mark.slow  # release_gpu.sh trains in a subprocess
def test_release_script_train_and_export_stages(dataset: Path, tmp_path: Path, repo_root) -> None:
    out_dir = tmp_path / "out"
    (out_dir / "urdf").mkdir(parents=True)
    (out_dir / "urdf" / "dataset").symlink_to(dataset, target_is_directory=True)
    (out_dir / "ycb").mkdir()
    (out_dir / "ycb" / "dataset").symlink_to(dataset, target_is_directory=True)
    env = dict(
        os.environ,
        PY=sys.executable,
        OUT=str(out_dir),
        CORES="2",
        MODEL=str(tmp_path / "gpu.ckpt"),
        TRAIN_ARGS=" ".join(["model=tiny", *TINY_STEP]),
    )
    done = subprocess.run(
        ["bash", str(repo_root / "scripts" / "release_gpu.sh"), "train", "export"],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert "DataLoader workers 1" in done.stdout
    assert (tmp_path / "gpu.ckpt").is_file()
