"""stage=scenes end to end: shards per split, resume, determinism, DataModule reading them."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hydra import compose, initialize_config_dir

from graspnet2.data.datamodule import SceneDataConfig, SceneDataModule
from graspnet2.data.schema import PointSource
from graspnet2.data.shard_names import list_shards
from graspnet2.data.shards import iter_shard
from graspnet2.data.transforms import PreprocessConfig
from graspnet2.pipelines.datagen import run
from graspnet2.pipelines.paths import CONFIG_DIR

FAST = [
    "labelling.num_points=60",
    "labelling.num_rotations=12",
    "num_workers=1",
    "rrd_objects=0",
    "camera.cameras_per_scene=2",
    "camera.intrinsics.width=320",
    "camera.intrinsics.height=240",
    "camera.intrinsics.fx=307.5",
    "camera.intrinsics.fy=307.5",
    "camera.intrinsics.cx=159.5",
    "camera.intrinsics.cy=119.5",
    "scene.drop.max_objects=3",
]


def _cfg(out: Path, root: Path, *overrides: str):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(
            config_name="datagen",
            overrides=[
                f"paths.output_dir={out}",
                "objects=mesh_folder",
                f"objects.root={root}",
                *FAST,
                *overrides,
            ],
        )


@pytest.fixture(scope="module")
def planned(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("meshes")
    (root / "meshes").mkdir()
    trimesh.creation.box(extents=(0.03, 0.05, 0.08)).export(root / "meshes" / "box.obj")
    trimesh.creation.cylinder(radius=0.02, height=0.09).export(root / "meshes" / "can.obj")
    trimesh.creation.box(extents=(0.025, 0.04, 0.04)).export(root / "meshes" / "cube.obj")
    out = tmp_path_factory.mktemp("out")
    run(_cfg(out, root, "stage=objects"))
    return out, root


def test_scenes_write_split_shards_and_resume(planned) -> None:
    out, root = planned
    cfg = _cfg(out, root, "stage=scenes", "num_scenes=6", "scenes_per_shard=2", "rrd_samples=2")
    metrics = run(cfg)
    assert metrics["scenes"] == 6 and metrics["samples"] > 0
    dataset = out / "quickstart" / "dataset"
    shards = list_shards(dataset)
    assert shards and all(p.name.split("-")[0] in ("train", "val", "test") for p in shards)
    manifest = json.loads((dataset / "dataset.json").read_text())
    assert manifest  # written atomically next to the shards
    scene_split: dict[str, str] = {}
    positives_per_view, transferred_per_view = [], []
    for path in shards:
        for sample in iter_shard(path):
            category = sample.masks[:, 2] > 0
            positive = category & (sample.labels[:, 6] > 0.5)
            positives_per_view.append(int(positive.sum()))
            transferred_per_view.append(int(np.sum(positive & (sample.point_source == 1))))
            assert scene_split.setdefault(sample.scene_id, sample.split) == sample.split
            assert sample.split == path.name.split("-")[0]
            src = sample.point_source
            assert np.any(src == PointSource.GROUND) and np.any(src == PointSource.OBSERVED)
            # every added grasp point is the point of a collision-free world grasp
            pos = sample.points_world[src == PointSource.POSITIVE]
            if len(pos):
                d = np.linalg.norm(pos[:, None] - sample.grasps["points"][None], axis=2).min(axis=1)
                assert np.all(d < 1e-6)
            assert abs(sample.points_world[:, 0]).max() <= 0.1 + 1e-6
    assert (out / "quickstart" / "scenes.rrd").stat().st_size > 1000
    assert (out / "quickstart" / "scenes.png").read_bytes()[:4] == b"\x89PNG"
    # the dataset summary in dataset.json agrees with the stored samples
    summary = manifest["summary"]
    assert summary["views"] == len(positives_per_view) == metrics["samples"]
    assert summary["positives_per_view"]["median"] == pytest.approx(
        float(np.median(positives_per_view))
    )
    assert summary["positives_per_view"]["p90"] == pytest.approx(
        float(np.percentile(positives_per_view, 90))
    )
    assert summary["views_without_positive"] == sum(p == 0 for p in positives_per_view)
    assert summary["transferred_per_view"]["median"] == pytest.approx(
        float(np.median(transferred_per_view))
    )
    # label transfer is on by default: observed points carry most of the positives
    assert sum(transferred_per_view) > sum(positives_per_view) / 2
    assert 0 <= summary["scene_objects_without_grasp"] <= summary["scene_objects"]
    assert metrics["positives_per_view_median"] == summary["positives_per_view"]["median"]
    before = {p.name: p.stat().st_mtime_ns for p in shards}
    again = run(cfg)
    assert again["shards_done"] == 0  # resume: every shard has its marker
    assert {p.name: p.stat().st_mtime_ns for p in list_shards(dataset)} == before


def test_scenes_are_deterministic(planned, tmp_path: Path) -> None:
    out, root = planned
    a = _cfg(
        out,
        root,
        "stage=scenes",
        "num_scenes=2",
        "scenes_per_shard=2",
        "rrd_samples=0",
        f"dataset_dir={tmp_path / 'a'}",
    )
    b = _cfg(
        out,
        root,
        "stage=scenes",
        "num_scenes=2",
        "scenes_per_shard=2",
        "rrd_samples=0",
        f"dataset_dir={tmp_path / 'b'}",
    )
    run(a)
    run(b)
    sa = [s for p in list_shards(tmp_path / "a") for s in iter_shard(p)]
    sb = [s for p in list_shards(tmp_path / "b") for s in iter_shard(p)]
    assert len(sa) == len(sb) > 0
    for x, y in zip(sa, sb, strict=True):
        assert x.key == y.key
        assert np.allclose(x.points_world, y.points_world, atol=1e-6)
        assert np.array_equal(x.point_source, y.point_source)


def test_datamodule_streams_generated_scenes(planned, tmp_path: Path) -> None:
    out, root = planned
    dataset = tmp_path / "ds"
    run(
        _cfg(
            out,
            root,
            "stage=scenes",
            "num_scenes=6",
            "scenes_per_shard=1",
            "rrd_samples=0",
            f"dataset_dir={dataset}",
            "scene.split_fractions=[0.5,0.25,0.25]",
        )
    )
    splits = {p.name.split("-")[0] for p in list_shards(dataset)}
    assert "train" in splits
    dm = SceneDataModule(
        SceneDataConfig(
            root=str(dataset),
            batch_size=2,
            num_workers=0,
            preprocess=PreprocessConfig(num_points=1024),
        )
    )
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert tuple(batch.points.shape) == (2, 1024, 3)
    assert tuple(batch.labels.shape) == (2, 1024, 8) and tuple(batch.masks.shape) == (2, 1024, 4)
    # centred and scaled by M = 0.33: a 200 mm tote spans well under one unit
    assert float(batch.points.abs().max()) < 1.0


def test_resume_refuses_other_settings(planned, tmp_path: Path) -> None:
    from graspnet2.pipelines.config import ConfigError

    out, root = planned
    base = ["stage=scenes", "num_scenes=2", "rrd_samples=0", f"dataset_dir={tmp_path / 'd'}"]
    run(_cfg(out, root, *base, "scenes_per_shard=2"))
    with pytest.raises(ConfigError, match="scenes_per_shard"):
        run(_cfg(out, root, *base, "scenes_per_shard=1"))
    grown = run(_cfg(out, root, *base[:1], "num_scenes=4", *base[2:], "scenes_per_shard=2"))
    assert grown["shards_done"] == 1  # only the new shard


def _scene_ids(dataset: Path) -> list[str]:
    return sorted(
        sid
        for split in json.loads((dataset / "dataset.json").read_text())["splits"].values()
        for shard in split
        for sid in shard["scene_ids"]
    )


def test_growing_num_scenes_completes_the_partial_last_shard(planned, tmp_path: Path) -> None:
    out, root = planned
    base = ["stage=scenes", "scenes_per_shard=2", "rrd_samples=0", f"dataset_dir={tmp_path}"]
    run(_cfg(out, root, *base, "num_scenes=3"))  # shard 1 holds scene 2 only
    assert _scene_ids(tmp_path) == ["s00000000", "s00000001", "s00000002"]
    grown = run(_cfg(out, root, *base, "num_scenes=4"))
    assert grown["shards_done"] == 1  # shard 1 again, now with scenes 2 and 3
    assert _scene_ids(tmp_path) == [f"s{i:08d}" for i in range(4)]
    marker = json.loads((tmp_path / "_done" / "shard-000001.json").read_text())
    assert marker["scene_indices"] == [2, 3]


def test_lowering_num_scenes_without_overwrite_is_refused(planned, tmp_path: Path) -> None:
    from graspnet2.pipelines.config import ConfigError

    out, root = planned
    base = ["stage=scenes", "scenes_per_shard=1", "rrd_samples=0", f"dataset_dir={tmp_path}"]
    run(_cfg(out, root, *base, "num_scenes=2"))
    with pytest.raises(ConfigError, match="beyond num_scenes=1.*overwrite=true"):
        run(_cfg(out, root, *base, "num_scenes=1"))


def test_overwrite_removes_the_shards_it_replaces(planned, tmp_path: Path) -> None:
    out, root = planned
    base = ["stage=scenes", "scenes_per_shard=1", "rrd_samples=0", f"dataset_dir={tmp_path}"]
    run(_cfg(out, root, *base, "num_scenes=3"))
    assert len(list((tmp_path / "_done").glob("shard-*.json"))) == 3
    # other settings (one camera per scene) and fewer scenes: nothing of the old run may stay
    run(_cfg(out, root, *base, "num_scenes=1", "camera.cameras_per_scene=1", "overwrite=true"))
    assert [p.name for p in (tmp_path / "_done").glob("shard-*.json")] == ["shard-000000.json"]
    assert {p.name.split("-")[1] for p in list_shards(tmp_path)} == {"000000.tar"}
    assert _scene_ids(tmp_path) == ["s00000000"]
    samples = [s for p in list_shards(tmp_path) for s in iter_shard(p)]
    assert len(samples) <= 1 and all(s.view_index == 0 for s in samples)
    settings = json.loads((tmp_path / "_done" / "settings.json").read_text())
    assert settings["generator"]["cameras_per_scene"] == 1


def test_a_shard_whose_files_are_gone_is_generated_again(planned, tmp_path: Path) -> None:
    out, root = planned
    cfg = _cfg(
        out, root, "stage=scenes", "num_scenes=1", "rrd_samples=0", f"dataset_dir={tmp_path}"
    )
    run(cfg)
    before = {p.name: p.read_bytes() for p in list_shards(tmp_path)}
    for path in list_shards(tmp_path):
        path.unlink()
    assert run(cfg)["shards_done"] == 1  # the marker alone does not count as done
    assert {p.name: p.read_bytes() for p in list_shards(tmp_path)} == before


@pytest.mark.slow
def test_kill_9_of_scene_generation_then_rerun_is_byte_identical(planned, tmp_path: Path) -> None:
    import os
    import signal
    import subprocess
    import sys
    import time

    out, root = planned
    repo = Path(__file__).resolve().parents[2]
    args = [
        sys.executable,
        str(repo / "datagen" / "generate.py"),
        f"paths.output_dir={out}",
        "objects=mesh_folder",
        f"objects.root={root}",
        *[a for a in FAST if not a.startswith("num_workers")],
        "num_workers=2",
        "stage=scenes",
        "num_scenes=6",
        "scenes_per_shard=1",
        "rrd_samples=0",
    ]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    subprocess.run([*args, f"dataset_dir={whole}"], env=env, check=True, capture_output=True)
    proc = subprocess.Popen(
        [*args, f"dataset_dir={killed}"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 600
    while not list((killed / "_done").glob("shard-*.json")):
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.1)
    os.kill(proc.pid, signal.SIGKILL)  # mid-run: the workers die with it
    proc.wait()
    assert len(list((killed / "_done").glob("shard-*.json"))) < 6
    subprocess.run([*args, f"dataset_dir={killed}"], env=env, check=True, capture_output=True)
    assert {p.name: p.read_bytes() for p in list_shards(killed)} == {
        p.name: p.read_bytes() for p in list_shards(whole)
    }


def test_scenes_before_their_objects_say_which_command_to_run(planned, tmp_path: Path) -> None:
    out, root = planned
    cfg = _cfg(out, root, "stage=scenes", "num_scenes=1", "run_name=unplanned", "rrd_samples=0")
    with pytest.raises(FileNotFoundError, match="no grasp databases .* stage=objects"):
        run(cfg)
