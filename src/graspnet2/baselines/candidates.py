"""The baselines' training data: candidates sampled on a scene dataset's views, labelled by the
analytic grasp check, cached per split and root, and served by :mod:`.candidate_data` (see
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

import numpy as np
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

    def cache_key(self, split: str, root_index: int = 0) -> str:
        """A hash of everything that changes the candidates of ``split`` on one root.

        Each root is cached on its own, so that adding a root (``extra_roots``) reuses the
        caches of the others. The root's place enters the key past the first root only: it
        seeds the view's random stream, and the first root's key is the one the single-root
        caches had.
        """
        if not 0 <= root_index < len(self.roots):
            raise LitConfigError(f"root_index {root_index}: there are {len(self.roots)} roots")
        data = {
            "format": CACHE_FORMAT,
            "split": split,
            "roots": [str(self.roots[root_index].resolve())],
            "kind": self.kind,
            "views": getattr(self.max_views, split),
            "per_view": self.candidates_per_view,
            "labels": self.include_label_grasps,
            "sampler": to_plain(self.sampler),
            "features": to_plain(self.features),
            "seed": self.seed,
        }
        if root_index > 0:
            data["root_index"] = root_index
        if self.proposals is not None:  # sampled candidates' keys do not hold the entry
            data["proposals"] = [_file_digest(self.proposals), self.proposals_top_k]
        return hashlib.sha1(json.dumps(data, sort_keys=True).encode()).hexdigest()[:12]

    def cache_path(self, split: str, root_index: int = 0) -> Path:
        """The cache file of ``split`` on one root, named by kind, split and :meth:`cache_key`."""
        return self.cache_dir / f"{self.kind}-{split}-{self.cache_key(split, root_index)}.npz"

    def cache_paths(self, split: str) -> list[Path]:
        """The cache files of ``split``, one per root in :attr:`roots` order."""
        return [self.cache_path(split, i) for i in range(len(self.roots))]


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


def build_candidates(
    config: CandidateDataConfig, split: str, root_index: int = 0
) -> dict[str, np.ndarray]:
    """Sample, featurise and label the candidates of ``split`` on one root (uncached: see
    :func:`load_candidates`).
    """
    from graspnet2.eval.judges.scenes import labelling_from_dataset

    root = config.roots[root_index]
    parts: list[dict[str, np.ndarray]] = []
    t0 = time.perf_counter()
    proposer = None
    if config.proposals is not None:
        from graspnet2.eval.grasp_planner import NetworkPlanner

        proposer = NetworkPlanner.from_checkpoint(str(config.proposals))
    setup = labelling_from_dataset(root, config.base_dir)
    builder = setup.builder()
    split_id = ("train", "val", "test").index(split)
    limit = getattr(config.max_views, split)
    total = min(limit, load_manifest(root).num_samples(split))
    bar = tqdm(_views(root, split, limit), total=total, desc=f"{split} candidates", unit="view")
    views = 0
    for views, sample in enumerate(bar, start=1):
        rng = np.random.default_rng([config.seed, root_index, split_id, views - 1])
        part = view_candidates(
            sample, config, setup.gripper, builder.checker(sample), rng, proposer
        )
        if part:
            part["view"] = np.full(len(part["label"]), views - 1, np.int32)
            parts.append(part)
    if not parts:
        raise LitConfigError(f"no candidates in split {split!r} of {root}")
    arrays = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    arrays["gripper"] = np.array(json.dumps(setup.gripper.to_dict()))
    # what a classifier must read to be judged on these candidates (scripts/cascade_offline.py)
    arrays["features"] = np.array(json.dumps(to_plain(config.features)))
    arrays["num_views"] = np.array(views, np.int64)
    log.info(
        "%s %s of %s: %d candidates from %d views, %.1f %% positive, %.0f s",
        config.kind,
        split,
        root,
        len(arrays["label"]),
        views,
        100 * arrays["label"].mean(),
        time.perf_counter() - t0,
    )
    return arrays


def load_root_candidates(
    config: CandidateDataConfig, split: str, root_index: int = 0
) -> dict[str, np.ndarray]:
    """The candidates of ``split`` on one root from its cache, built and cached (atomically)
    when absent.
    """
    path = config.cache_path(split, root_index)
    if path.is_file():
        with np.load(path, allow_pickle=False) as data:
            return dict(data)
    arrays = build_candidates(config, split, root_index)
    with atomic_open(path, "wb") as handle:
        np.savez(handle, **arrays)
    log.info("cached %s", path)
    return arrays


def concatenate_candidates(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Candidates of several roots as one set: per-candidate arrays concatenated, view ids
    numbered on across roots, and the one gripper and feature settings they must share.
    """
    if len(parts) == 1:
        return parts[0]
    for name in ("gripper", "features"):
        values = {str(p[name]) for p in parts if name in p}
        if len(values) > 1:
            raise LitConfigError(f"the roots' candidates have different {name}: {sorted(values)}")
    keys = [sorted(k for k in p if k != "num_views") for p in parts]
    if any(k != keys[0] for k in keys):
        raise LitConfigError(f"the roots' candidates hold different arrays: {keys}")
    out: dict[str, np.ndarray] = {}
    offset = 0
    views = []
    for p in parts:
        count = int(p["num_views"]) if "num_views" in p else int(p["view"].max(initial=-1)) + 1
        views.append(p["view"] + offset)
        offset += count
    per_candidate = [k for k, v in parts[0].items() if v.ndim > 0 and k != "view"]
    for k in per_candidate:
        out[k] = np.concatenate([p[k] for p in parts])
    out["view"] = np.concatenate(views).astype(np.int32)
    out["num_views"] = np.array(offset, np.int64)
    for k in ("gripper", "features"):
        if k in parts[0]:
            out[k] = parts[0][k]
    return out


def roots_with_split(config: CandidateDataConfig, split: str) -> list[int]:
    """The indices (in :attr:`CandidateDataConfig.roots`) of the roots with views in ``split``."""
    return [i for i, r in enumerate(config.roots) if load_manifest(r).num_samples(split) > 0]


def load_candidates(config: CandidateDataConfig, split: str) -> dict[str, np.ndarray]:
    """The candidates of ``split`` on every root that has the split (see
    :func:`load_root_candidates`).
    """
    roots = roots_with_split(config, split)
    if not roots:
        raise LitConfigError(f"no {split} views in {[str(r) for r in config.roots]}")
    return concatenate_candidates([load_root_candidates(config, split, i) for i in roots])
