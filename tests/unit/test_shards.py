"""Scene shards: exact round trip, atomic writes, damaged shards named in errors, the manifest."""

from __future__ import annotations

import dataclasses
import io
import json
import logging
import os
import subprocess
import sys
import tarfile
from pathlib import Path

import numpy as np
import pytest

from graspnet2.data.errors import DatasetError, ShardError
from graspnet2.data.manifest import DatasetManifest, build_manifest, load_manifest, write_manifest
from graspnet2.data.schema import SceneSample
from graspnet2.data.shard_names import (
    HEADER_MEMBER,
    MANIFEST_NAME,
    TRAILER_MEMBER,
    clean_partial_shards,
    list_shards,
    parse_shard_name,
    shard_name,
    shard_path,
)
from graspnet2.data.shards import iter_shard, scan_shard, write_shard
from graspnet2.data.synthetic import random_scene_sample, write_synthetic_dataset
from graspnet2.exceptions import Graspnet2Error


def _samples(
    split: str = "train", scenes: int = 2, views: int = 2, first: int = 0
) -> list[SceneSample]:
    out = []
    for i in range(first, first + scenes):
        rng = np.random.default_rng(i)
        for v in range(views):
            out.append(
                random_scene_sample(
                    rng, scene_id=f"s{i:08d}", view_index=v, split=split, seed=i, num_points=300
                )
            )
    return out


@pytest.fixture
def samples() -> list[SceneSample]:
    out = _samples()
    # one sample without grasps and one with an extra grasp array
    out[1] = dataclasses.replace(out[1], grasps={k: v[:0] for k, v in out[1].grasps.items()})
    out[2] = dataclasses.replace(
        out[2], grasps={**out[2].grasps, "supp_rank": np.arange(16, dtype=np.int64)}
    )
    return out


@pytest.fixture
def shard(tmp_path: Path, samples: list[SceneSample]) -> Path:
    return write_shard(shard_path(tmp_path, "train", 0), samples).path


# -------------------------------------------------------------------------------- round trip
def test_round_trip_is_exact(tmp_path: Path, samples: list[SceneSample]) -> None:
    info = write_shard(shard_path(tmp_path, "train", 3), samples)
    assert info.path == tmp_path / "train-000003.tar"
    assert info.num_samples == 4 and info.bytes == info.path.stat().st_size
    assert info.scene_ids == ("s00000000", "s00000001")
    back = list(iter_shard(info.path))
    assert len(back) == len(samples)
    for a, b in zip(back, samples, strict=True):
        assert a == b  # every field, array dtypes included
        assert a.grasps.keys() == b.grasps.keys()
        assert a.meta == b.meta
    assert back[1].num_grasps == 0
    assert back[2].grasps["supp_rank"].dtype == np.int64


def test_members_follow_the_webdataset_convention(shard: Path) -> None:
    with tarfile.open(shard) as tar:
        names = tar.getnames()
    assert names[0] == HEADER_MEMBER and names[-1] == TRAILER_MEMBER
    fields = {n.split(".", 1)[1] for n in names[1:-1]}
    assert fields == {
        "points.npy", "labels.npy", "masks.npy", "source.npy", "segment.npy",
        "grasps.npz", "meta.json", "crc32.json",
    }  # fmt: skip
    assert all(n.startswith("s0000000") for n in names[1:-1])
    with tarfile.open(shard) as tar:  # arrays are .npy, never pickles
        data = tar.extractfile("s00000000_00.points.npy").read()
    assert np.load(io.BytesIO(data), allow_pickle=False).shape == (300, 3)


def test_webdataset_reads_the_shard(shard: Path) -> None:
    wds = pytest.importorskip("webdataset")
    got = list(wds.WebDataset(str(shard), shardshuffle=False))
    assert [g["__key__"] for g in got] == [
        "s00000000_00",
        "s00000000_01",
        "s00000001_00",
        "s00000001_01",
    ]
    assert "points.npy" in got[0] and "meta.json" in got[0]


def test_writing_is_deterministic(tmp_path: Path, samples: list[SceneSample]) -> None:
    a = write_shard(tmp_path / "a.tar", samples).path.read_bytes()
    b = write_shard(tmp_path / "b.tar", samples).path.read_bytes()
    assert a == b


