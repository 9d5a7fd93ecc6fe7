"""Preprocessing (paper V) and the streaming DataModule: splits, ranks x workers, shuffling."""

from __future__ import annotations

import dataclasses
import logging
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import pytest
import torch

from graspnet2.data.datamodule import SceneBatch, SceneDataConfig, SceneDataModule, collate_scenes
from graspnet2.data.errors import DataConfigError, DatasetError, SampleError, ShardError
from graspnet2.data.manifest import load_manifest
from graspnet2.data.schema import PointSource, SceneSample
from graspnet2.data.shard_names import ShardInfo, shard_path
from graspnet2.data.shards import write_shard
from graspnet2.data.stream import SceneStream, assign_shards, equalized_counts
from graspnet2.data.synthetic import random_scene_sample, write_synthetic_dataset
from graspnet2.data.transforms import (
    PreprocessConfig,
    from_world,
    normalize_cloud,
    preprocess,
    resample_indices,
    sample_rng,
    to_world,
)
from tests.import_probe import packages_loaded_by, probe_group

NUM_POINTS = 200
REPO = Path(__file__).resolve().parents[2]


# ================================================================================ transforms
def _indexed_sample(n: int) -> SceneSample:
    """Points, labels, masks and sources that all encode the row index i."""
    i = np.arange(n, dtype=np.float64)
    points = np.column_stack([1e-3 * i, np.sin(i), 0.05 + 0.01 * np.cos(i)])
    labels = np.zeros((n, 8))
    labels[:, 0] = i  # unsupervised normal column: free to hold the index
    masks = np.zeros((n, 4))
    masks[:, 2] = i % 2
    source = np.where(i % 2 == 0, PointSource.GROUND, PointSource.OBSERVED)
    segment = np.where(source == PointSource.GROUND, -1, 0)
    return SceneSample.from_arrays(
        scene_id="s00000042",
        view_index=1,
        seed=0,
        split="train",
        points_world=points,
        labels=labels,
        masks=masks,
        point_source=source,
        segment_id=segment,
        meta={
            "object_names": ["box"],
            "T_world_obj": [np.eye(4)],
            "T_world_cam": np.eye(4),
            "intrinsics": {
                "width": 64,
                "height": 48,
                "fx": 50.0,
                "fy": 50.0,
                "cx": 32.0,
                "cy": 24.0,
            },
        },
    )


def _no_jitter(num_points: int) -> PreprocessConfig:
    return PreprocessConfig(num_points=num_points, jitter_std_m=0.0)


def test_zero_mean_and_scale() -> None:
    s = _indexed_sample(500)
    out = preprocess(s, _no_jitter(500), np.random.default_rng(0), train=True)
    assert out.points.shape == (500, 3) and out.points.dtype == np.float32
    np.testing.assert_allclose(out.points.mean(axis=0), 0.0, atol=1e-6)
    expected = (
        s.points_world.astype(np.float64) - s.points_world.mean(axis=0, dtype=np.float64)
    ) / 0.33
    np.testing.assert_allclose(out.points, expected[out.index], atol=1e-6)
    np.testing.assert_allclose(out.centroid_world, s.points_world.mean(axis=0, dtype=np.float64))
    assert out.scale == 0.33
    uncentred = preprocess(
        s, dataclasses.replace(_no_jitter(500), center=False), np.random.default_rng(0), train=True
    )
    np.testing.assert_array_equal(uncentred.centroid_world, 0.0)
    np.testing.assert_allclose(uncentred.points, s.points_world[uncentred.index] / 0.33, rtol=1e-6)


def test_resampling_without_replacement() -> None:
    index = resample_indices(1000, 300, np.random.default_rng(1))
    assert index.shape == (300,) and index.dtype == np.int64
    assert len(np.unique(index)) == 300 and index.min() >= 0 and index.max() < 1000


def test_resampling_with_replacement_keeps_every_point() -> None:
    index = resample_indices(70, 300, np.random.default_rng(2))
    assert index.shape == (300,)
    counts = np.bincount(index, minlength=70)
    assert counts.min() >= 1 and counts.sum() == 300
    assert not np.array_equal(index[:70], np.arange(70))  # shuffled, not padded at the end


