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
rotations.npy   rotation_mask (N,) uint64, only in samples that have one (data/schema.py)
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
import tarfile
import zipfile
import zlib
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from graspnet2.atomic import atomic_open
from graspnet2.data.errors import ShardError
from graspnet2.data.schema import SceneSample
from graspnet2.data.shard_names import (
    _MTIME,
    _TMP_MARK,
    ARRAY_FIELDS,
    CHECKSUM_FIELD,
    FORMAT_NAME,
    FORMAT_VERSION,
    HEADER_MEMBER,
    OPTIONAL_ARRAY_FIELDS,
    SAMPLE_FIELDS,
    TRAILER_MEMBER,
    OnError,
    ShardInfo,
    _report,
    parse_shard_name,
)

log = logging.getLogger(__name__)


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
    with (
        atomic_open(path, "wb", temp_path=tmp, sync_dir=True) as handle,
        tarfile.open(fileobj=handle, mode="w|", format=tarfile.USTAR_FORMAT) as tar,
    ):
        header = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "split": split}
        _add_member(tar, HEADER_MEMBER, _json_bytes(header))
        seen: set[str] = set()
        for i, sample in enumerate(samples):
            if not isinstance(sample, SceneSample):
                raise ShardError(
                    f"shard {path}: item {i} is a {type(sample).__name__}, not a SceneSample",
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
    return ShardInfo(path, len(keys), path.stat().st_size, tuple(sorted(scene_ids)))


def encode_sample(sample: SceneSample) -> list[tuple[str, bytes]]:
    """The tar members of one sample, ``[(field, bytes), ...]``, checksum member last."""
    members = [(member, _npy_bytes(getattr(sample, attr))) for member, attr in ARRAY_FIELDS]
    members += [
        (member, _npy_bytes(getattr(sample, attr)))
        for member, attr in OPTIONAL_ARRAY_FIELDS
        if getattr(sample, attr) is not None
    ]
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
        # opened outside a with: only the open's OSError is reported here (closed below)
        handle = open(path, "rb")  # noqa: SIM115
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
        self.trailer: dict[str, Any] | None = None  # the end record, once read
        self.aborted = False  # reading stopped at a bad header or a failed read

    def error(self, message: str) -> ShardError:
        return ShardError(f"shard {self.path}: {message}", str(self.path))

    def damaged(self, message: str) -> ShardError:
        return self.error(
            f"{message} after {self.yielded} good samples; the file is truncated or corrupt: "
            "regenerate it"
        )

    def samples(self, handle: io.BufferedReader) -> Iterator[SceneSample]:
        try:
            # opened outside a with: only a bad header is reported here (closed below)
            tar = tarfile.open(fileobj=handle, mode="r|")  # noqa: SIM115
        except (tarfile.TarError, OSError, EOFError, zlib.error) as exc:
            _report(self.error(f"is not a readable tar file ({exc})"), self.on_error, "it")
            return
        with tar:
            yield from self._grouped(self._members(tar))
        if not self.aborted:
            self._check_trailer(self.trailer)

    def _members(self, tar: tarfile.TarFile) -> Iterator[tuple[str, bytes]]:
        """(name, data) of the sample members after a valid header, up to the end record
        (kept in ``trailer``); ``aborted`` is set where reading had to stop.
        """
        first = True
        while True:
            try:
                member = tar.next()
                if member is None:
                    return
                data = _read_member(tar, member)
            except (tarfile.TarError, OSError, EOFError, zlib.error) as exc:
                _report(self.damaged(f"read failed ({exc})"), self.on_error, "the rest")
                self.aborted = True
                return
            if first:
                first = False
                if not self._header_ok(member.name, data):
                    self.aborted = True
                    return
                continue
            if member.name == TRAILER_MEMBER:
                trailer = _parse_json(data)
                self.trailer = trailer if isinstance(trailer, dict) else {}
                return
            yield member.name, data

    def _grouped(self, members: Iterator[tuple[str, bytes]]) -> Iterator[SceneSample]:
        """The samples of consecutive members sharing a key, each checked as it completes."""
        group_key: str | None = None
        group: dict[str, bytes] = {}
        group_bad = False
        for name, data in members:
            key, dot, field = name.partition(".")
            if not dot or "/" in name:
                _report(self.error(f"unexpected member {name!r}"), self.on_error, "it")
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
        if self.aborted or group_key is None or group_bad:
            return
        # without an end record the last sample may be cut short: it is kept only when it
        # checks out in full, and the truncation is reported below either way
        sample = self._finish(group_key, group, quiet=self.trailer is None)
        if sample is not None:
            yield sample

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
    optional = {f for f, _ in OPTIONAL_ARRAY_FIELDS}
    extra = sorted(set(members) - set(SAMPLE_FIELDS) - optional)
    if extra:
        raise ValueError(f"unexpected members {extra}")
    crcs = _parse_json(members[CHECKSUM_FIELD])
    if not isinstance(crcs, dict):
        raise ValueError(f"{CHECKSUM_FIELD} is not a JSON object")
    for field, data in members.items():
        if field != CHECKSUM_FIELD and crcs.get(field) != zlib.crc32(data):
            raise ValueError(f"{field} fails its CRC-32 check (corrupt)")
    arrays = {}
    present = [(f, a) for f, a in OPTIONAL_ARRAY_FIELDS if f in members]
    for field, attr in (*ARRAY_FIELDS, *present):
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
