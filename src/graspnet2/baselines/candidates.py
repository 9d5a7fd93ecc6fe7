"""The baselines' training data: candidates sampled on a scene dataset's views, labelled by the
analytic grasp check, cached per split and served by a LightningDataModule (see
:mod:`.training`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import time
from collections.abc import Iterator
from dataclasses import field
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import lightning as L
import numpy as np
import torch
from torch import Tensor
from torch.utils.data import DataLoader, Dataset, WeightedRandomSampler
from tqdm import tqdm

from graspnet2.atomic import atomic_open
from graspnet2.baselines import BASELINE_KINDS
from graspnet2.baselines.antipodal import AntipodalConfig, sample_antipodal, topdown_grasps
from graspnet2.baselines.features import (
    DepthCropConfig,
    PointCloudFeatureConfig,
    TopDownImage,
    gqcnn_features,
    pointnetgpd_features,
    render_topdown,
)
from graspnet2.baselines.gpg import GPGConfig, sample_gpg
from graspnet2.baselines.sampling import Candidates, grasp_axis_angle_xy
from graspnet2.data.manifest import load_manifest
from graspnet2.data.schema import PointSource, SceneSample
from graspnet2.data.shards import iter_shard
from graspnet2.geometry.approach import CloudIndex
from graspnet2.geometry.grasp import GraspBatch
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.lit.errors import LitConfigError
from graspnet2.plain import to_plain
from graspnet2.validation import checked, frozen_config, spec

if TYPE_CHECKING:  # the annotations only: the judge and the proposer are built by the caller
    from graspnet2.eval.grasp_planner import NetworkPlanner
    from graspnet2.eval.judges.analytic import GraspChecker

log = logging.getLogger(__name__)


KINDS = BASELINE_KINDS


#: network inputs of each kind, in ``forward`` order (keys of a candidate batch).
INPUT_KEYS: dict[str, tuple[str, ...]] = {
    "pointnetgpd": ("points",),
    "gqcnn": ("image", "gripper_depth"),
}


CACHE_FORMAT = 1


# ---------------------------------------------------------------------------- config
@frozen_config(LitConfigError, prefix="max_views.")
class SplitViews:
    """Views used per split, spread evenly over the split's views (0: skip the split)."""

    train: int = checked(300, ge=0)
    val: int = checked(60, ge=0)
    test: int = checked(60, ge=0)