@pytest.mark.parametrize("n", [50, 200, 1000])
def test_labels_masks_and_sources_stay_aligned(n: int) -> None:
    s = _indexed_sample(n)
    out = preprocess(
        s, PreprocessConfig(num_points=NUM_POINTS), np.random.default_rng(3), train=True
    )
    assert out.labels.shape == (NUM_POINTS, 8) and out.masks.shape == (NUM_POINTS, 4)
    np.testing.assert_array_equal(out.labels[:, 0], out.index)
    np.testing.assert_array_equal(out.masks[:, 2], out.index % 2)
    np.testing.assert_array_equal(out.source, np.where(out.index % 2 == 0, 0, 1))
    np.testing.assert_array_equal(out.segment, np.where(out.index % 2 == 0, -1, 0))
    assert out.source.dtype == np.int8 and out.segment.dtype == np.int16
    # the points are the same rows: back in the world frame within the jitter
    world = to_world(out.points, out.centroid_world, out.scale)
    np.testing.assert_allclose(world, s.points_world[out.index], atol=6e-3)


def test_unit_labels_are_unchanged() -> None:
    s = random_scene_sample(np.random.default_rng(4), num_points=400)
    out = preprocess(
        s, PreprocessConfig(num_points=NUM_POINTS), np.random.default_rng(0), train=True
    )
    np.testing.assert_array_equal(out.labels, s.labels[out.index])


def test_to_world_inverts_the_normalisation() -> None:
    rng = np.random.default_rng(5)
    points_world = rng.uniform(-0.1, 0.1, size=(300, 3)) + [0.3, -0.2, 0.05]
    points, centroid, scale = normalize_cloud(points_world, scale_m=0.33)
    np.testing.assert_allclose(to_world(points, centroid, scale), points_world, atol=1e-12)
    np.testing.assert_allclose(from_world(points_world, centroid, scale), points, atol=1e-12)
    # batched torch tensors, one transform per sample
    batch = torch.from_numpy(np.stack([points, 2 * points]))
    centroids = torch.tensor(np.stack([centroid, -centroid]))
    scales = torch.tensor([scale, 0.5])
    world = to_world(batch, centroids, scales)
    assert isinstance(world, torch.Tensor) and world.shape == (2, 300, 3)
    torch.testing.assert_close(world[0], torch.from_numpy(points_world))
    torch.testing.assert_close(from_world(world, centroids, scales), batch)


def test_jitter_statistics() -> None:
    s = _indexed_sample(20000)
    cfg = PreprocessConfig(num_points=20000)
    train = preprocess(s, cfg, np.random.default_rng(6), train=True)
    clean = from_world(
        s.points_world[train.index].astype(np.float64), train.centroid_world, train.scale
    )
    noise = train.points - clean
    assert abs(noise.std() / (0.001 / 0.33) - 1.0) < 0.02
    assert np.abs(noise.mean(axis=0)).max() < 4 * (0.001 / 0.33) / np.sqrt(20000)
    evaluation = preprocess(s, cfg, np.random.default_rng(6), train=False)
    np.testing.assert_allclose(evaluation.points, clean, atol=1e-6)


def test_preprocessing_is_deterministic_per_seed() -> None:
    s = random_scene_sample(np.random.default_rng(8), num_points=500)
    cfg = PreprocessConfig(num_points=NUM_POINTS)
    a = preprocess(s, cfg, sample_rng(3, s.key, epoch=2), train=True)
    b = preprocess(s, cfg, sample_rng(3, s.key, epoch=2), train=True)
    c = preprocess(s, cfg, sample_rng(4, s.key, epoch=2), train=True)
    d = preprocess(s, cfg, sample_rng(3, s.key, epoch=3), train=True)
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.index, b.index)
    assert not np.array_equal(a.index, c.index) and not np.array_equal(a.index, d.index)


def test_empty_and_nan_clouds_are_refused() -> None:
    with pytest.raises(SampleError, match="empty"):
        normalize_cloud(np.zeros((0, 3)), scale_m=0.33)
    cloud = np.zeros((10, 3))
    cloud[3, 1] = np.nan
    with pytest.raises(SampleError, match="1 points with NaN"):
        normalize_cloud(cloud, scale_m=0.33)
    with pytest.raises(SampleError, match=r"\(N, 3\)"):
        normalize_cloud(np.zeros((10, 2)), scale_m=0.33)
    with pytest.raises(SampleError, match="empty"):
        resample_indices(0, 10, np.random.default_rng(0))