def test_write_refuses_bad_input(tmp_path: Path, samples: list[SceneSample]) -> None:
    with pytest.raises(ShardError, match="duplicate sample s00000000_00"):
        write_shard(tmp_path / "dup.tar", [samples[0], samples[0]])
    with pytest.raises(ShardError, match="split 'train', the shard of split 'test'"):
        write_shard(shard_path(tmp_path, "test", 0), samples)
    with pytest.raises(ShardError, match="not a SceneSample"):
        write_shard(tmp_path / "x.tar", [samples[0], {"points": 1}])  # type: ignore[list-item]
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_empty_shard(tmp_path: Path) -> None:
    info = write_shard(shard_path(tmp_path, "val", 0), [])
    assert info.num_samples == 0 and list(iter_shard(info.path)) == []
    assert scan_shard(info.path).num_samples == 0


def test_shard_names() -> None:
    assert shard_name("val", 12) == "val-000012.tar"
    assert parse_shard_name("test-000007.tar") == ("test", 7)
    assert parse_shard_name("train-000007.tar.tmp-123") is None
    assert parse_shard_name("train-7.tar") is None
    with pytest.raises(DatasetError):
        shard_name("dev", 0)


# -------------------------------------------------------------------------------- atomicity
def test_shard_appears_only_complete(tmp_path: Path, samples: list[SceneSample]) -> None:
    target = shard_path(tmp_path, "train", 0)
    seen_during = []

    def slowly():
        for s in samples:
            seen_during.append((target.exists(), sorted(p.name for p in tmp_path.iterdir())))
            yield s

    write_shard(target, slowly())
    assert all(not exists for exists, _ in seen_during)
    assert all(names == [f"train-000000.tar.tmp-{os.getpid()}"] for _, names in seen_during)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["train-000000.tar"]
    assert len(list(iter_shard(target))) == len(samples)


def test_failed_write_leaves_nothing_and_keeps_the_old_shard(
    tmp_path: Path, samples: list[SceneSample]
) -> None:
    target = shard_path(tmp_path, "train", 0)
    write_shard(target, samples[:1])
    before = target.read_bytes()

    def failing():
        yield samples[0]
        raise RuntimeError("generator died")

    with pytest.raises(RuntimeError, match="generator died"):
        write_shard(target, failing())
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["train-000000.tar"]


def test_killed_writer_leaves_only_a_cleanable_tmp(tmp_path: Path) -> None:
    """A writer killed mid-shard (os._exit: no cleanup runs) leaves no NAME.tar."""
    script = f"""
import os, numpy as np
from graspnet2.data.shards import write_shard
from graspnet2.data.shard_names import shard_path
from graspnet2.data.synthetic import random_scene_sample
def samples():
    rng = np.random.default_rng(0)
    for v in range(3):
        yield random_scene_sample(rng, scene_id="s00000001", view_index=v, num_points=2000)
    os._exit(9)
write_shard(shard_path({str(tmp_path)!r}, "train", 0), samples())
"""
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert proc.returncode == 9, proc.stderr
    names = sorted(p.name for p in tmp_path.iterdir())
    assert len(names) == 1 and names[0].startswith("train-000000.tar.tmp-"), names
    assert (tmp_path / names[0]).stat().st_size > 0
    assert list_shards(tmp_path) == []  # readers never see it
    assert load_manifest(tmp_path).num_samples("train") == 0
    assert clean_partial_shards(tmp_path, older_than_s=3600) == []  # may still be in use
    removed = clean_partial_shards(tmp_path, older_than_s=0)
    assert [p.name for p in removed] == names
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------- damaged shards
def _cut(src: Path, dst: Path, size: int) -> Path:
    dst.write_bytes(src.read_bytes()[:size])
    return dst


def _member_offsets(path: Path) -> dict[str, tuple[int, int]]:
    with tarfile.open(path) as tar:
        return {m.name: (m.offset, m.offset_data) for m in tar.getmembers()}


@pytest.mark.parametrize("fraction", [0.05, 0.3, 0.5, 0.77, 0.95])
def test_truncated_shard_raises_naming_it(
    tmp_path: Path, shard: Path, samples: list[SceneSample], fraction: float
) -> None:
    cut = _cut(shard, tmp_path / "train-000001.tar", int(shard.stat().st_size * fraction))
    got = []
    with pytest.raises(ShardError) as info:
        for s in iter_shard(cut):
            got.append(s)
    assert str(cut) in str(info.value) and info.value.shard == str(cut)
    assert isinstance(info.value, Graspnet2Error) and isinstance(info.value, ValueError)
    assert got == samples[: len(got)]  # what came before the damage is intact
    with pytest.raises(ShardError, match="train-000001.tar"):
        scan_shard(cut)


