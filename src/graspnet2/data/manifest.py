"""The scene dataset's manifest (dataset.json): its shards, splits and sample counts."""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from graspnet2.atomic import atomic_open
from graspnet2.data.errors import DatasetError, ShardError
from graspnet2.data.schema import SPLITS
from graspnet2.data.shard_names import (
    _TMP_MARK,
    MANIFEST_FORMAT,
    MANIFEST_NAME,
    MANIFEST_VERSION,
    OnError,
    ShardInfo,
    _report,
    list_shards,
    parse_shard_name,
)
from graspnet2.data.shards import _scan

log = logging.getLogger(__name__)


# ----------------------------------------------------------------------------------- manifest
@dataclass(frozen=True)
class DatasetManifest:
    """The shards of a dataset directory per split (``dataset.json``).

    Attributes:
        root: the dataset directory.
        shards: split -> its shards sorted by index (every split of SPLITS is present).
    """

    root: Path
    shards: dict[str, tuple[ShardInfo, ...]]

    def num_samples(self, split: str) -> int:
        """The number of samples (views) in the shards of ``split`` (0 without shards)."""
        return sum(s.num_samples for s in self.shards.get(split, ()))

    def num_scenes(self, split: str) -> int:
        """The number of distinct scenes in the shards of ``split`` (a scene has several views)."""
        return len({sid for s in self.shards.get(split, ()) for sid in s.scene_ids})

    def to_json(self) -> dict[str, Any]:
        """The ``dataset.json`` form: shard names relative to the root, with per-split totals."""
        return {
            "format": MANIFEST_FORMAT,
            "version": MANIFEST_VERSION,
            "num_samples": {split: self.num_samples(split) for split in SPLITS},
            "num_scenes": {split: self.num_scenes(split) for split in SPLITS},
            "splits": {
                split: [
                    {
                        "name": s.path.name,
                        "num_samples": s.num_samples,
                        "bytes": s.bytes,
                        "scene_ids": list(s.scene_ids),
                    }
                    for s in self.shards.get(split, ())
                ]
                for split in SPLITS
            },
        }

    @classmethod
    def from_json(cls, root: str | Path, data: dict[str, Any]) -> DatasetManifest:
        """The manifest that :meth:`to_json` wrote for ``root`` (DatasetError when malformed)."""
        root = Path(root)
        if data.get("format") != MANIFEST_FORMAT or data.get("version") != MANIFEST_VERSION:
            raise DatasetError(
                f"{root / MANIFEST_NAME} is not a version {MANIFEST_VERSION} manifest"
            )
        try:
            shards = {
                split: tuple(
                    ShardInfo(
                        root / entry["name"],
                        int(entry["num_samples"]),
                        int(entry["bytes"]),
                        tuple(entry["scene_ids"]),
                    )
                    for entry in data["splits"].get(split, [])
                )
                for split in SPLITS
            }
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise DatasetError(f"{root / MANIFEST_NAME} is malformed: {exc}") from exc
        return cls(root, shards)


def build_manifest(root: str | Path, *, on_error: OnError = "raise") -> DatasetManifest:
    """Scan every shard under ``root`` (end records only) into a manifest.

    Args:
        root: the dataset directory.
        on_error: ``"raise"``, or ``"warn"`` to log an unreadable shard and leave it out.

    Raises:
        DatasetError: when ``root`` is missing, a scene has views in two splits, or a sample
            key occurs in two shards.
        ShardError: when a shard is truncated or corrupt.
    """
    root = Path(root)
    shards: dict[str, list[ShardInfo]] = {split: [] for split in SPLITS}
    owner: dict[str, Path] = {}
    for path in list_shards(root):
        try:
            info, keys = _scan(path)
        except ShardError as exc:
            _report(exc, on_error, "it")
            continue
        for key in keys:
            if key in owner:
                raise DatasetError(f"sample {key} is in both {owner[key]} and {path}")
            owner[key] = path
        shards[parse_shard_name(path.name)[0]].append(info)  # type: ignore[index]
    manifest = DatasetManifest(root, {split: tuple(v) for split, v in shards.items()})
    check_scene_splits(manifest)
    return manifest


def check_scene_splits(manifest: DatasetManifest) -> None:
    """Raise DatasetError when the views of one scene are in more than one split."""
    split_of: dict[str, str] = {}
    clashes: list[str] = []
    for split in SPLITS:
        for info in manifest.shards.get(split, ()):
            for scene_id in info.scene_ids:
                other = split_of.setdefault(scene_id, split)
                if other != split:
                    clashes.append(f"{scene_id} ({other} and {split})")
    if clashes:
        raise DatasetError(
            f"{manifest.root}: {len(clashes)} scenes have views in two splits, e.g. "
            f"{', '.join(clashes[:5])}; splits must be made by scene, never by view"
        )


def merge_manifests(manifests: list[DatasetManifest]) -> DatasetManifest:
    """One manifest over several dataset directories (e.g. random_urdfs and YCB scenes).

    Scene ids restart at ``s00000000`` in every dataset, so each id is qualified with its
    dataset's position (``"1/s00000003"``) before the by-scene split check; the shards
    themselves are untouched. The merged root is the first dataset's.

    Raises:
        DatasetError: for an empty list.
    """
    if not manifests:
        raise DatasetError("merge_manifests needs at least one manifest")
    if len(manifests) == 1:
        return manifests[0]
    shards: dict[str, tuple[ShardInfo, ...]] = {}
    for split in SPLITS:
        shards[split] = tuple(
            ShardInfo(s.path, s.num_samples, s.bytes, tuple(f"{i}/{sid}" for sid in s.scene_ids))
            for i, m in enumerate(manifests)
            for s in m.shards.get(split, ())
        )
    merged = DatasetManifest(root=manifests[0].root, shards=shards)
    check_scene_splits(merged)
    return merged


def write_manifest(manifest: DatasetManifest) -> Path:
    """Write ``ROOT/dataset.json`` atomically; returns its path."""
    path = manifest.root / MANIFEST_NAME
    tmp = path.with_name(f"{path.name}{_TMP_MARK}{os.getpid()}")
    with atomic_open(path, "w", temp_path=tmp, sync_dir=True, encoding="utf-8") as handle:
        json.dump(manifest.to_json(), handle, indent=1)
        handle.write("\n")
    return path


def load_manifest(
    root: str | Path, *, write: bool = False, on_error: OnError = "raise"
) -> DatasetManifest:
    """The manifest of ``root``: ``dataset.json`` when it matches the shards on disk, else a scan.

    ``dataset.json`` is trusted only if it lists exactly the shard files present, with their
    sizes; otherwise (missing, stale or unreadable) the shards are scanned again and, with
    ``write=True``, the new manifest is written. ``on_error`` as :func:`build_manifest`.

    Raises:
        DatasetError, ShardError: as :func:`build_manifest`.
    """
    root = Path(root)
    on_disk = {p.name: p.stat().st_size for p in list_shards(root)}
    path = root / MANIFEST_NAME
    if path.is_file():
        try:
            manifest = DatasetManifest.from_json(root, json.loads(path.read_text(encoding="utf-8")))
        except (ValueError, OSError) as exc:
            log.warning("%s is unreadable (%s): rescanning", path, exc)
        else:
            listed = {s.path.name: s.bytes for v in manifest.shards.values() for s in v}
            if listed == on_disk:
                check_scene_splits(manifest)
                return manifest
            log.info("%s is stale (shards added, removed or rewritten): rescanning", path)
    manifest = build_manifest(root, on_error=on_error)
    if write:
        write_manifest(manifest)
    return manifest
