"""Scene data: the sample schema, atomic tar shards, paper-V preprocessing and the DataModule.

``schema``, ``shards`` and ``transforms`` need only numpy (data generation imports them);
``datamodule`` (torch, lightning, webdataset) is imported on first use of its names.
"""

from __future__ import annotations

from typing import Any

from graspnet2.data.errors import DataConfigError, DataError, DatasetError, SampleError, ShardError
from graspnet2.data.manifest import DatasetManifest, build_manifest, load_manifest, write_manifest
from graspnet2.data.schema import (
    LABEL_CATEGORY,
    LABEL_DIM,
    LABEL_NORMAL,
    LABEL_ROTATION,
    LABEL_SCORE,
    MASK_CATEGORY,
    MASK_DIM,
    MASK_NORMAL,
    MASK_ROTATION,
    MASK_SCORE,
    SPLITS,
    PointSource,
    SceneSample,
    empty_grasps,
)
from graspnet2.data.shard_names import ShardInfo, clean_partial_shards, list_shards, shard_path
from graspnet2.data.shards import iter_shard, write_shard
from graspnet2.data.transforms import (
    PreprocessConfig,
    ProcessedSample,
    from_world,
    normalize_cloud,
    preprocess,
    to_world,
)

_LAZY = {"SceneDataModule", "SceneDataConfig", "SceneBatch", "SceneStream", "collate_scenes"}

__all__ = [
    "LABEL_CATEGORY",
    "LABEL_DIM",
    "LABEL_NORMAL",
    "LABEL_ROTATION",
    "LABEL_SCORE",
    "MASK_CATEGORY",
    "MASK_DIM",
    "MASK_NORMAL",
    "MASK_ROTATION",
    "MASK_SCORE",
    "SPLITS",
    "DataConfigError",
    "DataError",
    "DatasetError",
    "DatasetManifest",
    "PointSource",
    "PreprocessConfig",
    "ProcessedSample",
    "SampleError",
    "SceneSample",
    "ShardError",
    "ShardInfo",
    "build_manifest",
    "clean_partial_shards",
    "empty_grasps",
    "from_world",
    "iter_shard",
    "list_shards",
    "load_manifest",
    "normalize_cloud",
    "preprocess",
    "shard_path",
    "to_world",
    "write_manifest",
    "write_shard",
    *sorted(_LAZY),
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from graspnet2.data import datamodule

        return getattr(datamodule, name)
    raise AttributeError(f"module 'graspnet2.data' has no attribute {name!r}")
