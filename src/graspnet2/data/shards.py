"""Scene shards: atomic webdataset-style tar files of SceneSamples, a checked reader, a manifest.

Layout of a dataset directory::

    ROOT/train-000000.tar  train-000001.tar ... val-000000.tar ... test-000000.tar
    ROOT/dataset.json      manifest: shards per split with sample counts and scene ids

A shard is a plain tar in the webdataset convention (members ``{key}.{field}``, one sample =
the consecutive members sharing a key), so ``webdataset.WebDataset(url)`` reads it too. The
key is ``{scene_id}_{view_index:02d}``; the fields are

==============  =======================================================================
member          content
==============  =======================================================================
points.npy      points_world (N, 3) float32, ``.npy`` format (never pickle)
labels.npy      labels (N, 8) float32
masks.npy       masks (N, 4) float32
source.npy      point_source (N,) int8
segment.npy     segment_id (N,) int16
grasps.npz      the grasps dict, one array per key (``np.savez``)
meta.json       {"scene_id", "view_index", "seed", "split", "meta"}
crc32.json      CRC-32 of each of the members above: a flipped bit is an error, not a sample
==============  =======================================================================

plus a first member ``__graspnet2_shard_header__`` (format and version) and a last member
``__graspnet2_shard_end__`` (sample count and keys). webdataset skips both (names that start
and end with ``__``). A shard whose end record is missing was cut short.

Writing is atomic: :func:`write_shard` writes ``NAME.tar.tmp-<pid>``, fsyncs it, then renames it
to ``NAME.tar`` with ``os.replace`` (and fsyncs the folder), so a reader never sees half a
shard. A killed writer leaves only the temporary file, which :func:`clean_partial_shards`
removes. This module needs numpy and the standard library only (no torch), so data generation
workers can write shards cheaply.
"""

from __future__ import annotations

import io
import json
import logging
import os
import re
import tarfile
import time
import zipfile
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from graspnet2.data.errors import DatasetError, ShardError
from graspnet2.data.schema import SPLITS, SceneSample

log = logging.getLogger(__name__)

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

OnError = Literal["raise", "warn"]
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