@frozen_config(LitConfigError, coerce=True)
class CandidateDataConfig:
    """Labelled candidates of one baseline (conf/data/candidates.yaml).

    Attributes:
        root: a scene dataset directory (shards + ``_done/settings.json`` for labelling).
        extra_roots: more dataset directories (each labelled with its own settings).
        kind: ``"pointnetgpd"`` or ``"gqcnn"``.
        cache_dir: where the per-split ``.npz`` caches go.
        max_views: views used per split (a mapping ``{train: 300, val: 60, test: 60}``; a
            split left out keeps its default).
        candidates_per_view: sampled candidates per view (the sampler's num_samples).
        include_label_grasps: add each view's label grasps (re-checked) as candidates.
        proposals: a train.py network checkpoint: a view's candidates are then the network's
            first ``proposals_top_k`` grasps (its shipped predictor settings) instead of the
            sampler's, so that a classifier learns to judge what the network proposes
            (``grasp_planner=cascade``; PointNetGPD only). None: the sampler's.
        proposals_top_k: the network's grasps kept per view.
        gpg: the PointNetGPD sampler.
        antipodal: the GQ-CNN sampler.
        point_features: PointNetGPD's input.
        depth_features: GQ-CNN's input.
        batch_size: candidates per batch.
        num_workers: DataLoader workers.
        balance: ``"sampler"`` (class-balanced batches), or ``"none"``.
        seed: seeds sampling, features and batch order.
        base_dir: where relative paths of the datasets' settings start (None: the working
            directory, then the dataset's ancestors).
    """

    root: Path
    extra_roots: tuple[Path, ...] = ()
    kind: str = checked("pointnetgpd", choices=KINDS)
    cache_dir: Path = Path("outputs/baselines/cache")
    max_views: SplitViews = field(default_factory=SplitViews, metadata=spec())
    candidates_per_view: int = checked(64, ge=1)
    include_label_grasps: bool = True
    proposals: Path | None = None
    proposals_top_k: int = checked(32, ge=1)
    gpg: GPGConfig = field(default_factory=GPGConfig, metadata=spec())
    antipodal: AntipodalConfig = field(default_factory=AntipodalConfig, metadata=spec())
    point_features: PointCloudFeatureConfig = field(
        default_factory=PointCloudFeatureConfig, metadata=spec()
    )
    depth_features: DepthCropConfig = field(default_factory=DepthCropConfig, metadata=spec())
    batch_size: int = checked(64, ge=1)
    num_workers: int = checked(0, ge=0)
    balance: str = checked("sampler", choices=("sampler", "none"))
    seed: int = checked(0, ge=0)
    base_dir: Path | None = None

    def __post_init__(self) -> None:
        if self.proposals is not None and self.kind != "pointnetgpd":
            raise LitConfigError(
                f"proposals: only the pointnetgpd kind reads network proposals, not {self.kind!r}"
            )

    @property
    def roots(self) -> tuple[Path, ...]:
        """The dataset roots read for candidates: ``root`` first, then ``extra_roots``."""
        return (self.root, *self.extra_roots)

    @property
    def sampler(self) -> GPGConfig | AntipodalConfig:
        """The kind's sampler with ``candidates_per_view`` samples."""
        base = self.gpg if self.kind == "pointnetgpd" else self.antipodal
        return dataclasses.replace(base, num_samples=self.candidates_per_view)

    @property
    def features(self) -> PointCloudFeatureConfig | DepthCropConfig:
        """The input features of the kind: point clouds for PointNetGPD, depth crops for GQ-CNN."""
        return self.point_features if self.kind == "pointnetgpd" else self.depth_features

    def spec(self) -> dict[str, Any]:
        """Plain settings a planner needs (sampler with its default count, features)."""
        base = self.gpg if self.kind == "pointnetgpd" else self.antipodal
        return {"sampler": to_plain(base), "features": to_plain(self.features)}

    def cache_key(self, split: str) -> str:
        """A hash of everything that changes the candidates of ``split``."""
        data = {
            "format": CACHE_FORMAT,
            "split": split,
            "roots": [str(r.resolve()) for r in self.roots],
            "kind": self.kind,
            "views": getattr(self.max_views, split),
            "per_view": self.candidates_per_view,
            "labels": self.include_label_grasps,
            "sampler": to_plain(self.sampler),
            "features": to_plain(self.features),
            "seed": self.seed,
        }
        if self.proposals is not None:  # sampled candidates' keys do not hold the entry
            data["proposals"] = [_file_digest(self.proposals), self.proposals_top_k]
        return hashlib.sha1(json.dumps(data, sort_keys=True).encode()).hexdigest()[:12]

    def cache_path(self, split: str) -> Path:
        """The cache file of ``split``, named by kind, split and :meth:`cache_key`."""
        return self.cache_dir / f"{self.kind}-{split}-{self.cache_key(split)}.npz"


def _file_digest(path: Path) -> str:
    """A hash of a checkpoint's bytes: other weights under the same name make other candidates."""
    if not Path(path).is_file():
        raise LitConfigError(f"proposals: no network checkpoint at {path}")
    digest = hashlib.sha1()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()[:12]


# ------------------------------------------------------------------------- candidates
def observed_cloud(sample: SceneSample) -> np.ndarray:
    """(N, 3) float64 the camera's points (ground and objects), without the added grasp points."""
    keep = sample.point_source <= PointSource.OBSERVED
    return sample.points_world[keep].astype(np.float64)


