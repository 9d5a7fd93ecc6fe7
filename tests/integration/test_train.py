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
    # the baselines' candidate classifiers and the cascade's (CPU-small)
    if experiment.startswith("baseline_") or experiment == "cascade_classifier":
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
    # the grasp metric that chooses checkpoints, and the throughput of the model card
    assert 0.0 <= metrics["val/top5_precision"] <= 1.0
    assert 0.0 <= metrics["test/top5_precision"] <= 1.0
    best = [p for p in (run_dir / "checkpoints").glob("epoch*.ckpt")]
    assert best and all(
        "top5_precision" in str(torch.load(p, weights_only=False)["callbacks"]) for p in best
    )
    header = next((run_dir / "csv").rglob("metrics.csv")).read_text().splitlines()[0]
    assert "train/samples" in header.split(",")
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


def _net_state(path: Path) -> dict[str, torch.Tensor]:
    return torch.load(path, weights_only=True)["state_dict"]


FAST_FIT = ["test=false", "callbacks.rerun_predictions=null", "model.head.dropout=0.5"]


def test_last_checkpoint_is_written_at_every_epoch(dataset: Path, tmp_path: Path) -> None:
    # ModelCheckpoint's own save_last writes only when a top-k checkpoint is saved: with a
    # monitor that never improves after epoch 0, last.ckpt stayed at epoch 0
    run(
        _train_cfg(
            dataset,
            tmp_path,
            "trainer.max_epochs=3",
            "callbacks.model_checkpoint.monitor=epoch",
            "callbacks.model_checkpoint.save_top_k=1",
            *FAST_FIT,
        )
    )
    last = torch.load(tmp_path / "run" / "checkpoints" / "last.ckpt", weights_only=True)
    assert last["epoch"] == 2  # the final epoch (0-based), whatever the monitored value did
    assert last["global_step"] > 0
    assert len(list((tmp_path / "run" / "checkpoints").glob("epoch*.ckpt"))) == 1


def test_resume_last_continues_the_run_in_its_folder_exactly(dataset: Path, tmp_path: Path) -> None:
    # uninterrupted: 4 epochs
    whole = tmp_path / "whole"
    run(_train_cfg(dataset, whole, "trainer.max_epochs=4", *FAST_FIT))
    # interrupted after 2 epochs, then `ckpt_path=last` (a new Hydra folder "second" is given)
    parts = tmp_path / "parts"
    run(_train_cfg(dataset, parts, "trainer.max_epochs=2", *FAST_FIT, run_dir="runs/first"))
    first_step = torch.load(parts / "runs/first/checkpoints/last.ckpt", weights_only=True)[
        "global_step"
    ]
    cfg = _train_cfg(
        dataset,
        parts,
        "trainer.max_epochs=4",
        "ckpt_path=last",
        "run_name=.",
        *FAST_FIT,
        run_dir="runs/second",
    )
    run(cfg)
    assert not (parts / "runs/second").exists()  # it went on in the run it resumed
    last = parts / "runs/first/checkpoints/last.ckpt"
    resumed = torch.load(last, weights_only=True)
    reference = torch.load(whole / "run/checkpoints/last.ckpt", weights_only=True)
    assert resumed["epoch"] == reference["epoch"] == 3
    assert resumed["global_step"] == reference["global_step"] == 2 * first_step
    # the top-k history carried over: the best checkpoints of both parts are known to it
    state = next(v for k, v in resumed["callbacks"].items() if "val/top5_precision" in k)
    assert len(state["best_k_models"]) == 2
    assert all(Path(p).parent == last.parent for p in state["best_k_models"])
    # and training was the same as without the interruption (dropout included)
    for key, value in reference["state_dict"].items():
        assert torch.equal(value, resumed["state_dict"][key]), key


def test_ckpt_path_last_without_a_checkpoint_says_why(dataset: Path, tmp_path: Path) -> None:
    from graspnet2.pipelines.config import ConfigError

    with pytest.raises(ConfigError, match="no training run named run_name=nothing"):
        run(_train_cfg(dataset, tmp_path, "ckpt_path=last", "run_name=nothing"))
    (tmp_path / "nothing" / "runs" / "killed_early").mkdir(parents=True)
    with pytest.raises(ConfigError, match="not saved a checkpoint yet"):
        run(_train_cfg(dataset, tmp_path, "ckpt_path=last", "run_name=nothing"))
    from graspnet2.inference import CheckpointError

    notes = tmp_path / "notes.ckpt"
    notes.write_text("epoch 3 looked good")
    with pytest.raises(CheckpointError, match="is not a PyTorch checkpoint"):
        run(_train_cfg(dataset, tmp_path, f"ckpt_path={notes}"))


