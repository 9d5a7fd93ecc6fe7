"""Scene shard file names and format constants: naming, listing, cleaning interrupted writes."""

from __future__ import annotations

import logging
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from graspnet2.data.errors import DatasetError, ShardError
from graspnet2.data.schema import SPLITS

log = logging.getLogger(__name__)

#: What a reader does with a damaged shard or sample: raise, or log a warning and skip it.
OnError = Literal["raise", "warn"]
FORMAT_NAME = "graspnet2.scene_shard"
FORMAT_VERSION = 1
MANIFEST_FORMAT = "graspnet2.scene_dataset"
MANIFEST_VERSION = 1
MANIFEST_NAME = "dataset.json"
HEADER_MEMBER = "__graspnet2_shard_header__"
TRAILER_MEMBER = "__graspnet2_shard_end__"
CHECKSUM_FIELD = "crc32.json"
# Array fields of a sample: (tar field, SceneSample attribute), in the order they are written.
ARRAY_FIELDS = (
    ("points.npy", "points_world"),
    ("labels.npy", "labels"),
    ("masks.npy", "masks"),
    ("source.npy", "point_source"),
    ("segment.npy", "segment_id"),
)
SAMPLE_FIELDS = (*(f for f, _ in ARRAY_FIELDS), "grasps.npz", "meta.json", CHECKSUM_FIELD)
# Array fields a sample may lack (older shards, or samples without them): written when set.
OPTIONAL_ARRAY_FIELDS = (("rotations.npy", "rotation_mask"),)
_SHARD_RE = re.compile(r"^(?P<split>train|val|test)-(?P<index>\d{6})\.tar$")
_TMP_MARK = ".tmp-"
_MTIME = 0  # fixed member mtime: the same samples always give the same bytes


@dataclass(frozen=True)
class ShardInfo:
    """A written or scanned shard.

    Attributes:
        path: the shard file.
        num_samples: how many samples it holds.
        bytes: its size on disk.
        scene_ids: the scenes it holds views of, sorted, each once.
    """

    path: Path
    num_samples: int
    bytes: int
    scene_ids: tuple[str, ...] = ()


# ------------------------------------------------------------------------------------ naming
def shard_name(split: str, index: int) -> str:
    """``{split}-{index:06d}.tar``."""
    if split not in SPLITS:
        raise DatasetError(f"split must be one of {SPLITS}, got {split!r}")
    if not 0 <= index <= 999_999:
        raise DatasetError(f"shard index must be in 0..999999, got {index}")
    return f"{split}-{index:06d}.tar"


def shard_path(root: str | Path, split: str, index: int) -> Path:
    """Where shard ``index`` of ``split`` lives under the dataset directory ``root``."""
    return Path(root) / shard_name(split, index)


def parse_shard_name(name: str) -> tuple[str, int] | None:
    """``("train", 12)`` for ``"train-000012.tar"``; None for any other name."""
    match = _SHARD_RE.match(name)
    return (match["split"], int(match["index"])) if match else None


def list_shards(root: str | Path, split: str | None = None) -> list[Path]:
    """The complete shards under ``root`` (temporary files excluded), by split then index.

    Raises:
        DatasetError: when ``root`` is not a directory or ``split`` is unknown.
    """
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(
            f"dataset directory {root} does not exist; generate scenes first or fix data.root"
        )
    if split is not None and split not in SPLITS:
        raise DatasetError(f"split must be one of {SPLITS}, got {split!r}")
    found: list[tuple[int, int, Path]] = []
    for path in root.iterdir():
        parsed = parse_shard_name(path.name)
        if parsed is None:
            if path.suffix == ".tar":
                log.warning("ignoring %s: shard names are {split}-{index:06d}.tar", path)
            continue
        if split is None or parsed[0] == split:
            found.append((SPLITS.index(parsed[0]), parsed[1], path))
    return [p for _, _, p in sorted(found)]


def clean_partial_shards(root: str | Path, older_than_s: float = 3600.0) -> list[Path]:
    """Remove temporary files of interrupted writers (``*.tmp-<pid>``) from ``root``.

    A running writer keeps touching its temporary file, so only files not modified for
    ``older_than_s`` seconds are removed; pass 0 when no writer can be running.

    Returns:
        The removed paths.
    """
    root = Path(root)
    if not root.is_dir():
        return []
    now = time.time()
    removed = []
    for path in sorted(root.iterdir()):
        if _TMP_MARK not in path.name or not path.is_file():
            continue
        try:
            if now - path.stat().st_mtime >= older_than_s:
                path.unlink()
                removed.append(path)
        except FileNotFoundError:  # its writer finished or another cleaner was faster
            continue
    if removed:
        log.info("removed %d partial files from %s", len(removed), root)
    return removed


# ------------------------------------------------------------------------------------ helpers
def _report(error: ShardError, on_error: OnError, what: str) -> None:
    if on_error == "raise":
        raise error
    log.warning("%s (on_error='warn': skipping %s)", error, what)
