"""Data generation pipeline, ``stage=scenes``: scene samples of paper Algorithm 1 into shards.

Scenes are grouped into shards of ``scenes_per_shard``; shard k holds scenes
[k S, (k + 1) S) and writes ``{split}-{k:06d}.tar`` for each split its scenes fall in, then a
``_done/shard-{k:06d}.json`` marker. A shard with a marker is skipped on a re-run (resume);
tar files are written atomically, so an interrupted shard is simply generated again. Shards
run in a local process pool; ``shard.index/shard.count`` split them across Hydra multirun
jobs (joblib locally, submitit on SLURM).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

from omegaconf import DictConfig

from graspnet2.atomic import atomic_write_json
from graspnet2.data.manifest import build_manifest, write_manifest
from graspnet2.data.schema import SPLITS
from graspnet2.data.shard_names import list_shards, parse_shard_name, shard_path
from graspnet2.data.shards import write_shard
from graspnet2.geometry.camera import CameraIntrinsics
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.labelling.label_transfer import LabelTransferConfig
from graspnet2.labelling.scene_grasps import SceneGraspConfig
from graspnet2.objects import ObjectSetConfig
from graspnet2.pipelines.config import (
    ConfigError,
    check_resume_settings,
    to_container,
    to_dataclass,
)
from graspnet2.pipelines.datagen_report import (
    _store_summary,
    _write_rrd,
    dataset_summary,
    format_summary,
)
from graspnet2.pipelines.object_sets import object_settings
from graspnet2.scenes import CameraPoseConfig, SceneGenerator, SceneGeneratorConfig
from graspnet2.sim import DropConfig, ObserveConfig
from graspnet2.workers import run_jobs, worker_count

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ShardJob:
    """One shard of scenes for a worker process (picklable)."""

    index: int
    scenes: tuple[int, ...]
    objects: ObjectSetConfig
    objects_dir: str
    dataset_dir: str
    gripper: GripperSpec
    generator: SceneGeneratorConfig
    seed: int


_GENERATORS: dict[tuple, SceneGenerator] = {}


def _generator(job: ShardJob) -> SceneGenerator:
    key = (repr(job.objects), job.objects_dir)
    if key not in _GENERATORS:  # reuse loaded objects across the shards of one worker
        object_set = job.objects.object_set()
        _GENERATORS[key] = SceneGenerator(object_set, job.objects_dir, job.gripper, job.generator)
    gen = _GENERATORS[key]
    gen.config = job.generator
    return gen


def marker_path(dataset_dir: str | Path, index: int) -> Path:
    """The marker a finished shard ``index`` leaves in ``_done/`` (its stats; resumes skip it)."""
    return Path(dataset_dir) / "_done" / f"shard-{index:06d}.json"


def shard_is_done(dataset_dir: str | Path, index: int, scenes: tuple[int, ...]) -> bool:
    """Whether shard ``index`` is finished and holds exactly ``scenes``.

    A marker of fewer scenes is the partial last shard of a shorter run: the shard is made
    again with the new scenes (growing ``num_scenes``). A marker whose shard files are gone or
    rewritten, or that cannot be read, does not count either.

    Raises:
        ConfigError: the shard holds scenes beyond ``scenes`` (``num_scenes`` was lowered),
            which would stay in the dataset.
    """
    path = marker_path(dataset_dir, index)
    if not path.is_file():
        return False
    try:
        marker = json.loads(path.read_text())
        held = _held_scenes(marker)
        written = [(Path(w["path"]).name, int(w["bytes"])) for w in marker["written"]]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        log.warning("shard %d: unreadable marker %s (%s): generating it again", index, path, exc)
        return False
    if len(held) > len(scenes):
        raise ConfigError(
            f"{dataset_dir} holds {len(held)} scenes in shard {index} but num_scenes now gives "
            f"it {len(scenes)}: lowering num_scenes would leave the extra scenes in the dataset; "
            "use overwrite=true to regenerate it, or another dataset_dir"
        )
    if held != list(scenes):
        log.info("shard %d held scenes %s, now %s: generating it again", index, held, list(scenes))
        return False
    for name, size in written:
        file = Path(dataset_dir) / name
        if not file.is_file() or file.stat().st_size != size:
            log.warning("shard %d: %s is missing or changed: generating it again", index, file)
            return False
    return True


def _held_scenes(marker: dict[str, Any]) -> list[int]:
    if "scene_indices" in marker:
        return [int(i) for i in marker["scene_indices"]]
    # markers written before scene_indices: the scene ids are "s{index:08d}"
    return [int(str(scene["scene_id"]).lstrip("s")) for scene in marker["scenes"]]


def remove_shards(dataset_dir: str | Path, indices: list[int]) -> list[Path]:
    """Delete the tar files (every split) and markers of shards ``indices``; returns them."""
    removed = []
    for index in indices:
        for path in [
            *(shard_path(dataset_dir, s, index) for s in SPLITS),
            marker_path(dataset_dir, index),
        ]:
            if path.is_file():
                path.unlink()
                removed.append(path)
    return removed


def _existing_shard_indices(dataset_dir: Path) -> set[int]:
    found = {int(p.stem.split("-")[1]) for p in (dataset_dir / "_done").glob("shard-*.json")}
    for path in list_shards(dataset_dir):
        parsed = parse_shard_name(path.name)
        if parsed:
            found.add(parsed[1])
    return found


def run_shard(job: ShardJob) -> dict[str, Any]:
    """Generate, write and mark one shard; returns its statistics."""
    t0 = time.perf_counter()
    gen = _generator(job)
    by_split: dict[str, list] = {}
    scenes: list[dict[str, Any]] = []
    for i in job.scenes:
        result = gen.generate(i, job.seed)
        by_split.setdefault(result.split, []).extend(result.samples)
        scenes.append(
            {
                "scene_id": result.scene_id,
                "split": result.split,
                "samples": len(result.samples),
                "skipped": result.skipped,
                "timings_s": result.timings_s,
                "counts": result.counts,
                "views": result.views,
            }
        )
    t_write = time.perf_counter()
    written = []
    for split, samples in sorted(by_split.items()):
        if samples:
            info = write_shard(shard_path(job.dataset_dir, split, job.index), samples)
            written.append(
                {"path": str(info.path), "samples": info.num_samples, "bytes": info.bytes}
            )
    for split in SPLITS:  # a regenerated shard may hold no scene of a split it held before
        if split not in {w for w, samples in by_split.items() if samples}:
            shard_path(job.dataset_dir, split, job.index).unlink(missing_ok=True)
    stats = {
        "shard": job.index,
        "scene_indices": list(job.scenes),
        "scenes": scenes,
        "written": written,
        "write_s": time.perf_counter() - t_write,
        "wall_s": time.perf_counter() - t0,
    }
    atomic_write_json(marker_path(job.dataset_dir, job.index), stats, indent=1)
    return stats


def generator_config(cfg: DictConfig) -> SceneGeneratorConfig:
    """The typed scene-generator config from the ``scene`` and ``camera`` groups."""
    scene, camera = cfg.scene, cfg.camera
    return SceneGeneratorConfig(
        drop=to_dataclass(DropConfig, scene.drop, "scene.drop"),
        grasps=to_dataclass(SceneGraspConfig, scene.grasps, "scene.grasps"),
        observe=_observe_config(camera.observe),
        intrinsics=to_dataclass(CameraIntrinsics, camera.intrinsics, "camera.intrinsics"),
        camera=to_dataclass(CameraPoseConfig, camera.pose, "camera.pose"),
        cameras_per_scene=int(camera.cameras_per_scene),
        label_radius_m=float(scene.label_radius_m),
        split_fractions=_three_fractions(scene.split_fractions),
        transfer=to_dataclass(LabelTransferConfig, scene.transfer, "scene.transfer"),
    )


def _observe_config(node: DictConfig) -> ObserveConfig:
    return to_dataclass(ObserveConfig, node, "camera.observe")


#: The content of a generated sample beyond its settings (1: before the rotation sets; 2: with
#: ``rotation_mask`` and ``meta["num_rotations"]``). Part of the resume fingerprint.
SAMPLE_FORMAT = 2


def unverifiable_dataset(dataset_dir: str | Path) -> str | None:
    """Why ``dataset_dir`` holds generated shards whose settings cannot be checked (its
    ``_done/settings.json`` is gone or damaged), or None. Resuming into it, or evaluating a
    fresh dataset in its place, would silently mix or swap data.
    """
    dataset_dir = Path(dataset_dir)
    settings = dataset_dir / "_done" / "settings.json"
    if settings.is_file():
        try:
            json.loads(settings.read_text())
        except (OSError, ValueError) as exc:
            return (
                f"{settings} is damaged ({exc}), so the settings the dataset was made with "
                "cannot be checked: put it back from a backup or from a dataset made by the "
                "same command, or regenerate with overwrite=true"
            )
        return None
    shards = sorted(dataset_dir.glob("*.tar")) + sorted((dataset_dir / "_done").glob("shard-*"))
    manifest = dataset_dir / "dataset.json"
    if not shards and not manifest.is_file():
        return None
    what = f"{len(shards)} shard file(s)" + (" and a manifest" if manifest.is_file() else "")
    return (
        f"{dataset_dir} holds {what} but no _done/settings.json, so the settings they were "
        "made with cannot be checked. To recover: put back _done/settings.json (from a backup, "
        "or from a dataset made by the same command: the file is the same for the same "
        "settings); or regenerate with overwrite=true; or use another run_name / dataset_dir. "
        "The manifest (dataset.json) and the shards still hold the samples themselves"
    )


def _check_fingerprint(dataset_dir: Path, fingerprint: dict[str, Any], overwrite: bool) -> None:
    """Refuse to resume into a dataset whose settings cannot be checked, or (as every resumable
    output: ``pipelines.config.check_resume_settings``) into one made with other settings.
    """
    problem = None if overwrite else unverifiable_dataset(dataset_dir)
    if problem is not None:
        raise ConfigError(problem)
    check_resume_settings(dataset_dir / "_done" / "settings.json", fingerprint, overwrite)


@dataclass(frozen=True)
class _ShardLayout:
    """Which scenes each shard holds, and which shards this job generates."""

    num_scenes: int
    per_shard: int
    shard_index: int
    num_shards: int
    mine: tuple[int, ...]

    def scenes_of(self, k: int) -> tuple[int, ...]:
        """The scene indices of shard ``k``: [k S, (k + 1) S), cut at ``num_scenes``."""
        return tuple(range(k * self.per_shard, min(self.num_scenes, (k + 1) * self.per_shard)))


def _shard_layout(cfg: DictConfig) -> _ShardLayout:
    """The shards of ``num_scenes`` scenes and this job's share of them (validated)."""
    num_scenes, per_shard = int(cfg.num_scenes), int(cfg.scenes_per_shard)
    if num_scenes < 1 or per_shard < 1:
        raise ConfigError("num_scenes and scenes_per_shard must be >= 1")
    shard_index, shard_count = int(cfg.shard.index), int(cfg.shard.count)
    if not 0 <= shard_index < shard_count:
        raise ConfigError(f"shard.index={shard_index} must be in [0, shard.count={shard_count})")
    all_shards = range((num_scenes + per_shard - 1) // per_shard)
    mine = tuple(list(all_shards)[shard_index::shard_count])
    return _ShardLayout(num_scenes, per_shard, shard_index, len(all_shards), mine)


def _fingerprint(cfg: DictConfig, gen_cfg: SceneGeneratorConfig) -> dict[str, Any]:
    """The settings a dataset is made with, which a resumed run must share."""
    # everything that decides which scene lands in which shard, and what it contains
    # (num_scenes may grow: a longer run extends the dataset)
    return {
        "seed": int(cfg.seed),
        "scenes_per_shard": int(cfg.scenes_per_shard),
        "objects": to_container(cfg.objects),
        "objects_dir": str(cfg.objects_dir),
        "gripper": to_container(cfg.gripper),
        "generator": dataclasses.asdict(gen_cfg),
        # what a sample holds beyond the settings: shards of another sample format must
        # not mix with these (version 2: the rotation sets, data/schema.py)
        "sample_format": SAMPLE_FORMAT,
    }


def _replace_or_refuse_old_shards(dataset_dir: Path, layout: _ShardLayout, overwrite: bool) -> None:
    """With ``overwrite``, remove the shards this job replaces; else refuse shards beyond
    ``num_scenes``.
    """
    beyond = sorted(k for k in _existing_shard_indices(dataset_dir) if k >= layout.num_shards)
    if overwrite:
        # what this run replaces goes first, so no old shard stays beside the new ones (each
        # job of a multirun removes its own shards; job 0 those beyond the new num_scenes)
        removed = remove_shards(
            dataset_dir, list(layout.mine) + (beyond if layout.shard_index == 0 else [])
        )
        if removed:
            log.info("overwrite: removed %d old shard files from %s", len(removed), dataset_dir)
    elif beyond:
        raise ConfigError(
            f"{dataset_dir} holds shards {beyond} beyond num_scenes={layout.num_scenes} "
            f"({layout.num_shards} shards of {layout.per_shard} scenes): lowering num_scenes "
            "would leave them in the dataset; use overwrite=true to regenerate it, or another "
            "dataset_dir"
        )


def _pending_shards(dataset_dir: Path, layout: _ShardLayout, overwrite: bool) -> list[int]:
    """This job's shards that are not finished (all of them with ``overwrite``)."""
    todo = [
        k
        for k in layout.mine
        if overwrite or not shard_is_done(dataset_dir, k, layout.scenes_of(k))
    ]
    if len(todo) < len(layout.mine):
        log.info(
            "resuming: %d of %d shards already done in %s",
            len(layout.mine) - len(todo),
            len(layout.mine),
            dataset_dir,
        )
    return todo


def _shard_jobs(
    todo: list[int],
    layout: _ShardLayout,
    cfg: DictConfig,
    objects: ObjectSetConfig,
    dataset_dir: Path,
    gripper: GripperSpec,
    gen_cfg: SceneGeneratorConfig,
) -> list[ShardJob]:
    """One worker job per pending shard; ``objects``: the object set's settings."""
    return [
        ShardJob(
            k,
            layout.scenes_of(k),
            objects,
            str(cfg.objects_dir),
            str(dataset_dir),
            gripper,
            gen_cfg,
            int(cfg.seed),
        )
        for k in todo
    ]


def _write_dataset_manifest(dataset_dir: Path) -> tuple[Path, dict[str, Any]]:
    """Write the manifest of every shard with the label statistics in it; log the statistics."""
    manifest = write_manifest(build_manifest(dataset_dir))
    stats = dataset_summary(dataset_dir)
    _store_summary(manifest, stats)
    log.info("dataset summary: %s", format_summary(stats))
    return manifest, stats


def _run_summary(
    results: list[dict[str, Any]], wall: float, stats: dict[str, Any]
) -> dict[str, float]:
    """The metrics of this run's shards, with the dataset's label statistics."""
    scenes = [s for r in results for s in r["scenes"]]
    samples = sum(s["samples"] for s in scenes)
    return {
        "shards_done": float(len(results)),
        "scenes": float(len(scenes)),
        "scenes_skipped": float(sum(s["skipped"] is not None for s in scenes)),
        "samples": float(samples),
        "wall_s": wall,
        "samples_per_min": 60.0 * samples / wall if wall > 0 else 0.0,
        "positives_per_view_median": stats["positives_per_view"]["median"],
        "fraction_views_without_positive": stats["fraction_views_without_positive"],
    }


def _three_fractions(values: Any) -> tuple[float, float, float]:
    """scene.split_fractions as the (train, val, test) triple SceneGeneratorConfig declares
    (its own check names a list of another length).
    """
    return cast(tuple[float, float, float], tuple(float(f) for f in values))


def run_scenes(cfg: DictConfig) -> dict[str, float]:
    """Generate ``num_scenes`` scenes (this job's shards), returning summary metrics."""
    gripper = to_dataclass(GripperSpec, cfg.gripper, "gripper")
    gen_cfg = generator_config(cfg)
    objects = object_settings(cfg.objects)
    layout = _shard_layout(cfg)
    dataset_dir = Path(cfg.dataset_dir)
    dataset_dir.mkdir(parents=True, exist_ok=True)
    _check_fingerprint(dataset_dir, _fingerprint(cfg, gen_cfg), bool(cfg.overwrite))
    _replace_or_refuse_old_shards(dataset_dir, layout, bool(cfg.overwrite))
    todo = _pending_shards(dataset_dir, layout, bool(cfg.overwrite))
    jobs = _shard_jobs(todo, layout, cfg, objects, dataset_dir, gripper, gen_cfg)
    workers = worker_count(int(cfg.num_workers), len(jobs))
    log.info(
        "generating %d shards (%d scenes) with %d worker(s) -> %s",
        len(jobs),
        sum(len(j.scenes) for j in jobs),
        workers,
        dataset_dir,
    )
    t0 = time.perf_counter()
    results = run_jobs(run_shard, jobs, workers, "scene shards", "shard")
    wall = time.perf_counter() - t0
    manifest, stats = _write_dataset_manifest(dataset_dir)
    summary = _run_summary(results, wall, stats)
    log.info(
        "%d samples from %d scenes (%d skipped) in %.1f s: %.1f samples/min with %d "
        "worker(s); manifest %s",
        summary["samples"],
        summary["scenes"],
        summary["scenes_skipped"],
        wall,
        summary["samples_per_min"],
        workers,
        manifest,
    )
    if int(cfg.rrd_samples) > 0 and summary["samples"]:
        _write_rrd(dataset_dir, gripper, int(cfg.rrd_samples))
    return summary