def test_shard_cut_at_a_member_boundary_is_detected(
    tmp_path: Path, shard: Path, samples: list[SceneSample]
) -> None:
    """A tar cut between members still parses; the missing end record gives it away."""
    offsets = _member_offsets(shard)
    for name in ("s00000001_00.points.npy", TRAILER_MEMBER):
        cut = _cut(shard, tmp_path / "train-000002.tar", offsets[name][0])
        with pytest.raises(ShardError, match="no end record") as info:
            list(iter_shard(cut))
        assert "train-000002.tar" in str(info.value)


def test_truncated_shard_in_warn_mode_keeps_the_intact_part(
    tmp_path: Path, shard: Path, samples: list[SceneSample], caplog: pytest.LogCaptureFixture
) -> None:
    offsets = _member_offsets(shard)
    size = offsets["s00000001_00.masks.npy"][1] + 10  # inside the third sample
    cut = _cut(shard, tmp_path / "train-000004.tar", size)
    with caplog.at_level(logging.WARNING, logger="graspnet2.data.shards"):
        got = list(iter_shard(cut, on_error="warn"))
    assert got == samples[:2]
    assert any("train-000004.tar" in r.getMessage() for r in caplog.records)


def test_corrupt_payload_fails_its_checksum(
    tmp_path: Path, shard: Path, samples: list[SceneSample], caplog: pytest.LogCaptureFixture
) -> None:
    data = bytearray(shard.read_bytes())
    start = _member_offsets(shard)["s00000000_01.labels.npy"][1]
    data[start + 500] ^= 0xFF  # a float inside the array, not its header: np.load would accept it
    bad = tmp_path / "train-000005.tar"
    bad.write_bytes(bytes(data))
    with pytest.raises(
        ShardError, match=r"train-000005.tar: sample s00000000_01: labels.npy fails"
    ):
        list(iter_shard(bad))
    with caplog.at_level(logging.WARNING, logger="graspnet2.data.shards"):
        got = list(iter_shard(bad, on_error="warn"))
    assert got == [samples[0], samples[2], samples[3]]
    assert sum("s00000000_01" in r.getMessage() for r in caplog.records) == 1


def test_corrupt_tar_header_is_detected(tmp_path: Path, shard: Path) -> None:
    data = bytearray(shard.read_bytes())
    header = _member_offsets(shard)["s00000001_00.grasps.npz"][0]
    data[header : header + 100] = b"\x07" * 100  # name field: the header checksum fails
    bad = tmp_path / "train-000006.tar"
    bad.write_bytes(bytes(data))
    with pytest.raises(ShardError, match="train-000006.tar"):
        list(iter_shard(bad))
    with pytest.raises(ShardError, match="train-000006.tar"):
        scan_shard(bad)


@pytest.mark.parametrize("content", [b"", b"not a tar file at all" * 100])
def test_garbage_and_missing_files(tmp_path: Path, content: bytes) -> None:
    bad = tmp_path / "val-000000.tar"
    bad.write_bytes(content)
    with pytest.raises(ShardError, match="val-000000.tar"):
        list(iter_shard(bad))
    assert list(iter_shard(bad, on_error="warn")) == []
    with pytest.raises(ShardError, match="val-000009.tar"):
        list(iter_shard(tmp_path / "val-000009.tar"))


def _rewrite(src: Path, dst: Path, edit) -> Path:
    """Copy a shard member by member through ``edit(name, data) -> [(name, data), ...]``."""
    with tarfile.open(src) as tar_in, tarfile.open(dst, "w") as tar_out:
        for m in tar_in.getmembers():
            for name, data in edit(m.name, tar_in.extractfile(m).read()):
                info = tarfile.TarInfo(name)
                info.size = len(data)
                tar_out.addfile(info, io.BytesIO(data))
    return dst


def test_missing_member_raises_and_warn_skips_the_sample(
    tmp_path: Path, shard: Path, samples: list[SceneSample]
) -> None:
    def drop_masks(name, data):
        return [] if name == "s00000001_00.masks.npy" else [(name, data)]

    bad = _rewrite(shard, tmp_path / "train-000007.tar", drop_masks)
    with pytest.raises(
        ShardError, match=r"train-000007.tar: sample s00000001_00: missing members \['masks.npy'\]"
    ):
        list(iter_shard(bad))
    assert list(iter_shard(bad, on_error="warn")) == [samples[0], samples[1], samples[3]]


