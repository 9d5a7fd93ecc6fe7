"""validate_config: keys no config defines, values of the wrong type, keywords a class lacks."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import pytest
import yaml
from hydra import compose, initialize_config_dir

from graspnet2.pipelines.config import (
    ConfigError,
    check_instantiated_nodes,
    check_overrides,
    check_values,
    to_dataclass,
    value_matches,
)
from graspnet2.pipelines.paths import CONFIG_DIR
from graspnet2.pipelines.renamed_keys import check_renamed_overrides, renamed_record
from tests.apps import run_app

REPO = Path(__file__).resolve().parents[2]


def _added(config_name: str, overrides: list[str]) -> None:
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name=config_name, overrides=overrides)
        check_overrides(cfg, overrides, config_name)


@pytest.mark.parametrize(
    "config_name, override, words",
    [
        ("datagen", "+num_scene=5", "unknown key 'num_scene' .*did you mean num_scenes"),
        ("datagen", "++num_scene=5", "unknown key 'num_scene'"),
        ("datagen", "+shard.idx=1", "unknown key 'shard.idx'.*Valid keys in shard"),
        ("train", "+epochs=3", "unknown key 'epochs'"),
        ("predict", "+exports.acronym_offset=0.1", "unknown key 'exports.acronym_offset'"),
        ("evaluate", "+clutter.round=3", "did you mean rounds"),
        # a key at the wrong level names where it belongs
        ("predict", "+device=cuda", "it is a key of predictor: write predictor.device=cuda"),
        ("evaluate", "+max_views=3", r"write rahp.max_views=3"),
    ],
)
def test_an_added_key_no_config_defines_is_refused(config_name, override, words) -> None:
    with pytest.raises(ConfigError, match=words):
        _added(config_name, [override])


@pytest.mark.parametrize(
    "config_name, overrides",
    [
        ("train", ["+experiment=quickstart"]),  # a config group
        ("train", ["+trainer.limit_train_batches=5"]),  # a keyword of an instantiated class
        ("train", ["+callbacks.stop={_target_: lightning.pytorch.callbacks.EarlyStopping}"]),
        ("evaluate", ["+clutter.world.gripper.finger_force_n=20"]),  # a node meant for additions
        ("evaluate", ["+rahp.config.target_precision=0.9"]),
        ("datagen", ["+hydra.job.env_set.X=1"]),
    ],
)
def test_legitimate_additions_pass(config_name, overrides) -> None:
    _added(config_name, overrides)


@pytest.mark.parametrize(
    "config_name, override, words",
    [
        ("datagen", "num_scenes=abc", "num_scenes='abc': expected an integer \\(default: 20\\)"),
        ("datagen", "overwrite=maybe", "overwrite='maybe': expected true or false"),
        ("datagen", "seed=1.5", "seed=1.5: expected an integer"),
        ("datagen", "shard.index=first", "shard.index='first': expected an integer"),
        ("datagen", "scene.split_fractions=0.5", "scene.split_fractions=0.5: expected a list"),
        ("train", "seed=abc", "seed='abc'"),
        ("evaluate", "num_workers=all", "num_workers='all': expected an integer"),
        ("evaluate", "tasks=rahp", "tasks='rahp': expected a list"),
        ("predict", "rrd_max_grasps=many", "rrd_max_grasps='many'"),
    ],
)
def test_a_value_of_the_wrong_kind_names_its_key(config_name, override, words) -> None:
    with pytest.raises(ConfigError, match=words):
        _added(config_name, [override])


@pytest.mark.parametrize(
    "config_name, overrides",
    [
        ("datagen", ["run_name=2024", "objects.limit=5", "scene.split_fractions=[0.5,0.25,0.25]"]),
        ("train", ["trainer.max_epochs=5", "lit.optimizer.lr=1", "ckpt_path=last", "model=tiny"]),
        ("evaluate", ["tasks=[rahp]", "clutter.rounds=3", "grasp_planner=gqcnn"]),
    ],
)
def test_values_of_the_right_kind_pass(config_name, overrides) -> None:
    _added(config_name, overrides)


@pytest.mark.parametrize(
    "override, words",
    [
        ("+num_scene=5", "unknown key 'num_scene' (did you mean num_scenes?)"),
        ("labelling.num_points=many", "labelling.num_points='many': expected an integer"),
        ("num_scene=5", "Could not override 'num_scene'"),  # Hydra's own check, without +
    ],
)
def test_the_datagen_app_names_the_bad_key_before_any_work(tmp_path, override, words) -> None:
    # in-process (tests/apps.py): the app's own command-line path, without a fresh interpreter
    out = run_app(REPO / "datagen" / "generate.py", override, f"paths.output_dir={tmp_path}")
    assert out.returncode != 0
    assert words in out.stderr
    assert not (tmp_path / "quickstart" / "objects").exists()  # refused before any work


@pytest.mark.parametrize(
    "override, fixed",
    [
        ("planner=paper", "labelling=paper"),
        ("planner.num_points=60", "labelling.num_points=60"),
        ("+planner=dense", "+labelling=dense"),
    ],
)
def test_the_old_label_group_name_points_to_the_new_one(tmp_path, override, fixed) -> None:
    out = run_app(REPO / "datagen" / "generate.py", override, f"paths.output_dir={tmp_path}")
    assert out.returncode != 0
    assert "the config group 'planner' is now 'labelling'" in out.stderr
    assert f"write {fixed}" in out.stderr
    assert not (tmp_path / "quickstart").exists()  # refused before any work


def test_the_old_label_group_in_an_evaluate_override_points_to_the_new_one(tmp_path) -> None:
    out = run_app(
        REPO / "evaluate.py",
        "grasp_planner=label_oracle",
        "planner@grasp_planner.label_planner=paper",
        f"paths.output_dir={tmp_path}",
    )
    assert out.returncode != 0
    assert "write labelling@grasp_planner.labelling=paper" in out.stderr
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize(
    "override, fixed",
    [
        ("grasp_planner.label_planner.d_min_m=0.02", "grasp_planner.labelling.d_min_m=0.02"),
        ("labelling@grasp_planner.label_planner=paper", "labelling@grasp_planner.labelling=paper"),
        ("+grasp_planner.label_planner.seed=3", "+grasp_planner.labelling.seed=3"),
    ],
)
def test_the_label_oracles_old_label_planner_key_points_to_the_new_one(override, fixed) -> None:
    with pytest.raises(ConfigError, match="'grasp_planner.label_planner' is now") as err:
        check_renamed_overrides([override])
    assert f"write {fixed}" in str(err.value)


def test_renamed_override_check_leaves_other_names_alone() -> None:
    check_renamed_overrides(
        ["labelling=paper", "grasp_planner=gqcnn", "labelling.num_points=5", "-m", "stage=scenes"]
    )
    check_renamed_overrides(
        ["grasp_planner=label_oracle", "grasp_planner.labelling.d_min_m=0.02", "rahp.judge=sim"]
    )
    with pytest.raises(ConfigError, match="write labelling.sweep.cell_size_m=0.002"):
        check_renamed_overrides(["planner.sweep.cell_size_m=0.002"])


def test_a_user_config_with_the_old_label_group_points_to_the_new_one(tmp_path) -> None:
    """A user's config or experiment that still sets ``planner:`` would be ignored silently."""
    from omegaconf import open_dict

    from graspnet2.pipelines.datagen import run

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name="datagen", overrides=[f"paths.output_dir={tmp_path}"])
    with open_dict(cfg):
        cfg.planner = {"num_points": 100}
    with pytest.raises(ConfigError, match="'planner' is now 'labelling'.*rename that node"):
        run(cfg)
    assert not (tmp_path / "quickstart").exists()