def test_a_mistyped_dataset_root_is_an_error_not_a_new_dataset(
    dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from graspnet2.pipelines import train as train_pipeline
    from graspnet2.pipelines.config import ConfigError

    calls = []
    monkeypatch.setattr(train_pipeline.subprocess, "run", lambda *a, **k: calls.append(a))
    typo = dataset.parent / (dataset.name + "x")
    overrides = [o for o in TINY if not o.startswith("generate_if_missing")]
    cfg = _compose(
        [f"data.config.root={typo}", f"paths.output_dir={tmp_path}", f"run_dir={tmp_path}/r"]
        + overrides
    )
    assert cfg.generate_if_missing.enabled  # on by default, yet only for its own directory
    with pytest.raises(ConfigError, match=f"no scene shards in {typo}.*did you mean {dataset}"):
        run(cfg)
    assert not calls and not typo.exists()
    extra = _compose(
        [f"data.config.root={dataset}", f"data.config.extra_roots=[{typo}]"]
        + [f"paths.output_dir={tmp_path}", f"run_dir={tmp_path}/r", *overrides]
    )
    with pytest.raises(ConfigError, match="extra_roots: no scene shards.*did you mean"):
        run(extra)


def test_wrong_value_types_and_unknown_keys_are_named(dataset: Path, tmp_path: Path) -> None:
    from graspnet2.pipelines.config import ConfigError

    with pytest.raises(ConfigError, match="trainer.max_epochs='abc': expected an integer"):
        run(_train_cfg(dataset, tmp_path, "trainer.max_epochs=abc"))
    with pytest.raises(ConfigError, match="data.config.batch_size='two'"):
        run(_train_cfg(dataset, tmp_path, "data.config.batch_size=two"))
    with pytest.raises(ConfigError, match="trainer.limit_train_batch: unknown key.*did you mean"):
        run(_train_cfg(dataset, tmp_path, "+trainer.limit_train_batch=2"))


def _cli(args: list[str], repo_root: Path, timeout: int = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(repo_root / "train.py"), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.mark.slow  # two DDP processes in a train.py subprocess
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


@pytest.mark.slow  # a two-run Hydra multirun in a train.py subprocess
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


@pytest.mark.slow
def test_kill_9_and_ckpt_path_last_lose_nothing(
    dataset: Path, tmp_path: Path, repo_root: Path
) -> None:
    """The issue's reproduction through train.py: kill -9 after the first checkpoint, then
    the same command with ckpt_path=last ends with last.ckpt at the final step, in one run
    folder, with the weights of a run that was never interrupted."""
    import os
    import signal
    import time

    from graspnet2.inference.checkpoint import load_checkpoint_file

    args = [
        f"data.config.root={dataset}",
        *TINY,
        "model.head.dropout=0.5",
        "trainer.max_epochs=12",
        "test=false",
        "callbacks.rerun_predictions=null",
    ]
    whole = _cli([*args, f"paths.output_dir={tmp_path / 'whole'}"], repo_root, timeout=900)
    assert whole.returncode == 0, whole.stderr[-3000:]
    reference = load_checkpoint_file(
        next((tmp_path / "whole").glob("train/runs/*/checkpoints/last.ckpt"))
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    out = tmp_path / "killed"
    cmd = [sys.executable, str(repo_root / "train.py"), *args, f"paths.output_dir={out}"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 600
    while not list(out.glob("train/runs/*/checkpoints/last.ckpt")):
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.2)
    time.sleep(1.0)  # into the next epoch
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    resumed = _cli([*args, f"paths.output_dir={out}", "ckpt_path=last"], repo_root, timeout=900)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    runs = list((out / "train" / "runs").iterdir())
    assert len(runs) == 1  # the resumed run went on in its own folder
    last = load_checkpoint_file(runs[0] / "checkpoints" / "last.ckpt")
    assert last["epoch"] == reference["epoch"] == 11
    assert last["global_step"] == reference["global_step"]
    for key, value in reference["state_dict"].items():
        assert torch.equal(value, last["state_dict"][key]), key
