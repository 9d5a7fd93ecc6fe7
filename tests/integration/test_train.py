"""train.py: every experiment composes and instantiates; fit, checkpoint, resume, DDP, multirun."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from graspnet2.data.synthetic import write_synthetic_dataset
from graspnet2.pipelines.paths import CONFIG_DIR
from graspnet2.pipelines.train import build_module, run

# datagen (ycb) and evaluate (eval_*) experiments are composed by their own apps' tests
EXPERIMENTS = sorted(
    p.stem
    for p in (CONFIG_DIR / "experiment").glob("*.yaml")
    if p.stem != "ycb" and not p.stem.startswith("eval_")
)
TINY = [
    "model=tiny",
    "data.config.batch_size=2",
    "data.config.num_workers=0",
    "data.config.preprocess.num_points=256",
    "callbacks.rerun_predictions.num_samples=1",
    "trainer.log_every_n_steps=1",
    "generate_if_missing.enabled=false",
]


def _compose(overrides: list[str]):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(config_name="train", overrides=overrides)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("synthetic")
    # one scene per shard, so that 2 DDP ranks each get shards of every split
    write_synthetic_dataset(
        root, scenes={"train": 4, "val": 2, "test": 2}, num_points=400, scenes_per_shard=1
    )
    return root


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_experiment_composes_and_instantiates(experiment: str, tmp_path: Path) -> None:
    cfg = _compose(
        [f"+experiment={experiment}", f"paths.output_dir={tmp_path}", f"run_dir={tmp_path}/run"]
    )
    datamodule = instantiate(cfg.data)
    module = build_module(cfg)
    if cfg.trainer.accelerator == "gpu" and not torch.cuda.is_available():
        cfg.trainer.accelerator = "cpu"  # GPU experiments (release_gpu) instantiate on a CPU too
    trainer = instantiate(cfg.trainer, logger=False, enable_checkpointing=False, callbacks=[])
    num_params = sum(p.numel() for p in module.net.parameters())
    if experiment.startswith("baseline_"):  # candidate classifiers of issue 7 (CPU-small)
        assert type(module).__name__ == "CandidateLitModule" and num_params > 10_000
    else:
        assert datamodule.config.preprocess.num_points == 8192
        assert num_params > 100_000
    assert trainer.max_epochs >= 1


def _train_cfg(dataset: Path, out: Path, *extra: str, run_dir: str = "run"):
    # run_dir is what @hydra.main sets to the Hydra run directory
    overrides = [
        f"data.config.root={dataset}",
        f"paths.output_dir={out}",
        f"run_dir={out / run_dir}",
    ]
    return _compose([*overrides, *TINY, *extra])


def test_fit_checkpoint_config_and_resume(dataset: Path, tmp_path: Path) -> None:
    metrics = run(_train_cfg(dataset, tmp_path, "trainer.max_epochs=2"))
    run_dir = tmp_path / "run"
    assert (run_dir / "config.yaml").is_file()
    assert (run_dir / "checkpoints" / "last.ckpt").is_file()
    assert list((run_dir / "rerun").glob("val_epoch*.rrd"))
    assert "val/loss" in metrics and "test/loss" in metrics
    checkpoint = torch.load(run_dir / "checkpoints" / "last.ckpt", weights_only=False)
    first = checkpoint["global_step"]
    assert checkpoint["hyper_parameters"]["net_config"]["backbone"]["sa"]  # rebuildable net
    last = run_dir / "checkpoints" / "last.ckpt"
    resumed = _train_cfg(
        dataset, tmp_path, "trainer.max_epochs=3", f"ckpt_path={last}", "test=false", run_dir="run2"
    )
    run(resumed)
    second = torch.load(tmp_path / "run2" / "checkpoints" / "last.ckpt", weights_only=False)[
        "global_step"
    ]
    assert second > first  # training continued from the checkpoint, not from scratch


def _cli(args: list[str], repo_root: Path, timeout: int = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(repo_root / "train.py"), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_ddp_two_cpu_processes(dataset: Path, tmp_path: Path, repo_root: Path) -> None:
    out = _cli(
        [
            f"data.config.root={dataset}",
            f"paths.output_dir={tmp_path}",
            *TINY,
            "trainer=ddp",
            "trainer.devices=2",
            "trainer.max_epochs=1",
            "test=false",
        ],
        repo_root,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert "gloo" in (out.stdout + out.stderr).lower() or "ddp" in (out.stdout + out.stderr).lower()
    assert list(tmp_path.glob("train/runs/*/checkpoints/last.ckpt"))


def test_multirun_sweep(dataset: Path, tmp_path: Path, repo_root: Path) -> None:
    out = _cli(
        [
            "-m",
            f"data.config.root={dataset}",
            f"paths.output_dir={tmp_path}",
            *TINY,
            "trainer.max_steps=2",
            "trainer.max_epochs=1",
            "test=false",
            "lit.optimizer.lr=1e-3,1e-2",
        ],
        repo_root,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert len(list(tmp_path.glob("train/multiruns/*/*/checkpoints/last.ckpt"))) == 2