def test_settings_recorded_under_the_old_name_read_under_the_new_one() -> None:
    old = {"seed": 0, "planner": {"num_points": 600}}
    assert renamed_record(old) == {"seed": 0, "labelling": {"num_points": 600}}
    assert old == {"seed": 0, "planner": {"num_points": 600}}  # the record read is not changed
    nested = {"grasp_planner": {"kind": "label_oracle", "label_planner": {"num_points": 60}}}
    assert renamed_record(nested) == {
        "grasp_planner": {"kind": "label_oracle", "labelling": {"num_points": 60}}
    }
    assert "label_planner" in nested["grasp_planner"]  # not changed either


def test_a_cascade_run_recorded_before_the_classifier_stage_stays_resumable(tmp_path) -> None:
    """The cascade's classifier settings moved into ``grasp_planner.rerank``: a run recorded
    with them at the top of its node is read under the new keys (so it resumes), and the old
    keys on a command line point to the new ones."""
    from omegaconf import OmegaConf

    from graspnet2.pipelines.config import check_resume_settings

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name="evaluate", overrides=["grasp_planner=cascade"])
    node = OmegaConf.to_container(cfg.grasp_planner, resolve=True)
    stage = node["rerank"]
    old_node = {k: v for k, v in node.items() if k != "rerank"} | stage  # the old layout
    record = tmp_path / "planner.json"
    record.write_text(json.dumps({"grasp_planner": old_node}))
    check_resume_settings(record, {"grasp_planner": node}, overwrite=False)  # no ConfigError
    read = renamed_record({"grasp_planner": old_node})
    assert read["grasp_planner"]["rerank"] == stage and "top_k" not in read["grasp_planner"]
    assert "top_k" in old_node  # the record read is not changed
    with pytest.raises(ConfigError, match="write grasp_planner.rerank.classifier_weight=8"):
        check_renamed_overrides(["grasp_planner.classifier_weight=8"])