@pytest.mark.parametrize(
    "kwargs", [{"num_points": 0}, {"num_points": 2.5}, {"scale_m": 0.0}, {"jitter_std_m": -1e-3}]
)
def test_preprocess_config_validation(kwargs: dict) -> None:
    with pytest.raises(DataConfigError):
        PreprocessConfig(**kwargs)


# ================================================================================ datamodule
@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """train: 8 shards x 4 samples (16 scenes); val: 2 shards x 4; test: 1 shard x 4."""
    root = tmp_path_factory.mktemp("scenes")
    write_synthetic_dataset(
        root, scenes={"train": 16, "val": 4, "test": 2}, views_per_scene=2, scenes_per_shard=2,
        num_points=256,
    )  # fmt: skip
    return root


def _module(root: Path, **overrides) -> SceneDataModule:
    cfg = SceneDataConfig(
        root=root,
        batch_size=3,
        num_workers=2,
        shuffle_buffer=8,
        preprocess=PreprocessConfig(num_points=NUM_POINTS),
        seed=11,
    )
    dm = SceneDataModule(dataclasses.replace(cfg, **overrides))
    dm.setup()
    return dm


def _keys(loader) -> list[tuple[str, int]]:
    return [k for batch in loader for k in zip(batch.scene_id, batch.view_index, strict=True)]


def _all_keys(root: Path, split: str) -> list[tuple[str, int]]:
    m = load_manifest(root)
    return sorted((sid, v) for info in m.shards[split] for sid in info.scene_ids for v in (0, 1))


def test_batches_are_typed_and_shaped(dataset: Path) -> None:
    dm = _module(dataset)
    batch = next(iter(dm.train_dataloader()))
    assert isinstance(batch, SceneBatch) and batch.batch_size == len(batch) == 3
    assert batch.points.shape == (3, NUM_POINTS, 3) and batch.points.dtype == torch.float32
    assert batch.labels.shape == (3, NUM_POINTS, 8) and batch.labels.dtype == torch.float32
    assert batch.masks.shape == (3, NUM_POINTS, 4) and batch.masks.dtype == torch.float32
    assert batch.source.shape == (3, NUM_POINTS) and batch.source.dtype == torch.int64
    assert batch.segment.shape == (3, NUM_POINTS) and batch.segment.dtype == torch.int64
    assert batch.centroid.shape == (3, 3) and batch.centroid.dtype == torch.float32
    assert batch.scale.shape == (3,) and torch.all(batch.scale == torch.tensor(0.33))
    assert len(batch.scene_id) == len(batch.view_index) == 3
    assert torch.all((batch.source == 0) == (batch.segment == -1))
    moved = batch.to("cpu")
    assert isinstance(moved, SceneBatch) and torch.equal(moved.points, batch.points)
    from lightning.fabric.utilities.apply_func import move_data_to_device

    assert isinstance(move_data_to_device(batch, torch.device("cpu")), SceneBatch)


def test_splits_come_from_shard_names_and_are_by_scene(dataset: Path) -> None:
    dm = _module(dataset, num_workers=0)
    scenes = {
        split: {sid for sid, _ in _keys(dm.dataloader(split))} for split in ("train", "val", "test")
    }
    assert len(scenes["train"]) == 16 and len(scenes["val"]) == 4 and len(scenes["test"]) == 2
    assert not (scenes["train"] & scenes["val"]) and not (scenes["train"] & scenes["test"])
    assert not (scenes["val"] & scenes["test"])
    assert dm.num_samples("train") == 32 and dm.num_samples("val") == 8


@pytest.mark.parametrize("split", ["train", "val"])
def test_every_sample_once_per_epoch_over_2_ranks_x_2_workers(dataset: Path, split: str) -> None:
    dm = _module(dataset)
    per_rank = [_keys(dm.dataloader(split, rank=r, world_size=2)) for r in (0, 1)]
    assert len(per_rank[0]) == len(per_rank[1])  # DDP needs equal work per rank
    seen = per_rank[0] + per_rank[1]
    assert sorted(seen) == _all_keys(dataset, split)
    assert not set(per_rank[0]) & set(per_rank[1])


