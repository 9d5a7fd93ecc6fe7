"""stage=scenes end to end: shards per split, resume, determinism, DataModule reading them.

Generating a scene is the cost here (drop, collision checks, label transfer: seconds each), so
one dataset of six scenes is generated per module (``generated``) and the resume tests work on
copies of it (copying the shards is cheap; markers name their files relative to the folder).
"""

from __future__ import annotations

import json
import shutil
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
from tests.overrides import SMALL_CAMERA

FAST = [
    "labelling.num_points=60",
    "labelling.num_rotations=12",
    "num_workers=1",
    "rrd_objects=0",
    "camera.cameras_per_scene=2",
    *SMALL_CAMERA,
    "scene.drop.max_objects=3",
    # a few hundred transfer candidates per view; checking 60 still transfers most positives
    "scene.transfer.max_checks_per_view=60",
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


GENERATED = ["stage=scenes", "num_scenes=6", "scenes_per_shard=2"]


@pytest.fixture(scope="module")
def generated(planned) -> tuple[Path, dict[str, float]]:
    """Six scenes in three shards of two at the default dataset_dir, and the run's metrics."""
    out, root = planned
    metrics = run(_cfg(out, root, *GENERATED, "rrd_samples=2"))
    return out / "quickstart" / "dataset", metrics


def _copy(dataset: Path, to: Path) -> Path:
    """A copy of a generated dataset to grow, resume or overwrite (file times kept)."""
    return Path(shutil.copytree(dataset, to))


def test_scenes_write_split_shards_and_resume(planned, generated) -> None:
    out, root = planned
    cfg = _cfg(out, root, *GENERATED, "rrd_samples=2")
    dataset, metrics = generated
    assert metrics["scenes"] == 6 and metrics["samples"] > 0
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


def _first_shard_again(planned, generated, dataset: Path, *overrides: str) -> tuple[list, list]:
    """The six-scene run's first two scenes, and the same two generated again into
    ``dataset`` (without the .rrd, with ``overrides``), both sorted by key."""
    out, root = planned
    scenes = ("stage=scenes", "num_scenes=2", "scenes_per_shard=2", "rrd_samples=0")
    run(_cfg(out, root, *scenes, *overrides, f"dataset_dir={dataset}"))
    first = {"s00000000", "s00000001"}
    before = [s for p in list_shards(generated[0]) for s in iter_shard(p) if s.scene_id in first]
    again = [s for p in list_shards(dataset) for s in iter_shard(p)]
    before, again = sorted(before, key=lambda s: s.key), sorted(again, key=lambda s: s.key)
    assert len(before) == len(again) > 0
    return before, again


def test_scenes_are_deterministic(planned, generated, tmp_path: Path) -> None:
    """Another run of the first shard's two scenes, into another folder, without the .rrd,
    gives the samples of the six-scene run bit for bit (a scene depends on (seed, index))."""
    sa, sb = _first_shard_again(planned, generated, tmp_path / "b")
    for x, y in zip(sa, sb, strict=True):
        assert x.key == y.key
        assert np.allclose(x.points_world, y.points_world, atol=1e-6)
        assert np.array_equal(x.point_source, y.point_source)


def test_fall_back_rotation_sets_only_add_rotations(planned, generated, tmp_path: Path) -> None:
    """The first shard's scenes again with scene.transfer.fallback_rotations=false: the same
    points, labels and masks; every rotation set of the default run holds the off run's
    (bit 0, the labelled r, always), and the default holds more rotations in all."""
    on, without = _first_shard_again(
        planned, generated, tmp_path / "off", "scene.transfer.fallback_rotations=false"
    )
    bits_on = bits_off = 0
    for x, y in zip(on, without, strict=True):
        assert np.array_equal(x.points_world, y.points_world)
        assert np.array_equal(x.labels, y.labels) and np.array_equal(x.masks, y.masks)
        a, b = x.rotation_mask.astype(np.uint64), y.rotation_mask.astype(np.uint64)
        assert np.all((a & b) == b)  # a superset, point by point
        bits_on += sum(int(v).bit_count() for v in a)
        bits_off += sum(int(v).bit_count() for v in b)
    assert bits_on > bits_off


def test_datamodule_streams_generated_scenes(generated, tmp_path: Path) -> None:
    dataset = _copy(generated[0], tmp_path / "ds")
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


def test_resume_refuses_other_settings(planned, generated, tmp_path: Path) -> None:
    from graspnet2.pipelines.config import ConfigError

    out, root = planned
    dataset = _copy(generated[0], tmp_path / "d")
    base = ["stage=scenes", "num_scenes=6", "rrd_samples=0", f"dataset_dir={dataset}"]
    with pytest.raises(ConfigError, match="scenes_per_shard"):
        run(_cfg(out, root, *base, "scenes_per_shard=1"))
    grown = run(_cfg(out, root, *base[:1], "num_scenes=8", *base[2:], "scenes_per_shard=2"))
    assert grown["shards_done"] == 1  # only the new shard


def test_a_dataset_without_its_settings_is_not_extended(planned, generated, tmp_path) -> None:
    """Its settings.json lost: another run's settings would mix with its shards unchecked."""
    from graspnet2.pipelines.config import ConfigError

    out, root = planned
    dataset = _copy(generated[0], tmp_path / "d")
    (dataset / "_done" / "settings.json").unlink()
    before = sorted(p.name for p in dataset.iterdir())
    base = ["stage=scenes", "rrd_samples=0", f"dataset_dir={dataset}", "num_scenes=6"]
    for other in ([], ["camera.cameras_per_scene=1"]):
        with pytest.raises(ConfigError, match="no _done/settings.json.*To recover"):
            run(_cfg(out, root, *base, "scenes_per_shard=2", *other))
    assert sorted(p.name for p in dataset.iterdir()) == before  # nothing written
    again = run(_cfg(out, root, *base, "scenes_per_shard=2", "overwrite=true"))
    assert again["shards_done"] == 3 and (dataset / "_done" / "settings.json").is_file()


def test_a_dataset_with_damaged_settings_is_not_extended(planned, generated, tmp_path) -> None:
    """A truncated settings.json checks nothing: refused by name, never rewritten in place."""
    from graspnet2.pipelines.config import ConfigError

    out, root = planned
    dataset = _copy(generated[0], tmp_path / "d")
    settings = dataset / "_done" / "settings.json"
    settings.write_text(settings.read_text()[:20])
    base = ["stage=scenes", "rrd_samples=0", f"dataset_dir={dataset}", "num_scenes=6"]
    with pytest.raises(ConfigError, match=r"settings.json is damaged .*overwrite=true"):
        run(_cfg(out, root, *base, "scenes_per_shard=2"))
    assert len(settings.read_text()) == 20  # left as it was, for the user to mend


def _scene_ids(dataset: Path) -> list[str]:
    return sorted(
        sid
        for split in json.loads((dataset / "dataset.json").read_text())["splits"].values()
        for shard in split
        for sid in shard["scene_ids"]
    )


def test_growing_num_scenes_completes_the_partial_last_shard(
    planned, generated, tmp_path: Path
) -> None:
    out, root = planned
    dataset = _copy(generated[0], tmp_path / "d")
    base = ["stage=scenes", "scenes_per_shard=2", "rrd_samples=0", f"dataset_dir={dataset}"]
    run(_cfg(out, root, *base, "num_scenes=7"))  # shard 3 holds scene 6 only
    assert _scene_ids(dataset) == [f"s{i:08d}" for i in range(7)]
    grown = run(_cfg(out, root, *base, "num_scenes=8"))
    assert grown["shards_done"] == 1  # shard 3 again, now with scenes 6 and 7
    assert _scene_ids(dataset) == [f"s{i:08d}" for i in range(8)]
    marker = json.loads((dataset / "_done" / "shard-000003.json").read_text())
    assert marker["scene_indices"] == [6, 7]


def test_lowering_num_scenes_without_overwrite_is_refused(
    planned, generated, tmp_path: Path
) -> None:
    from graspnet2.pipelines.config import ConfigError

    out, root = planned
    dataset = _copy(generated[0], tmp_path / "d")
    base = ["stage=scenes", "scenes_per_shard=2", "rrd_samples=0", f"dataset_dir={dataset}"]
    with pytest.raises(ConfigError, match="beyond num_scenes=4.*overwrite=true"):
        run(_cfg(out, root, *base, "num_scenes=4"))
    # a partial last shard: its marker holds more scenes than the lowered count gives it
    with pytest.raises(ConfigError, match="holds 2 scenes in shard 2.*overwrite=true"):
        run(_cfg(out, root, *base, "num_scenes=5"))
    # other settings: refused, naming the leaf key and both values, not only 'generator'
    with pytest.raises(ConfigError, match=r"generator.cameras_per_scene: 2 -> 1\b.*overwrite"):
        run(_cfg(out, root, *base, "num_scenes=6", "camera.cameras_per_scene=1"))


def test_overwrite_removes_the_shards_it_replaces(planned, generated, tmp_path: Path) -> None:
    out, root = planned
    dataset = _copy(generated[0], tmp_path / "d")
    assert len(list((dataset / "_done").glob("shard-*.json"))) == 3
    # other settings (one camera per scene, one scene per shard) and fewer scenes: nothing of
    # the old run may stay
    base = ["stage=scenes", "scenes_per_shard=1", "rrd_samples=0", f"dataset_dir={dataset}"]
    run(_cfg(out, root, *base, "num_scenes=1", "camera.cameras_per_scene=1", "overwrite=true"))
    assert [p.name for p in (dataset / "_done").glob("shard-*.json")] == ["shard-000000.json"]
    assert {p.name.split("-")[1] for p in list_shards(dataset)} == {"000000.tar"}
    assert _scene_ids(dataset) == ["s00000000"]
    samples = [s for p in list_shards(dataset) for s in iter_shard(p)]
    assert len(samples) <= 1 and all(s.view_index == 0 for s in samples)
    settings = json.loads((dataset / "_done" / "settings.json").read_text())
    assert settings["generator"]["cameras_per_scene"] == 1


def test_a_shard_whose_files_are_gone_is_generated_again(
    planned, generated, tmp_path: Path
) -> None:
    out, root = planned
    dataset = _copy(generated[0], tmp_path / "d")
    cfg = _cfg(out, root, *GENERATED, "rrd_samples=0", f"dataset_dir={dataset}")
    before = {p.name: p.read_bytes() for p in list_shards(dataset)}
    for path in list_shards(dataset):
        if path.name.endswith("-000001.tar"):
            path.unlink()
    assert run(cfg)["shards_done"] == 1  # the marker alone does not count as done
    assert {p.name: p.read_bytes() for p in list_shards(dataset)} == before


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


def test_a_dataset_of_an_older_sample_format_is_not_extended(
    planned, generated, tmp_path: Path
) -> None:
    """Shards written before the rotation sets must not be mixed with new ones: a dataset
    whose settings record another sample format (or none) refuses a resume."""
    from graspnet2.pipelines.config import ConfigError

    out, root = planned
    dataset = _copy(generated[0], tmp_path / "d")
    settings = dataset / "_done" / "settings.json"
    values = json.loads(settings.read_text())
    assert values["sample_format"] == 2
    del values["sample_format"]  # as written before the rotation sets
    settings.write_text(json.dumps(values))
    base = ["stage=scenes", "num_scenes=8", "rrd_samples=0", f"dataset_dir={dataset}"]
    with pytest.raises(ConfigError, match="sample_format"):
        run(_cfg(out, root, *base))