def _instantiated(overrides: list[str]) -> None:
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        check_instantiated_nodes(compose(config_name="train", overrides=overrides))


@pytest.mark.parametrize(
    "override, words",
    [
        ("trainer.max_epochs=abc", "trainer.max_epochs='abc': expected an integer or null"),
        ("trainer.accelerator=5", "trainer.accelerator=5: expected a string"),
        ("data.config.num_workers=1.5", "data.config.num_workers=1.5: expected an integer"),
        ("data.config.preprocess.center=sometimes", "center='sometimes': expected true or false"),
        ("callbacks.model_checkpoint.save_top_k=two", "save_top_k='two': expected an integer"),
        ("+trainer.max_epoch=3", "trainer.max_epoch: unknown key .*did you mean max_epochs"),
        ("callbacks.lr_monitor._target_=no.such.Class", "cannot be imported"),
    ],
)
def test_instantiated_nodes_are_checked_against_their_class(override, words) -> None:
    with pytest.raises(ConfigError, match=words):
        _instantiated([override])


def test_every_shipped_training_config_passes() -> None:
    for experiment in sorted(p.stem for p in (CONFIG_DIR / "experiment").glob("*.yaml")):
        if experiment == "ycb" or experiment.startswith("eval_"):
            continue
        _instantiated([f"+experiment={experiment}", "run_dir=/tmp/run"])


@dataclass(frozen=True)
class _Settings:
    count: int = 1
    scale: float = 1.0
    name: str = "a"
    flag: bool = False
    limit: int | None = None
    mode: Literal["fast", "slow"] = "fast"
    sizes: tuple[float, ...] = (1.0,)


@pytest.mark.parametrize(
    "values, words",
    [
        ({"count": "abc"}, "s.count='abc': expected an integer"),
        ({"count": 1.5}, "s.count=1.5: expected an integer"),
        ({"count": True}, "s.count=True: expected an integer"),
        ({"scale": "x"}, "s.scale='x': expected a number"),
        ({"flag": "yes"}, "s.flag='yes': expected true or false"),
        ({"limit": "none"}, "s.limit='none': expected an integer or null"),
        ({"mode": "medium"}, "s.mode='medium': expected one of \\['fast', 'slow'\\]"),
        ({"sizes": 3}, "s.sizes=3"),
        ({"colour": 1}, "unknown key\\(s\\) \\['colour'\\]"),
    ],
)
def test_dataclass_values_are_typed(values, words) -> None:
    with pytest.raises(ConfigError, match=words):
        to_dataclass(_Settings, values, "s")
    with pytest.raises(ConfigError):
        check_values(_Settings, values, "s")


def test_values_that_fit() -> None:
    made = to_dataclass(
        _Settings, {"count": 2, "scale": 3, "limit": None, "mode": "slow", "sizes": [1, 2]}, "s"
    )
    assert made.scale == 3 and made.sizes == (1, 2)
    assert value_matches(None, int, default=None)
    assert value_matches("/a/path", Path)
    assert not value_matches(None, int)