def test_shard_assignment_partitions_the_shards() -> None:
    shards = [ShardInfo(Path(f"train-{i:06d}.tar"), 4, 0) for i in range(10)]
    slots = [assign_shards(shards, r, 2, w, 3) for r in range(2) for w in range(3)]
    assert sorted(s.path.name for slot in slots for s in slot) == sorted(
        s.path.name for s in shards
    )
    assert equalized_counts(shards[:8], 2, 2) == [8, 8]
    # 5 shards: rank 0 has [0, 2, 4] (worker 0: 0 and 4), rank 1 has [1, 3]
    assert equalized_counts(shards[:5], 2, 2) == [4, 4]
    assert equalized_counts(shards[:5], 2, 1) == [8]


def test_uneven_shards_are_cut_to_equal_ranks(tmp_path: Path, caplog) -> None:
    write_synthetic_dataset(tmp_path, scenes={"train": 10}, scenes_per_shard=2, num_points=64)
    dm = _module(tmp_path, num_workers=0)
    with caplog.at_level(logging.WARNING, logger="graspnet2.data.datamodule"):
        per_rank = [_keys(dm.dataloader("train", rank=r, world_size=2)) for r in (0, 1)]
    assert len(per_rank[0]) == len(per_rank[1]) == 8  # 5 shards of 4: 3 vs 2 shards, cut to 8
    assert not set(per_rank[0]) & set(per_rank[1])
    assert any("4 of 20 samples are left out" in r.getMessage() for r in caplog.records)
    single = _keys(dm.dataloader("train", rank=0, world_size=1))  # one rank: nothing dropped
    assert len(single) == 20


def test_train_shuffles_per_epoch_and_val_does_not(dataset: Path) -> None:
    dm = _module(dataset)
    train = dm.train_dataloader()
    epoch0, epoch1 = _keys(train), _keys(train)  # without a Trainer each pass is the next epoch
    assert sorted(epoch0) == sorted(epoch1) == _all_keys(dataset, "train")
    assert epoch0 != epoch1
    train.set_epoch(0)
    assert _keys(train) == epoch0  # reproducible: seed + epoch
    other_seed = _module(dataset, seed=12).train_dataloader()
    assert _keys(other_seed) != epoch0
    val = dm.val_dataloader()
    first, second = list(val), list(val)
    assert [b.scene_id for b in first] == [b.scene_id for b in second]
    for a, b in zip(first, second, strict=True):
        assert torch.equal(a.points, b.points)  # same resampling, no jitter


def test_jitter_and_resampling_change_between_train_epochs(dataset: Path) -> None:
    dm = _module(dataset, num_workers=0, shuffle_buffer=0)

    loader = dm.train_dataloader()

    def points_by_key() -> dict:
        return {
            (sid, v): batch.points[i]
            for batch in loader
            for i, (sid, v) in enumerate(zip(batch.scene_id, batch.view_index, strict=True))
        }

    a = points_by_key()  # epoch 0
    b = points_by_key()  # epoch 1
    assert a.keys() == b.keys()
    assert all(not torch.equal(a[k], b[k]) for k in a)


def test_missing_root_and_empty_split(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="does not exist"):
        _module(tmp_path / "missing")
    write_synthetic_dataset(tmp_path, scenes={"train": 2, "test": 1}, num_points=64)
    dm = _module(tmp_path)
    with pytest.raises(DatasetError, match=r"no val shards .*train: 1, val: 0, test: 1"):
        dm.val_dataloader()
    with pytest.raises(DatasetError, match="1 shards cannot feed 2 ranks"):
        dm.dataloader("train", rank=0, world_size=2)
    with pytest.raises(DatasetError, match="split must be one of"):
        dm.dataloader("dev")