# ------------------------------------------------------------------------------------ writing
def write_shard(path: str | Path, samples: Iterable[SceneSample]) -> ShardInfo:
    """Write ``samples`` to the tar shard ``path``, atomically (see the module docstring).

    If ``path`` is named ``{split}-{index:06d}.tar``, every sample must be of that split. An
    existing shard at ``path`` is replaced only once the new one is complete.

    Args:
        path: destination, conventionally :func:`shard_path`.
        samples: the samples, consumed once; their keys must be distinct.

    Returns:
        ShardInfo of the written file.

    Raises:
        ShardError: for a non-SceneSample item, a duplicate key or a sample of another split.
            Nothing is left at ``path`` or in a temporary file; an error raised by ``samples``
            itself propagates the same way.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    parsed = parse_shard_name(path.name)
    split = parsed[0] if parsed else None
    tmp = path.with_name(f"{path.name}{_TMP_MARK}{os.getpid()}")
    keys: list[str] = []
    scene_ids: set[str] = set()
    try:
        with open(tmp, "wb") as handle:
            with tarfile.open(fileobj=handle, mode="w|", format=tarfile.USTAR_FORMAT) as tar:
                header = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "split": split}
                _add_member(tar, HEADER_MEMBER, _json_bytes(header))
                seen: set[str] = set()
                for i, sample in enumerate(samples):
                    if not isinstance(sample, SceneSample):
                        raise ShardError(
                            f"shard {path}: item {i} is a {type(sample).__name__}, "
                            "not a SceneSample",
                            str(path),
                        )
                    if sample.key in seen:
                        raise ShardError(f"shard {path}: duplicate sample {sample.key}", str(path))
                    if split is not None and sample.split != split:
                        raise ShardError(
                            f"shard {path}: sample {sample.key} is of split {sample.split!r}, "
                            f"the shard of split {split!r}",
                            str(path),
                        )
                    seen.add(sample.key)
                    for member, data in encode_sample(sample):
                        _add_member(tar, f"{sample.key}.{member}", data)
                    keys.append(sample.key)
                    scene_ids.add(sample.scene_id)
                trailer = {
                    "format": FORMAT_NAME,
                    "version": FORMAT_VERSION,
                    "num_samples": len(keys),
                    "keys": keys,
                    "scene_ids": sorted(scene_ids),
                }
                _add_member(tar, TRAILER_MEMBER, _json_bytes(trailer))
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
        _fsync_dir(path.parent)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return ShardInfo(path, len(keys), path.stat().st_size, tuple(sorted(scene_ids)))


def encode_sample(sample: SceneSample) -> list[tuple[str, bytes]]:
    """The tar members of one sample, ``[(field, bytes), ...]``, checksum member last."""
    members = [(member, _npy_bytes(getattr(sample, attr))) for member, attr in ARRAY_FIELDS]
    grasps = io.BytesIO()
    np.savez(grasps, **sample.grasps)
    members.append(("grasps.npz", grasps.getvalue()))
    record = {
        "scene_id": sample.scene_id,
        "view_index": sample.view_index,
        "seed": sample.seed,
        "split": sample.split,
        "meta": sample.meta,
    }
    members.append(("meta.json", _json_bytes(record)))
    crcs = {member: zlib.crc32(data) for member, data in members}
    members.append((CHECKSUM_FIELD, _json_bytes(crcs)))
    return members


# ------------------------------------------------------------------------------------ reading
def iter_shard(path: str | Path, *, on_error: OnError = "raise") -> Iterator[SceneSample]:
    """Stream the samples of one shard, checking every member.

    Samples are decoded and validated one at a time (the file is read once, sequentially). A
    problem raises :class:`ShardError` naming the shard (and the sample where there is one):
    a missing, corrupt or truncated file, a sample with a missing, extra or undecodable member
    or a checksum mismatch, or a shard whose end record is missing or disagrees with its
    content. Samples yielded before the problem are intact (their checksums matched).

    Args:
        path: the shard.
        on_error: ``"raise"``, or ``"warn"`` to log a warning naming the shard and skip the bad
            sample (or, when the file itself is damaged, the rest of the shard).

    Yields:
        SceneSample, in the order they were written.
    """
    if on_error not in ("raise", "warn"):
        raise ValueError(f"on_error must be 'raise' or 'warn', got {on_error!r}")
    return _iter_shard(Path(path), on_error)


def _iter_shard(path: Path, on_error: OnError) -> Iterator[SceneSample]:
    try:
        handle = open(path, "rb")
    except OSError as exc:
        _report(ShardError(f"shard {path} cannot be opened: {exc}", str(path)), on_error, "it")
        return
    with handle:
        yield from _ShardReader(path, on_error).samples(handle)


class _ShardReader:
    """The state of one pass over a shard: current sample group, counts, end record."""

    def __init__(self, path: Path, on_error: OnError) -> None:
        self.path = path
        self.on_error = on_error
        parsed = parse_shard_name(path.name)
        self.split = parsed[0] if parsed else None
        self.keys: list[str] = []  # every sample group seen, good or bad, in order
        self.key_set: set[str] = set()
        self.yielded = 0

    def error(self, message: str) -> ShardError:
        return ShardError(f"shard {self.path}: {message}", str(self.path))

    def damaged(self, message: str) -> ShardError:
        return self.error(
            f"{message} after {self.yielded} good samples; the file is truncated or corrupt: "
            "regenerate it"
        )

    def samples(self, handle: io.BufferedReader) -> Iterator[SceneSample]:
        try:
            tar = tarfile.open(fileobj=handle, mode="r|")
        except (tarfile.TarError, OSError, EOFError, zlib.error) as exc:
            _report(self.error(f"is not a readable tar file ({exc})"), self.on_error, "it")
            return
        group_key: str | None = None
        group: dict[str, bytes] = {}
        group_bad = False
        trailer: dict[str, Any] | None = None
        first = True
        with tar:
            while True:
                try:
                    member = tar.next()
                    if member is None:
                        break
                    data = _read_member(tar, member)
                except (tarfile.TarError, OSError, EOFError, zlib.error) as exc:
                    _report(self.damaged(f"read failed ({exc})"), self.on_error, "the rest")
                    return
                if first:
                    first = False
                    if not self._header_ok(member.name, data):
                        return
                    continue
                if member.name == TRAILER_MEMBER:
                    trailer = _parse_json(data)
                    trailer = trailer if isinstance(trailer, dict) else {}
                    break
                key, dot, field = member.name.partition(".")
                if not dot or "/" in member.name:
                    _report(self.error(f"unexpected member {member.name!r}"), self.on_error, "it")
                    continue
                if key != group_key:
                    if group_key is not None and not group_bad:
                        sample = self._finish(group_key, group)
                        if sample is not None:
                            yield sample
                    group_key, group, group_bad = key, {}, False
                    if key in self.key_set:
                        group_bad = True
                        _report(self.error(f"sample {key} occurs twice"), self.on_error, "it")
                    self.keys.append(key)
                    self.key_set.add(key)
                if field in group and not group_bad:
                    group_bad = True
                    _report(self.error(f"sample {key}: member {field} twice"), self.on_error, "it")
                group[field] = data
        if group_key is not None and not group_bad:
            # without an end record the last sample may be cut short: it is kept only when it
            # checks out in full, and the truncation is reported below either way
            sample = self._finish(group_key, group, quiet=trailer is None)
            if sample is not None:
                yield sample
        self._check_trailer(trailer)

    def _header_ok(self, name: str, data: bytes) -> bool:
        header = _parse_json(data) if name == HEADER_MEMBER else None
        if not isinstance(header, dict) or header.get("format") != FORMAT_NAME:
            _report(self.error("is not a graspnet2 scene shard (no header)"), self.on_error, "it")
            return False
        if header.get("version") != FORMAT_VERSION:
            _report(
                self.error(
                    f"has format version {header.get('version')}; this graspnet2 reads "
                    f"version {FORMAT_VERSION}: regenerate the scenes"
                ),
                self.on_error,
                "it",
            )
            return False
        return True

    def _finish(self, key: str, group: dict[str, bytes], quiet: bool = False) -> SceneSample | None:
        try:
            sample = decode_sample(key, group)
            if self.split is not None and sample.split != self.split:
                raise ValueError(f"is of split {sample.split!r}, the shard of {self.split!r}")
        except (ValueError, KeyError, OSError, EOFError, zipfile.BadZipFile) as exc:
            if not quiet:
                _report(self.error(f"sample {key}: {exc}"), self.on_error, "the sample")
            return None
        self.yielded += 1
        return sample

    def _check_trailer(self, trailer: Any) -> None:
        if trailer is None:
            _report(self.damaged("no end record"), self.on_error, "the rest")
            return
        if not isinstance(trailer, dict) or trailer.get("keys") != self.keys:
            listed = trailer.get("num_samples") if isinstance(trailer, dict) else "?"
            _report(
                self.error(
                    f"holds {len(self.keys)} samples but its end record lists {listed} (or "
                    "other keys): the shard is corrupt"
                ),
                self.on_error,
                "it",
            )


def decode_sample(key: str, members: dict[str, bytes]) -> SceneSample:
    """Rebuild a SceneSample from its tar members (field -> bytes).

    Raises:
        ValueError: (a SampleError or plain ValueError) naming the member that is missing,
            extra, fails its checksum or cannot be decoded.
    """
    missing = [f for f in SAMPLE_FIELDS if f not in members]
    if missing:
        raise ValueError(f"missing members {missing}")
    extra = sorted(set(members) - set(SAMPLE_FIELDS))
    if extra:
        raise ValueError(f"unexpected members {extra}")
    crcs = _parse_json(members[CHECKSUM_FIELD])
    if not isinstance(crcs, dict):
        raise ValueError(f"{CHECKSUM_FIELD} is not a JSON object")
    for field, data in members.items():
        if field != CHECKSUM_FIELD and crcs.get(field) != zlib.crc32(data):
            raise ValueError(f"{field} fails its CRC-32 check (corrupt)")
    arrays = {}
    for field, attr in ARRAY_FIELDS:
        try:
            arrays[attr] = np.load(io.BytesIO(members[field]), allow_pickle=False)
        except (ValueError, OSError, EOFError) as exc:
            raise ValueError(f"{field} is not a valid .npy array ({exc})") from exc
    try:
        with np.load(io.BytesIO(members["grasps.npz"]), allow_pickle=False) as npz:
            grasps = {name: npz[name] for name in npz.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(f"grasps.npz is not a valid .npz archive ({exc})") from exc
    record = _parse_json(members["meta.json"])
    if not isinstance(record, dict) or not {
        "scene_id",
        "view_index",
        "seed",
        "split",
        "meta",
    } <= set(record):
        raise ValueError("meta.json lacks scene_id/view_index/seed/split/meta")
    sample = SceneSample(
        scene_id=record["scene_id"],
        view_index=record["view_index"],
        seed=record["seed"],
        split=record["split"],
        meta=record["meta"],
        grasps=grasps,
        **arrays,
    )
    if sample.key != key:
        raise ValueError(f"meta.json names sample {sample.key}, the members {key}")
    return sample


def scan_shard(path: str | Path) -> ShardInfo:
    """Sample count and scene ids of a shard from its end record, without decoding samples.

    Raises:
        ShardError: when the shard is missing, unreadable, has no end record (truncated), or
            its end record disagrees with its member names.
    """
    info, _ = _scan(Path(path))
    return info


def _scan(path: Path) -> tuple[ShardInfo, list[str]]:
    def fail(message: str) -> ShardError:
        return ShardError(f"shard {path}: {message}", str(path))

    try:
        with tarfile.open(path, mode="r:") as tar:
            members = tar.getmembers()
            if not members or members[0].name != HEADER_MEMBER:
                raise fail("is not a graspnet2 scene shard (no header)")
            header = _parse_json(_read_member(tar, members[0]))
            if not isinstance(header, dict) or header.get("version") != FORMAT_VERSION:
                raise fail(f"has an unsupported format version; this reads {FORMAT_VERSION}")
            if members[-1].name != TRAILER_MEMBER:
                raise fail("has no end record: it is truncated or corrupt, regenerate it")
            trailer = _parse_json(_read_member(tar, members[-1]))
    except (tarfile.TarError, OSError, EOFError) as exc:
        raise fail(f"cannot be read ({exc})") from exc
    keys: list[str] = []
    for member in members[1:-1]:
        key = member.name.partition(".")[0]
        if not keys or keys[-1] != key:
            keys.append(key)
    if not isinstance(trailer, dict) or trailer.get("keys") != keys:
        raise fail("its end record disagrees with its members: the shard is corrupt")
    scene_ids = tuple(str(s) for s in trailer.get("scene_ids", ()))
    return ShardInfo(path, len(keys), path.stat().st_size, scene_ids), keys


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
        return sum(s.num_samples for s in self.shards.get(split, ()))

    def num_scenes(self, split: str) -> int:
        return len({sid for s in self.shards.get(split, ()) for sid in s.scene_ids})

    def to_json(self) -> dict[str, Any]:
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
    try:
        with open(tmp, "w", encoding="utf-8") as handle:
            json.dump(manifest.to_json(), handle, indent=1)
            handle.write("\n")
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
        _fsync_dir(path.parent)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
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


# ------------------------------------------------------------------------------------ helpers
def _report(error: ShardError, on_error: OnError, what: str) -> None:
    if on_error == "raise":
        raise error
    log.warning("%s (on_error='warn': skipping %s)", error, what)


def _add_member(tar: tarfile.TarFile, name: str, data: bytes) -> None:
    info = tarfile.TarInfo(name)
    info.size = len(data)
    info.mtime = _MTIME
    info.mode = 0o444
    tar.addfile(info, io.BytesIO(data))


def _read_member(tar: tarfile.TarFile, member: tarfile.TarInfo) -> bytes:
    if not member.isfile():
        raise tarfile.TarError(f"member {member.name!r} is not a regular file")
    fileobj = tar.extractfile(member)
    if fileobj is None:
        raise tarfile.TarError(f"member {member.name!r} has no data")
    data = fileobj.read()
    if len(data) != member.size:
        raise tarfile.ReadError(f"member {member.name!r} is cut short")
    return data


def _npy_bytes(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=False)
    return buf.getvalue()


def _json_bytes(value: Any) -> bytes:
    return json.dumps(value, sort_keys=True, allow_nan=False).encode("utf-8")


def _parse_json(data: bytes) -> Any:
    try:
        return json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError):
        return None


def _fsync_dir(directory: Path) -> None:
    """Make a rename durable (POSIX); a no-op where folders cannot be opened."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
