"""``init_weights``: a new training run that starts from another run's network weights."""

from __future__ import annotations

import pytest
import torch
from hydra import compose, initialize_config_dir

from graspnet2.pipelines.config import ConfigError
from graspnet2.pipelines.paths import CONFIG_DIR
from graspnet2.pipelines.train import build_module, load_initial_weights


def module(*overrides: str):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return build_module(compose(config_name="train", overrides=["model=tiny", *overrides]))


def test_the_network_starts_from_the_checkpoint_weights(tmp_path) -> None:
    torch.manual_seed(0)
    trained = module()
    torch.manual_seed(1)
    fresh = module()
    before = {k: v.clone() for k, v in fresh.net.state_dict().items()}
    assert any(not torch.equal(v, trained.net.state_dict()[k]) for k, v in before.items())
    path = tmp_path / "run.ckpt"  # a Lightning checkpoint: the module's keys, net. first
    torch.save({"state_dict": trained.state_dict(), "global_step": 7}, path)
    load_initial_weights(fresh, path)
    for k, v in fresh.net.state_dict().items():
        assert torch.equal(v, trained.net.state_dict()[k]), k


def test_another_network_or_a_broken_file_is_named(tmp_path) -> None:
    path = tmp_path / "run.ckpt"
    torch.save({"state_dict": module().state_dict()}, path)
    with pytest.raises(ConfigError, match="not this run's model"):
        load_initial_weights(module("model=paper"), path)
    junk = tmp_path / "junk.ckpt"
    junk.write_text("not a checkpoint")
    with pytest.raises(ConfigError, match="init_weights=.*junk.ckpt"):
        load_initial_weights(module(), junk)