def _views(root: Path, split: str, limit: int) -> Iterator[SceneSample]:
    """At most ``limit`` views of ``split``, spread evenly over the split."""
    if limit <= 0:
        return
    manifest = load_manifest(root)
    shards = manifest.shards.get(split, ())
    total = sum(s.num_samples for s in shards)
    stride = max(1, total // limit)
    i = taken = 0
    for shard in shards:
        for sample in iter_shard(shard.path):
            if i % stride == 0 and taken < limit:
                taken += 1
                yield sample
            i += 1
        if taken >= limit:
            return


def _label_candidates(
    sample: SceneSample,
    config: CandidateDataConfig,
    index: CloudIndex,
    image: TopDownImage | None,
    gripper: GripperSpec,
) -> Candidates:
    """The view's label grasps as candidates of the kind (see the module docstring)."""
    g = sample.grasps
    if len(g["points"]) == 0:
        return Candidates.empty()
    p, n, r = (g[k].astype(np.float64) for k in ("points", "approach", "opening"))
    batch = GraspBatch.create(p, n, r, g["depth"].astype(np.float64))
    if config.kind == "pointnetgpd":
        return Candidates(batch, g["width"].astype(np.float64))
    cand, valid = topdown_grasps(
        p[:, :2],
        grasp_axis_angle_xy(batch.opening),
        batch.depth,
        cast(TopDownImage, image),  # rendered for every gqcnn view (view_candidates)
        index,
        gripper,
        cast(AntipodalConfig, config.sampler),
    )
    return cand[valid]


def _proposals(
    sample: SceneSample, proposer: NetworkPlanner, top_k: int
) -> tuple[Candidates, np.ndarray]:
    """The network's first ``top_k`` grasps on the view (as RAHP's planner input gives it) and
    the key it ordered them by (its score where the set has none).
    """
    from graspnet2.eval.rahp.loop import planner_input
    from graspnet2.eval.rahp.matching import RahpConfig

    g = proposer(planner_input(sample, RahpConfig())).first(top_k)
    if len(g) == 0:
        return Candidates.empty(), np.zeros(0)
    return Candidates(g.grasp_batch(), g.width), g.ordering_key()


def view_candidates(
    sample: SceneSample,
    config: CandidateDataConfig,
    gripper: GripperSpec,
    checker: GraspChecker,
    rng: np.random.Generator,
    proposer: NetworkPlanner | None = None,
) -> dict[str, np.ndarray]:
    """Sampled (or, with ``proposer``, the network's) and label candidates of one view, with
    their features and check results (proposals also with ``rank_key``, the network's key,
    -1 for label grasps: what the cascade multiplies).
    """
    pts = observed_cloud(sample)
    index = CloudIndex(pts)
    image = None
    key = None
    if proposer is not None:
        cands, key = _proposals(sample, proposer, config.proposals_top_k)
    elif config.kind == "pointnetgpd":
        T_cam = np.asarray(sample.meta["T_world_cam"], dtype=np.float64)
        cands = sample_gpg(pts, gripper, cast(GPGConfig, config.sampler), rng, T_cam, index)
    else:
        image = render_topdown(pts, config.depth_features.topdown)
        sampler = cast(AntipodalConfig, config.sampler)
        cands, _ = sample_antipodal(pts, gripper, sampler, rng, image, index)
    source = np.zeros(len(cands), np.int8)
    if config.include_label_grasps:
        extra = _label_candidates(sample, config, index, image, gripper)
        cands = Candidates.concatenate([cands, extra])
        source = np.concatenate([source, np.ones(len(extra), np.int8)])
    if len(cands) == 0:
        return {}
    check = checker.check(cands.grasps)
    out: dict[str, np.ndarray] = {
        "label": check.positive.astype(np.float32),
        "q_c": check.q_c.astype(np.float32),
        "outcome": check.outcome.astype(np.int8),
        "source": source,
    }
    if key is not None:
        out["rank_key"] = np.concatenate([key, np.full(len(cands) - len(key), -1.0)]).astype(
            np.float32
        )
    if config.kind == "pointnetgpd":
        f = pointnetgpd_features(index, cands.poses(), gripper, config.point_features, rng)
        out["points"] = f.points.astype(np.float16)
    else:
        f2 = gqcnn_features(cast(TopDownImage, image), cands.grasps, config.depth_features)
        out["image"] = f2.image.astype(np.float16)
        out["gripper_depth"] = f2.gripper_depth
    return out


def build_candidates(config: CandidateDataConfig, split: str) -> dict[str, np.ndarray]:
    """Sample, featurise and label the candidates of ``split`` (uncached: see
    :func:`load_candidates`).
    """
    from graspnet2.eval.judges.scenes import labelling_from_dataset

    parts: list[dict[str, np.ndarray]] = []
    t0 = time.perf_counter()
    views = 0
    gripper = None
    proposer = None
    if config.proposals is not None:
        from graspnet2.eval.grasp_planner import NetworkPlanner

        proposer = NetworkPlanner.from_checkpoint(str(config.proposals))
    for r, root in enumerate(config.roots):
        setup = labelling_from_dataset(root, config.base_dir)
        if gripper is None:
            gripper = setup.gripper
        elif setup.gripper != gripper:
            raise LitConfigError(f"{root} was labelled for another gripper than {config.root}")
        builder = setup.builder()
        split_id = ("train", "val", "test").index(split)
        limit = getattr(config.max_views, split)
        bar = tqdm(_views(root, split, limit), total=limit, desc=f"{split} candidates", unit="view")
        for sample in bar:
            rng = np.random.default_rng([config.seed, r, split_id, views])
            checker = builder.checker(sample)
            part = view_candidates(sample, config, setup.gripper, checker, rng, proposer)
            if part:
                part["view"] = np.full(len(part["label"]), views, np.int32)
                parts.append(part)
            views += 1
    if not parts:
        raise LitConfigError(
            f"no candidates in split {split!r} of {[str(r) for r in config.roots]}"
        )
    arrays = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    assert gripper is not None  # set by the first root (parts is not empty)
    arrays["gripper"] = np.array(json.dumps(gripper.to_dict()))
    # what a classifier must read to be judged on these candidates (scripts/cascade_offline.py)
    arrays["features"] = np.array(json.dumps(to_plain(config.features)))
    log.info(
        "%s %s: %d candidates from %d views, %.1f %% positive, %.0f s",
        config.kind,
        split,
        len(arrays["label"]),
        views,
        100 * arrays["label"].mean(),
        time.perf_counter() - t0,
    )
    return arrays


def load_candidates(config: CandidateDataConfig, split: str) -> dict[str, np.ndarray]:
    """The candidates of ``split`` from the cache, built and cached (atomically) when absent."""
    path = config.cache_path(split)
    if path.is_file():
        with np.load(path, allow_pickle=False) as data:
            return dict(data)
    arrays = build_candidates(config, split)
    with atomic_open(path, "wb") as handle:
        np.savez(handle, **arrays)
    log.info("cached %s", path)
    return arrays


class CandidateDataset(Dataset):
    """Candidates as dicts of tensors: the kind's input keys and ``label`` (float 0/1)."""

    def __init__(self, arrays: dict[str, np.ndarray], kind: str) -> None:
        self.kind = kind
        self.keys = INPUT_KEYS[kind]
        self.inputs = {
            k: torch.from_numpy(np.asarray(arrays[k], dtype=np.float32)) for k in self.keys
        }
        self.label = torch.from_numpy(np.asarray(arrays["label"], dtype=np.float32))

    def __len__(self) -> int:
        return int(self.label.shape[0])

    def __getitem__(self, i: int) -> dict[str, Tensor]:
        return {**{k: v[i] for k, v in self.inputs.items()}, "label": self.label[i]}

    def __getitems__(self, idx: list[int]) -> dict[str, Tensor]:
        # a whole batch at once: the default collate's per-item stacking is the slow part
        t = torch.as_tensor(idx)
        return {**{k: v[t] for k, v in self.inputs.items()}, "label": self.label[t]}


def _identity(batch: Any) -> Any:
    return batch


class CandidateDataModule(L.LightningDataModule):
    """Train / val / test candidates of one baseline (see the module docstring)."""

    def __init__(self, config: CandidateDataConfig) -> None:
        super().__init__()
        if not isinstance(config, CandidateDataConfig):
            raise TypeError(f"config must be a CandidateDataConfig, got {type(config).__name__}")
        self.config = config
        self.data: dict[str, CandidateDataset] = {}
        self.gripper: dict[str, Any] | None = None

    def prepare_data(self) -> None:
        """Build and cache the candidates of each split with views (once, before workers read)."""
        for split, views in dataclasses.asdict(self.config.max_views).items():
            if split not in self.data and views > 0 and self._has_split(split):
                load_candidates(self.config, split)

    def _has_split(self, split: str) -> bool:
        return any(load_manifest(r).num_samples(split) > 0 for r in self.config.roots)

    def setup(self, stage: str | None = None) -> None:
        """Load the cached candidates of each split with views not yet loaded, and the gripper."""
        for split, views in dataclasses.asdict(self.config.max_views).items():
            if split in self.data or views <= 0 or not self._has_split(split):
                continue
            arrays = load_candidates(self.config, split)
            self.gripper = json.loads(str(arrays["gripper"]))
            self.data[split] = CandidateDataset(arrays, self.config.kind)

    def spec(self) -> dict[str, Any]:
        """What a planner needs besides the network (stored in checkpoints)."""
        return {**self.config.spec(), "gripper": self.gripper}

    def _loader(self, split: str, train: bool) -> DataLoader:
        if split not in self.data:
            self.setup()
        if split not in self.data:
            raise LitConfigError(f"no {split} candidates (max_views.{split} = 0 or no such split)")
        ds = self.data[split]
        cfg = self.config
        generator = torch.Generator().manual_seed(cfg.seed)
        sampler = None
        if train and cfg.balance == "sampler":
            y = ds.label
            pos = float(y.sum())
            if 0 < pos < len(y):
                w = torch.where(y > 0.5, 0.5 / pos, 0.5 / (len(y) - pos)).double()
                sampler = WeightedRandomSampler(
                    w.tolist(), len(y), replacement=True, generator=generator
                )
        return DataLoader(
            ds,
            batch_size=cfg.batch_size,
            shuffle=train and sampler is None,
            sampler=sampler,
            num_workers=cfg.num_workers,
            collate_fn=_identity,
            generator=generator if sampler is None and train else None,
            drop_last=train and len(ds) > cfg.batch_size,
        )

    def train_dataloader(self) -> DataLoader:
        """Shuffled train batches, class-balanced by a weighted sampler when ``balance`` says so."""
        return self._loader("train", True)

    def val_dataloader(self) -> DataLoader:
        """Validation batches in their cached order."""
        return self._loader("val", False)

    def test_dataloader(self) -> DataLoader:
        """Test batches in their cached order."""
        return self._loader("test", False)