def test_resume_accepts_a_record_from_before_an_option_with_null_default(tmp_path) -> None:
    """A record written before a labelling option existed matches the option at null (off),
    but not the option switched on. The record is that old: its label settings are still under
    the group's old name, ``planner``."""
    import json

    from graspnet2.pipelines.config import check_resume_settings

    record = tmp_path / "_settings.json"
    old = {"seed": 0, "planner": {"num_points": 300, "torque_scale": None}}
    record.write_text(json.dumps(old))
    added = ("max_supplementary", "max_supplementary_per_object", "max_majors")
    with_null = {"seed": 0, "labelling": {**old["planner"], **dict.fromkeys(added)}}
    check_resume_settings(record, with_null, overwrite=False)  # no error
    for key in added:
        record.write_text(json.dumps(old))
        switched_on = {"seed": 0, "labelling": {**old["planner"], key: 8}}
        with pytest.raises(ConfigError, match=r"changed: \['labelling'\]"):
            check_resume_settings(record, switched_on, overwrite=False)
    # a real null -> value change is still one
    record.write_text(json.dumps(old))
    scaled = {"seed": 0, "labelling": {"num_points": 300, "torque_scale": 20.0}}
    with pytest.raises(ConfigError, match="other settings"):
        check_resume_settings(record, scaled, overwrite=False)


def test_the_reference_config_is_composed_once_per_choice_and_read_only(tmp_path) -> None:
    """check_overrides' reference: one compose per (config folder, name, group choices)."""
    from omegaconf.errors import ReadonlyConfigError

    from graspnet2.pipelines import reference_config as module

    module._compose.cache_clear()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        default = module.reference_config("train", [])
        assert module.reference_config("train", []) is default
        tiny = module.reference_config("train", ["model=tiny"])
    assert tiny is not default and tiny.model != default.model
    assert module._compose.cache_info().misses == 2
    with pytest.raises(ReadonlyConfigError):
        default.seed = 5  # shared by every later check: nobody may change it
    (tmp_path / "train.yaml").write_text("seed: 7\n")
    with initialize_config_dir(config_dir=str(tmp_path), version_base="1.3"):
        assert module.reference_config("train", []).seed == 7  # another folder, its own
    assert module.reference_config("train", []) is None  # outside a Hydra context: no check


def test_an_object_set_recorded_with_its_old_kind_reads_as_its_target() -> None:
    """Datasets and database folders made before objects nodes named their class recorded
    ``kind: random_urdfs``; they stay resumable (the same settings, now by _target_)."""
    old = {"seed": 0, "objects": {"kind": "random_urdfs", "weld_gap_m": 5e-5}}
    assert renamed_record(old) == {
        "seed": 0,
        "objects": {"_target_": "graspnet2.objects.RandomUrdfsConfig", "weld_gap_m": 5e-5},
    }
    assert old["objects"]["kind"] == "random_urdfs"  # the record read is not changed


def test_a_model_or_lit_node_without_target_names_the_target_to_add() -> None:
    """A user's model or lit file from before these nodes named their class."""
    from graspnet2.pipelines.train import module_from_nodes

    with pytest.raises(
        ConfigError, match=r"model has no _target_.*add '_target_: graspnet2.nn.GraspNet.from_spec'"
    ):
        module_from_nodes({"backbone": {"sa": [], "fp": []}}, {"_target_": "x"})
    model = {"_target_": "graspnet2.nn.GraspNet.from_spec", "backbone": {}}
    with pytest.raises(ConfigError, match=r"lit has no _target_.*graspnet2.lit.GraspLitModule'"):
        module_from_nodes(model, {"category_threshold": 0.5})
    with pytest.raises(ConfigError, match=r"lit.los: unknown key \(did you mean loss\?\)"):
        module_from_nodes(
            yaml.safe_load((CONFIG_DIR / "model" / "tiny.yaml").read_text()),
            {"_target_": "graspnet2.lit.GraspLitModule", "los": {}},
        )


def test_an_objects_node_with_its_old_kind_names_the_target_to_write() -> None:
    from graspnet2.pipelines.object_sets import object_settings

    with pytest.raises(
        ConfigError,
        match=r"objects: 'kind: random_urdfs' is no longer read.*replace 'kind: random_urdfs' "
        r"with '_target_: graspnet2.objects.RandomUrdfsConfig' \(or",
    ):
        object_settings({"kind": "random_urdfs", "limit": 3})
    with pytest.raises(ConfigError, match=r"clutter.known_objects\[0\]: 'kind: mesh_folder'"):
        object_settings({"kind": "mesh_folder", "root": "."}, "clutter.known_objects[0]")
    with pytest.raises(ConfigError, match=r"objects.limt: unknown key \(did you mean limit\?\)"):
        object_settings({"_target_": "graspnet2.objects.RandomUrdfsConfig", "limt": 3})
    settings = object_settings({"_target_": "graspnet2.objects.RandomUrdfsConfig", "limit": 3})
    assert settings.object_set().config.limit == 3
