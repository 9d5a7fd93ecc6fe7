"""The project's data-generation defaults (conf/datagen.yaml), for benchmarks that must measure
what `datagen/generate.py` runs: the labelling, the object set (with its rescaling) and the
scene generator (with label transfer)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hydra import compose, initialize_config_dir

from graspnet2.geometry import GripperSpec
from graspnet2.labelling import LabellingConfig
from graspnet2.pipelines.config import to_container, to_dataclass
from graspnet2.pipelines.datagen_scenes import generator_config
from graspnet2.scenes import SceneGeneratorConfig

CONF = Path(__file__).resolve().parents[1] / "conf"


@dataclass(frozen=True)
class DatagenDefaults:
    gripper: GripperSpec
    labelling: LabellingConfig
    #: the ``objects`` node as plain values (its ``_target_`` and fields)
    objects: dict[str, Any]
    generator: SceneGeneratorConfig
    overrides: tuple[str, ...]


def datagen_defaults(*overrides: str) -> DatagenDefaults:
    """conf/datagen.yaml composed with ``overrides`` (e.g. "labelling=paper")."""
    with initialize_config_dir(str(CONF), version_base=None):
        cfg = compose("datagen", overrides=list(overrides))
    objects = dict(to_container(cfg.objects))
    return DatagenDefaults(
        gripper=to_dataclass(GripperSpec, cfg.gripper, "gripper"),
        labelling=to_dataclass(LabellingConfig, cfg.labelling, "labelling"),
        objects=objects,
        generator=generator_config(cfg),
        overrides=tuple(overrides),
    )
