"""Data generation pipeline: ``stage=objects`` plans a grasp database per object (paper IV.A).

Objects run in parallel over local cores with a process pool; across machines, split the
object list with ``shard.index/shard.count`` and a Hydra multirun launcher (joblib locally,
submitit on SLURM). Every database is written atomically and finished objects are skipped on
a re-run, so an interrupted run resumes where it stopped.
"""

from __future__ import annotations

import json
import logging
import time
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig

from graspnet2.atomic import atomic_write_json, ensure_writable_dir
from graspnet2.exceptions import GraspDatabaseError
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.labelling.config import LabellingConfig
from graspnet2.labelling.database import SUFFIX as DB_SUFFIX
from graspnet2.labelling.database import GraspDatabase, database_path
from graspnet2.labelling.single_object import plan_object
from graspnet2.objects import InvalidMeshError, ObjectSetConfig
from graspnet2.pipelines.config import (
    ConfigError,
    check_resume_settings,
    to_container,
    to_dataclass,
    validate_config,
)
from graspnet2.pipelines.locks import run_lock
from graspnet2.pipelines.object_sets import object_settings
from graspnet2.pipelines.renamed_keys import check_renamed_keys
from graspnet2.workers import run_jobs, worker_count

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ObjectJob:
    """Everything a worker process needs to plan one object (picklable)."""

    name: str
    objects: ObjectSetConfig
    gripper: GripperSpec
    labelling: LabellingConfig
    seed: int
    out_dir: str


def object_rng(seed: int, name: str) -> np.random.Generator:
    """The generator of one object: independent of worker count, shard split and order."""
    return np.random.default_rng([seed, zlib.crc32(name.encode())])


def plan_one(job: ObjectJob) -> dict[str, Any]:
    """Plan and save one object; never raises (the status says what happened)."""
    t0 = time.perf_counter()
    try:
        object_set = job.objects.object_set()
        obj = object_set.load(job.name)
        db = plan_object(obj, job.gripper, job.labelling, object_rng(job.seed, job.name))
        db.extra["mesh_vertices"] = np.asarray(obj.mesh.vertices, dtype=np.float32)
        db.extra["mesh_faces"] = np.asarray(obj.mesh.faces, dtype=np.int32)
        db.save(database_path(job.out_dir, job.name))
        wider = bool(np.min(obj.obb_extents_m) > job.gripper.max_opening_m)
        return {
            "name": job.name,
            "status": "ok",
            "seconds": time.perf_counter() - t0,
            "counts": db.meta["counts"],
            "timings_s": db.meta["timings_s"],
            "wider_than_opening": wider,
            "scale": float(obj.scale),
            "min_width_m": float(obj.min_width_m),
        }
    except InvalidMeshError as exc:
        return {"name": job.name, "status": "rejected", "reason": exc.reason}
    except Exception as exc:  # one bad object never stops a run
        log.exception("planning %s failed", job.name)
        return {"name": job.name, "status": "failed", "reason": f"{type(exc).__name__}: {exc}"}


def _is_finished(path: Path) -> bool:
    if not path.is_file():
        return False
    try:
        GraspDatabase.load(path)
    except GraspDatabaseError as exc:
        log.warning("re-planning %s: %s", path.name, exc)
        return False
    return True


#: Keys of an ``objects`` node that choose objects rather than change them.
OBJECT_SELECTION_KEYS = ("limit", "start", "ids")
#: The settings a grasp-database folder was made with (resume refuses other ones).
SETTINGS_NAME = "_settings.json"


def _planned_names(out_dir: Path) -> list[str]:
    return [p.name[: -len(DB_SUFFIX)] for p in out_dir.glob(f"*{DB_SUFFIX}")]