def test_undecodable_member_is_an_error(tmp_path: Path, shard: Path) -> None:
    """A member rewritten with a matching checksum but an invalid payload is still refused."""

    def garble(name, data):
        if name == "s00000000_00.grasps.npz":
            return [(name, b"PK-not-a-zip")]
        if name == "s00000000_00.crc32.json":
            import zlib

            crcs = json.loads(data)
            crcs["grasps.npz"] = zlib.crc32(b"PK-not-a-zip")
            return [(name, json.dumps(crcs).encode())]
        return [(name, data)]

    bad = _rewrite(shard, tmp_path / "train-000008.tar", garble)
    with pytest.raises(ShardError, match="s00000000_00: grasps.npz is not a valid .npz"):
        list(iter_shard(bad))


def test_sample_of_another_split_is_refused(tmp_path: Path, shard: Path) -> None:
    renamed = tmp_path / "test-000000.tar"
    renamed.write_bytes(shard.read_bytes())
    with pytest.raises(ShardError, match="split 'train', the shard of 'test'"):
        list(iter_shard(renamed))


def test_on_error_is_checked(shard: Path) -> None:
    with pytest.raises(ValueError, match="on_error"):
        iter_shard(shard, on_error="ignore")  # type: ignore[arg-type]  # checked at the call


# -------------------------------------------------------------------------------- manifest
def test_manifest_lists_shards_per_split(tmp_path: Path) -> None:
    infos = write_synthetic_dataset(
        tmp_path, scenes={"train": 5, "val": 1, "test": 2}, num_points=64
    )
    assert [p.name for p in list_shards(tmp_path)] == [
        "train-000000.tar", "train-000001.tar", "train-000002.tar", "val-000000.tar",
        "test-000000.tar",
    ]  # fmt: skip
    manifest = build_manifest(tmp_path)
    assert manifest.num_samples("train") == 10 and manifest.num_scenes("train") == 5
    assert manifest.num_samples("test") == 4
    assert [s.num_samples for s in manifest.shards["train"]] == [4, 4, 2]
    path = write_manifest(manifest)
    assert path == tmp_path / MANIFEST_NAME
    data = json.loads(path.read_text())
    assert data["num_samples"] == {"train": 10, "val": 2, "test": 4}
    assert data["splits"]["val"][0]["name"] == "val-000000.tar"
    loaded = load_manifest(tmp_path)
    assert loaded == DatasetManifest.from_json(tmp_path, data) == manifest
    assert sum(i.num_samples for i in infos) == 16


def test_stale_or_broken_manifest_is_rebuilt(tmp_path: Path) -> None:
    write_synthetic_dataset(tmp_path, scenes={"train": 2}, num_points=64)
    load_manifest(tmp_path, write=True)
    write_shard(shard_path(tmp_path, "test", 0), _samples("test", scenes=1, first=50))
    assert load_manifest(tmp_path).num_samples("test") == 2  # stale: rescanned
    (tmp_path / MANIFEST_NAME).write_text("{not json")
    assert load_manifest(tmp_path, write=True).num_samples("train") == 4
    assert json.loads((tmp_path / MANIFEST_NAME).read_text())["num_samples"]["test"] == 2


def test_scene_in_two_splits_is_refused(tmp_path: Path) -> None:
    write_shard(shard_path(tmp_path, "train", 0), _samples("train", scenes=2))
    leaked = [
        dataclasses.replace(s, split="test", view_index=s.view_index + 5)
        for s in _samples("train", scenes=1)
    ]
    write_shard(shard_path(tmp_path, "test", 0), leaked)
    with pytest.raises(DatasetError, match=r"s00000000 \(train and test\).*by scene"):
        build_manifest(tmp_path)


def test_duplicate_sample_across_shards_is_refused(tmp_path: Path) -> None:
    write_shard(shard_path(tmp_path, "train", 0), _samples(scenes=1))
    write_shard(shard_path(tmp_path, "train", 1), _samples(scenes=1))
    with pytest.raises(DatasetError, match="s00000000_00 is in both"):
        build_manifest(tmp_path)


def test_truncated_shard_fails_the_scan(tmp_path: Path, shard: Path) -> None:
    _cut(shard, shard, shard.stat().st_size // 2)
    with pytest.raises(ShardError, match="train-000000.tar"):
        build_manifest(tmp_path)


def test_missing_root(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="does not exist"):
        load_manifest(tmp_path / "nowhere")
