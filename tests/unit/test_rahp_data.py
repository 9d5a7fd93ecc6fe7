"""RAHP on a fresh clone (a small test set generated when no dataset exists) and the
``rahp.check`` overrides of the analytic check."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from omegaconf import OmegaConf

import graspnet2.pipelines.rahp_data as rahp_data
from graspnet2.eval.judges.analytic import GraspCheckConfig
from graspnet2.pipelines.config import ConfigError
from graspnet2.pipelines.rahp_data import (
    apply_check_overrides,
    ensure_rahp_dataset,
    generation_commands,
    records_name,
)


def _fake_dataset(root: Path) -> Path:
    (root / "_done").mkdir(parents=True)
    (root / "_done" / "settings.json").write_text(json.dumps({}))
    return root


def _rcfg(datasets, enabled: bool, target: Path):
    return OmegaConf.create(
        {
            "datasets": [str(d) for d in datasets],
            "generate_if_missing": {
                "enabled": enabled,
                "dataset_dir": str(target),
                "run_name": "rahp_quick",
                "overrides": ["objects.limit=2", "num_scenes=1"],
            },
        }
    )


def test_existing_datasets_are_used_and_missing_ones_skipped(tmp_path) -> None:
    there = _fake_dataset(tmp_path / "a" / "dataset")
    rcfg = _rcfg([tmp_path / "missing", there], True, tmp_path / "gen")
    assert ensure_rahp_dataset(rcfg, tmp_path) == [there]


def test_a_named_dataset_without_settings_is_refused_not_replaced(tmp_path, monkeypatch) -> None:
    broken = tmp_path / "a" / "dataset"
    (broken / "_done").mkdir(parents=True)
    (broken / "train-000000.tar").write_bytes(b"")
    (broken / "dataset.json").write_text("{}")
    ran = []
    monkeypatch.setattr(rahp_data.subprocess, "run", lambda cmd, check: ran.append(cmd))
    rcfg = _rcfg([broken], True, tmp_path / "gen")
    with pytest.raises(ConfigError, match=r"rahp.datasets: .*no _done/settings.json.*recover"):
        ensure_rahp_dataset(rcfg, tmp_path)
    assert ran == []  # no fresh dataset evaluated in its place


def test_no_dataset_and_generation_off_is_a_clear_error(tmp_path) -> None:
    rcfg = _rcfg([tmp_path / "missing"], False, tmp_path / "gen")
    with pytest.raises(ConfigError, match="generate_if_missing.enabled=true"):
        ensure_rahp_dataset(rcfg, tmp_path)


def test_generation_on_without_a_folder_is_named_before_any_work(tmp_path, monkeypatch) -> None:
    rcfg = _rcfg([tmp_path / "missing"], True, tmp_path / "gen")
    rcfg.generate_if_missing.dataset_dir = None
    monkeypatch.setattr(subprocess, "run", lambda *a, **k: pytest.fail("generated anyway"))
    with pytest.raises(ConfigError, match="generate_if_missing.dataset_dir is required"):
        ensure_rahp_dataset(rcfg, tmp_path)


def test_no_dataset_generates_the_small_one_once(tmp_path, monkeypatch) -> None:
    target = tmp_path / "out" / "rahp_quick" / "dataset"
    calls: list[list[str]] = []

    def fake_run(cmd, check):
        calls.append(cmd)
        if "stage=scenes" in cmd:
            _fake_dataset(target)
        return subprocess.CompletedProcess(cmd, 0)

    monkeypatch.setattr(rahp_data.subprocess, "run", fake_run)
    rcfg = _rcfg([tmp_path / "missing"], True, target)
    assert ensure_rahp_dataset(rcfg, tmp_path / "out") == [target]
    stages = [next(c for c in cmd if c.startswith("stage=")) for cmd in calls]
    assert stages == ["stage=objects", "stage=scenes"]
    assert f"dataset_dir={target}" in calls[1] and "num_scenes=1" in calls[1]
    assert not any(c.startswith(("dataset_dir=", "num_scenes=")) for c in calls[0])
    assert all(f"paths.output_dir={tmp_path / 'out'}" in c for c in calls)
    # the next run finds it: nothing is generated again
    assert ensure_rahp_dataset(rcfg, tmp_path / "out") == [target] and len(calls) == 2


def test_generation_fails_loudly_when_nothing_was_made(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(
        rahp_data.subprocess, "run", lambda cmd, check: subprocess.CompletedProcess(cmd, 0)
    )
    with pytest.raises(ConfigError, match="holds no dataset"):
        ensure_rahp_dataset(_rcfg([], True, tmp_path / "gen"), tmp_path)


def test_the_default_fallback_uses_novel_objects_all_in_test(tmp_path) -> None:
    from hydra import compose, initialize_config_dir

    from graspnet2.pipelines.paths import CONFIG_DIR

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("evaluate", [f"paths.output_dir={tmp_path}"])
    gen = cfg.rahp.generate_if_missing
    assert gen.enabled and gen.dataset_dir == f"{tmp_path}/rahp_quick/dataset"
    assert cfg.rahp.check == {}
    objects, scenes = generation_commands(gen, tmp_path)
    assert "objects.start=500" in objects and "stage=objects" in objects
    assert "scene.split_fractions=[0.0,0.0,1.0]" in scenes


def test_check_overrides_change_one_field_and_refuse_unknown_ones() -> None:
    base = GraspCheckConfig()
    same = apply_check_overrides(base, {})
    assert same is base
    changed = apply_check_overrides(
        base, {"quality": {"mu": 0.5}, "contacts": {"pad_tolerance_m": 0.003}}
    )
    assert changed.quality.mu == 0.5 and changed.contacts.pad_tolerance_m == 0.003
    assert changed.quality.require_antipodal == base.quality.require_antipodal
    assert changed.collision == base.collision
    assert apply_check_overrides(base, {"closing": "first_touch"}).closing == "first_touch"
    with pytest.raises(ConfigError, match="unknown field"):
        apply_check_overrides(base, {"quality": {"friction": 0.5}})
    with pytest.raises(ConfigError, match="unknown key"):
        apply_check_overrides(base, {"physics": {}})
    with pytest.raises(ConfigError, match="closing"):
        apply_check_overrides(base, {"closing": "magic"})
    assert records_name("urdf", {}) == "urdf"
    a = records_name("urdf", {"quality": {"mu": 0.5}})
    assert a.startswith("urdf-check") and a != records_name("urdf", {"quality": {"mu": 0.4}})