def test_scene_leaking_across_splits_is_refused(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    s = random_scene_sample(rng, scene_id="s00000001", view_index=0, split="train", num_points=64)
    write_shard(shard_path(tmp_path, "train", 0), [s])
    t = random_scene_sample(rng, scene_id="s00000001", view_index=1, split="val", num_points=64)
    write_shard(shard_path(tmp_path, "val", 0), [t])
    with pytest.raises(DatasetError, match="never by view"):
        _module(tmp_path)


def test_warn_mode_skips_a_corrupt_shard(tmp_path: Path) -> None:
    infos = write_synthetic_dataset(tmp_path, scenes={"train": 4}, num_points=64)
    dm = _module(tmp_path, num_workers=0, on_error="warn")  # manifest of the intact shards
    broken = infos[1].path
    broken.write_bytes(broken.read_bytes()[: broken.stat().st_size // 2])
    keys = _keys(dm.dataloader("train", rank=0, world_size=1))
    assert 4 <= len(keys) < 8 and {sid for sid, _ in keys} >= {"s00000000", "s00000001"}
    with pytest.raises(ShardError, match="train-000001.tar"):
        _module(tmp_path, on_error="raise")  # the stale manifest is rebuilt: the scan fails
    rescanned = _module(tmp_path, num_workers=2, on_error="warn")
    assert rescanned.num_samples("train") == 4  # the broken shard is left out
    assert len(_keys(rescanned.train_dataloader())) == 4


def test_corrupt_shard_in_a_worker_raises_naming_it(tmp_path: Path) -> None:
    infos = write_synthetic_dataset(tmp_path, scenes={"train": 4}, num_points=64)
    dm = _module(tmp_path, num_workers=2)
    import tarfile

    with tarfile.open(infos[0].path) as tar:
        start = tar.getmember("s00000001_01.points.npy").offset_data
    data = bytearray(infos[0].path.read_bytes())
    data[start + 200] ^= 0xFF  # inside the last sample's points; the file size is unchanged
    infos[0].path.write_bytes(bytes(data))
    with pytest.raises(ShardError, match="train-000000.tar"):
        _keys(dm.train_dataloader())


@pytest.mark.parametrize(
    "kwargs",
    [
        {"batch_size": 0},
        {"num_workers": -1},
        {"seed": -1},
        {"on_error": "ignore"},
        {"preprocess": {}},
    ],
)
def test_config_validation(tmp_path: Path, kwargs: dict) -> None:
    with pytest.raises(DataConfigError):
        SceneDataConfig(root=tmp_path, **kwargs)


def test_stream_needs_shards() -> None:
    with pytest.raises(DatasetError):
        SceneStream([], train=True, preprocess=PreprocessConfig())
    with pytest.raises(DatasetError):
        collate_scenes([])


def test_lightning_trainer_gets_a_new_order_each_epoch(dataset: Path) -> None:
    import lightning as L

    class Probe(L.LightningModule):
        def __init__(self) -> None:
            super().__init__()
            self.layer = torch.nn.Linear(3, 1)
            self.train_keys: dict[int, list] = defaultdict(list)
            self.val_keys: dict[int, list] = defaultdict(list)

        def training_step(self, batch: SceneBatch, batch_idx: int) -> torch.Tensor:
            assert isinstance(batch, SceneBatch)
            self.train_keys[self.current_epoch] += list(
                zip(batch.scene_id, batch.view_index, strict=True)
            )
            return self.layer(batch.points).mean()

        def validation_step(self, batch: SceneBatch, batch_idx: int) -> None:
            self.val_keys[self.current_epoch] += list(
                zip(batch.scene_id, batch.view_index, strict=True)
            )

        def configure_optimizers(self):
            return torch.optim.SGD(self.parameters(), lr=0.01)

    dm = SceneDataModule(
        SceneDataConfig(
            root=dataset, batch_size=4, num_workers=2, shuffle_buffer=8,
            preprocess=PreprocessConfig(num_points=64),
        )
    )  # fmt: skip
    probe = Probe()
    trainer = L.Trainer(
        max_epochs=2, accelerator="cpu", devices=1, logger=False, enable_checkpointing=False,
        enable_progress_bar=False, enable_model_summary=False, num_sanity_val_steps=0,
    )  # fmt: skip
    trainer.fit(probe, datamodule=dm)
    t0, t1 = probe.train_keys[0], probe.train_keys[1]
    assert sorted(t0) == sorted(t1) == _all_keys(dataset, "train") and t0 != t1
    assert probe.val_keys[0] == probe.val_keys[1] and sorted(probe.val_keys[0]) == _all_keys(
        dataset, "val"
    )
    assert (dataset / "dataset.json").is_file()  # prepare_data wrote the manifest


def test_hydra_config_instantiates(repo_root: Path, tmp_path: Path) -> None:
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    cfg = OmegaConf.create(
        {
            "paths": {"output_dir": str(tmp_path)},
            "data": OmegaConf.load(repo_root / "conf/data/scenes.yaml"),
        }
    )
    dm = instantiate(cfg.data)
    assert isinstance(dm, SceneDataModule)
    c = dm.config
    assert c.root == tmp_path / "scenes" / "dataset"
    assert (c.batch_size, c.num_workers, c.on_error) == (8, 2, "raise")
    assert c.preprocess == PreprocessConfig(num_points=8192, scale_m=0.33, jitter_std_m=0.001)


@probe_group
def test_data_package_boundaries() -> None:
    """schema/shards/transforms need no torch (datagen imports them); nothing imports pybullet."""
    for mod, forbidden in (
        ("graspnet2.data", {"torch", "lightning", "webdataset", "pybullet", "hydra"}),
        ("graspnet2.data.synthetic", {"torch", "pybullet"}),
        ("graspnet2.data.datamodule", {"pybullet", "hydra", "rerun"}),
    ):
        loaded = packages_loaded_by(mod, forbidden)
        assert not forbidden & loaded, f"{mod} imports {forbidden & loaded}"


@pytest.mark.filterwarnings("ignore:This DataLoader will create 3 worker processes")
def test_counter_of_samples_per_key_is_one(dataset: Path) -> None:
    """Within one rank and several workers no sample is read twice."""
    dm = _module(dataset, num_workers=3)
    counts = Counter(_keys(dm.train_dataloader()))
    assert set(counts.values()) == {1} and len(counts) == 32


def test_keep_labelled_resampling_keeps_every_grasp_point() -> None:
    import numpy as np

    from graspnet2.data.transforms import resample_indices

    rng = np.random.default_rng(0)
    keep = np.zeros(10_000, dtype=bool)
    keep[[3, 500, 9999]] = True
    index = resample_indices(10_000, 1024, rng, keep)
    assert len(index) == len(set(index.tolist())) == 1024
    assert {3, 500, 9999} <= set(index.tolist())
    many = np.ones(10_000, dtype=bool)
    assert len(set(resample_indices(10_000, 1024, rng, many).tolist())) == 1024


def test_extra_roots_read_two_datasets_with_colliding_scene_ids(
    dataset: Path, tmp_path: Path
) -> None:
    # a second dataset numbers its scenes from s00000000 too (e.g. random_urdfs + YCB scenes)
    other = tmp_path / "other"
    write_synthetic_dataset(
        other, scenes={"train": 4, "val": 2, "test": 2}, views_per_scene=2, scenes_per_shard=2,
        num_points=256,
    )  # fmt: skip
    dm = _module(dataset, extra_roots=(other,), num_workers=0)
    assert dm.roots == (dataset, other)
    assert dm.num_samples("train") == 32 + 8 and dm.num_samples("val") == 8 + 4
    assert len(_keys(dm.dataloader("train"))) == 40
    assert len(_keys(dm.dataloader("test"))) == 4 + 4
    with pytest.raises(DataConfigError, match="list of directories"):
        SceneDataConfig(root=dataset, extra_roots=str(other))  # type: ignore[arg-type]


def test_labelled_first_subsampling_keeps_positives_then_other_labels() -> None:
    import numpy as np

    from graspnet2.data.transforms import resample_indices, supervision_tiers

    n = 5000
    labels, masks = np.zeros((n, 8), np.float32), np.zeros((n, 4), np.float32)
    masks[:2000, 2] = 1.0  # ground: category only (tier 0)
    positives = np.arange(2000, 2300)  # category positive, fully masked (tier 2)
    labels[positives, 6] = 1.0
    masks[positives] = 1.0
    negatives = np.arange(2300, 3300)  # grasp-labelled negatives (tier 1)
    masks[negatives] = [1.0, 0.0, 1.0, 1.0]
    tiers = supervision_tiers(labels, masks)
    assert set(tiers[positives]) == {2} and set(tiers[negatives]) == {1}
    assert set(tiers[:2000]) == {0} and set(tiers[3300:]) == {0}
    rng = np.random.default_rng(0)
    # room for every positive and some negatives: all positives, 700 of the 1000 negatives
    index = resample_indices(n, 1000, rng, tiers)
    assert set(positives) <= set(index.tolist())
    assert np.sum(tiers[index] == 1) == 700 and np.sum(tiers[index] == 0) == 0
    # room for everything labelled: the rest is filled from tier 0
    index = resample_indices(n, 2000, rng, tiers)
    assert np.sum(tiers[index] == 2) == 300 and np.sum(tiers[index] == 1) == 1000
    # fewer slots than positives: a random subset of them only
    index = resample_indices(n, 100, rng, tiers)
    assert set(tiers[index]) == {2} and len(set(index.tolist())) == 100


def test_keep_labelled_applies_to_training_only() -> None:
    import numpy as np

    from graspnet2.data.synthetic import random_scene_sample
    from graspnet2.data.transforms import (
        PreprocessConfig,
        preprocess,
        stable_resample_indices,
        supervision_tiers,
    )

    sample = random_scene_sample(np.random.default_rng(0), num_points=4000)
    cfg = PreprocessConfig(num_points=512)
    assert cfg.keep_labelled  # the training default
    pos = int(np.sum(supervision_tiers(sample.labels, sample.masks) == 2))
    assert 0 < pos < 512
    train = preprocess(sample, cfg, np.random.default_rng(1), train=True)
    assert int(np.sum(supervision_tiers(train.labels, train.masks) == 2)) == pos
    # validation / test: uniform, as the paper resamples, and the predictor's subset by position
    val = preprocess(sample, cfg, np.random.default_rng(1), train=False)
    uniform = stable_resample_indices(sample.points_world, 512, np.random.default_rng(1))
    assert np.array_equal(val.index, uniform)
    assert int(np.sum(supervision_tiers(val.labels, val.masks) == 2)) < pos


# ======================================================================= neighbourhoods
def _tiny_plan():
    from graspnet2.nn import GraspNetConfig
    from graspnet2.nn.neighbourhoods import NeighbourhoodPlan

    return NeighbourhoodPlan(
        GraspNetConfig.from_yaml(REPO / "conf" / "model" / "tiny.yaml").backbone
    )


@pytest.mark.parametrize("num_workers", [0, 2])
def test_batches_carry_the_networks_neighbourhoods(dataset: Path, num_workers: int) -> None:
    plan = _tiny_plan()
    dm = SceneDataModule(
        SceneDataConfig(
            root=dataset, batch_size=3, num_workers=num_workers,
            preprocess=PreprocessConfig(num_points=NUM_POINTS), seed=11,
        ),
        neighbourhoods=plan,
    )  # fmt: skip
    batches = list(dm.val_dataloader())
    assert batches
    for batch in batches:
        want = plan.batch(batch.points)
        for got, ref in zip(
            (*batch.neighbourhoods.groups, *batch.neighbourhoods.neighbours),
            (*want.groups, *want.neighbours),
            strict=True,
        ):
            torch.testing.assert_close(got, ref, rtol=0, atol=0)
        moved = batch.to("cpu")
        assert moved.neighbourhoods.batch_size == batch.batch_size
    without = next(iter(_module(dataset, num_workers=0).val_dataloader()))
    assert without.neighbourhoods is None


def test_neighbourhoods_must_be_a_provider(dataset: Path) -> None:
    with pytest.raises(DataConfigError, match="sample\\(points\\) and collate"):
        SceneDataModule(SceneDataConfig(root=dataset), neighbourhoods={"sa": []})


def test_stream_without_webdataset_reads_every_sample_once(dataset: Path, monkeypatch) -> None:
    from graspnet2.data import datamodule

    with_wds = sorted(_keys(_module(dataset, num_workers=0).train_dataloader()))
    monkeypatch.setattr(datamodule, "wds", None)
    plain = _keys(_module(dataset, num_workers=0).train_dataloader())
    assert sorted(plain) == with_wds and len(set(plain)) == len(plain)
    assert plain == _keys(_module(dataset, num_workers=0).train_dataloader())  # seeded


def test_a_dataset_rendered_with_another_crop_than_window_m_is_refused(tmp_path) -> None:
    from graspnet2.data.datamodule import check_training_window

    done = tmp_path / "_done"
    done.mkdir()
    (done / "settings.json").write_text('{"generator": {"observe": {"tote_size_m": 0.3}}}')
    with pytest.raises(DataConfigError, match="window_m=0.3"):
        check_training_window(tmp_path, 0.2)
    check_training_window(tmp_path, 0.3)  # the same: accepted
    check_training_window(tmp_path / "elsewhere", 0.2)  # no settings: not checked