def run_objects(cfg: DictConfig) -> dict[str, float]:
    """Plan every object of ``cfg.objects`` (this shard), returning summary metrics."""
    gripper = to_dataclass(GripperSpec, cfg.gripper, "gripper")
    labelling = to_dataclass(LabellingConfig, cfg.labelling, "labelling")
    objects_cfg = dict(to_container(cfg.objects))
    objects = object_settings(objects_cfg)
    object_set = objects.object_set()
    shard_index, shard_count = int(cfg.shard.index), int(cfg.shard.count)
    if not 0 <= shard_index < shard_count:
        raise ConfigError(f"shard.index={shard_index} must be in [0, shard.count={shard_count})")
    all_names = object_set.names()
    if not all_names:
        raise ConfigError(
            f"the object set {object_set!r} holds no objects: nothing to plan (check "
            "objects.root, objects.limit and objects.start)"
        )
    names = all_names[shard_index::shard_count]
    out_dir = Path(cfg.objects_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    # what decides a database's content (not which objects are chosen: limit may grow)
    selection = {k: v for k, v in objects_cfg.items() if k not in OBJECT_SELECTION_KEYS}
    check_resume_settings(
        out_dir / SETTINGS_NAME,
        {
            "seed": int(cfg.seed),
            "objects": selection,
            "gripper": to_container(cfg.gripper),
            "labelling": to_container(cfg.labelling),
        },
        bool(cfg.overwrite),
    )
    if cfg.overwrite and shard_index == 0:  # the databases of objects no longer chosen go too
        stale = sorted(set(_planned_names(out_dir)) - set(all_names))
        for name in stale:
            database_path(out_dir, name).unlink(missing_ok=True)
        if stale:
            log.info(
                "overwrite: removed %d databases of other objects from %s", len(stale), out_dir
            )
    todo = [n for n in names if cfg.overwrite or not _is_finished(database_path(out_dir, n))]
    skipped = len(names) - len(todo)
    if skipped:
        log.info("resuming: %d of %d objects already planned in %s", skipped, len(names), out_dir)
    jobs = [ObjectJob(n, objects, gripper, labelling, int(cfg.seed), str(out_dir)) for n in todo]
    t0 = time.perf_counter()
    workers = worker_count(int(cfg.num_workers), len(jobs))
    log.info("planning %d objects with %d worker(s) -> %s", len(jobs), workers, out_dir)
    results = run_jobs(plan_one, jobs, workers, "objects", "obj")
    wall = time.perf_counter() - t0
    return _summarise(results, names, skipped, wall, out_dir, cfg)


def _with_previous_rows(
    results: list[dict[str, Any]], names: list[str], report_path: Path
) -> list[dict[str, Any]]:
    """This run's rows plus the previous report's rows of this shard's other objects."""
    try:
        previous = json.loads(report_path.read_text()).get("objects", [])
    except (OSError, ValueError):
        return results
    done = {r["name"] for r in results}
    wanted = set(names)
    kept = [r for r in previous if r.get("name") in wanted and r.get("name") not in done]
    return results + kept


def _summarise(
    results: list[dict[str, Any]],
    names: list[str],
    skipped: int,
    wall_s: float,
    out_dir: Path,
    cfg: DictConfig,
) -> dict[str, float]:
    """Write this shard's report and figures, log the summary and return its metrics."""
    shard = f"{int(cfg.shard.index)}of{int(cfg.shard.count)}"
    report_path = out_dir / f"_report_shard{shard}.json"
    now_ok = [r for r in results if r["status"] == "ok"]
    bad = [r for r in results if r["status"] != "ok"]
    for r in bad:
        log.warning("%s %s: %s", r["status"], r["name"], r["reason"])
    # a resumed run keeps the report rows of the objects planned before (else the report and
    # its summary would describe only this run's objects)
    results = _with_previous_rows(results, names, report_path)
    ok = [r for r in results if r["status"] == "ok"]  # this run's and earlier runs' objects
    summary = _summary_metrics(now_ok, bad, ok, len(names), skipped, wall_s)
    report = {"summary": summary, "objects": sorted(results, key=lambda r: r["name"])}
    atomic_write_json(report_path, report, indent=1)
    _log_summary(summary, bool(ok), float(cfg.gripper.max_opening_m), report_path)
    if int(cfg.rrd_objects) > 0 and ok:
        _save_object_figures(ok, int(cfg.rrd_objects), out_dir)
    return {k: float(v) for k, v in summary.items()}


def _summary_metrics(
    now_ok: list[dict[str, Any]],
    bad: list[dict[str, Any]],
    ok: list[dict[str, Any]],
    n_objects: int,
    skipped: int,
    wall_s: float,
) -> dict[str, float]:
    """The report's summary: this run's counts and timings, and the grasps of all ``ok`` rows."""
    seconds = [r["seconds"] for r in now_ok]
    return {
        "objects": n_objects,
        "planned": len(now_ok),
        "skipped_already_done": skipped,
        "rejected": sum(r["status"] == "rejected" for r in bad),
        "failed": sum(r["status"] == "failed" for r in bad),
        "wall_s": wall_s,
        "median_s_per_object": float(np.median(seconds)) if seconds else float("nan"),
        "major_grasps": int(sum(r["counts"]["major"] for r in ok)),
        # the share of objects the gripper can grasp at all, and how densely
        "fraction_with_major": (
            float(np.mean([r["counts"]["major"] > 0 for r in ok])) if ok else float("nan")
        ),
        "median_majors_per_object": (
            float(np.median([r["counts"]["major"] for r in ok])) if ok else float("nan")
        ),
        "negative_points": int(sum(r["counts"]["negative"] for r in ok)),
        "fraction_wider_than_opening": (
            float(np.mean([r["wider_than_opening"] for r in ok])) if ok else float("nan")
        ),
    }


def _log_summary(
    summary: dict[str, float], any_ok: bool, max_opening_m: float, report_path: Path
) -> None:
    """One log line with the summary of a shard's run."""
    log.info(
        "planned %d, skipped %d, rejected %d, failed %d in %.1f s (median %.2f s/object); "
        "%.0f%% wider than the %.0f mm opening on every axis; %.0f%% with a major grasp, "
        "median %.0f majors per object; report: %s",
        summary["planned"],
        summary["skipped_already_done"],
        summary["rejected"],
        summary["failed"],
        summary["wall_s"],
        summary["median_s_per_object"],
        100 * summary["fraction_wider_than_opening"] if any_ok else float("nan"),
        1000 * max_opening_m,
        100 * summary["fraction_with_major"],
        summary["median_majors_per_object"],
        report_path,
    )


def _save_object_figures(ok: list[dict[str, Any]], n_objects: int, out_dir: Path) -> None:
    """A rerun recording and a figure of the grasps of the first ``n_objects`` planned objects."""
    from graspnet2.vis.rerun_objects import save_object_databases_rrd

    chosen = sorted(r["name"] for r in ok)[:n_objects]
    dbs = [GraspDatabase.load(database_path(out_dir, n)) for n in chosen]
    from graspnet2.vis.plots import plot_object_grasps

    rrd = save_object_databases_rrd(dbs, out_dir.parent / "object_grasps.rrd")
    png = plot_object_grasps(dbs[:8], out_dir.parent / "object_grasps.png")
    log.info("grasps of %d objects: rerun %s (figure: %s)", len(dbs), rrd, png)


def run(cfg: DictConfig) -> dict[str, float]:
    """Dispatch on ``cfg.stage``."""
    from graspnet2.pipelines.datagen_scenes import run_scenes

    check_renamed_keys(cfg)
    validate_config(cfg)
    stages = {"objects": run_objects, "scenes": run_scenes}
    if cfg.stage not in stages:
        raise ConfigError(f"unknown stage {cfg.stage!r}; valid stages: {sorted(stages)}")
    folder, what = (
        (cfg.objects_dir, "planning objects")
        if cfg.stage == "objects"
        else (cfg.dataset_dir, "generating scenes")
    )
    ensure_writable_dir(folder, "objects_dir" if cfg.stage == "objects" else "dataset_dir")
    # a second process on the same folder and shard is refused (it would redo all the work)
    with run_lock(folder, what, (int(cfg.shard.index), int(cfg.shard.count))):
        return stages[cfg.stage](cfg)
