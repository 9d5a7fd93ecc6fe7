"""What a scene-generation run reports: the dataset's summary (counts, percentiles), its timings
and a rerun log of its first scenes.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from graspnet2.atomic import atomic_write_json
from graspnet2.data.shard_names import list_shards
from graspnet2.geometry.gripper import GripperSpec

log = logging.getLogger(__name__)


def _percentiles(values: list[int]) -> dict[str, float]:
    if not values:
        return {"median": float("nan"), "p10": float("nan"), "p90": float("nan")}
    v = np.asarray(values, dtype=float)
    return {
        "median": float(np.median(v)),
        "p10": float(np.percentile(v, 10)),
        "p90": float(np.percentile(v, 90)),
    }


def dataset_summary(dataset_dir: str | Path) -> dict[str, Any]:
    """Label statistics over every finished shard of a dataset (its ``_done`` markers).

    Per view: category positives (inserted grasp points + transferred observed points) and
    grasp-labelled negatives (median, p10, p90), the views without a positive; per scene
    object: how many have no collision-free grasp in their scene.
    """
    views: list[dict[str, int]] = []
    objects = no_grasp = scenes = skipped = 0
    for path in sorted((Path(dataset_dir) / "_done").glob("shard-*.json")):
        for scene in json.loads(path.read_text()).get("scenes", []):
            scenes += 1
            if scene.get("skipped") is not None:
                skipped += 1
                continue
            views.extend(scene.get("views", []))
            counts = scene.get("counts", {})
            objects += int(counts.get("objects", 0))
            no_grasp += int(counts.get("objects_without_grasp", 0))
    positives = [v["positives"] for v in views]
    return {
        "scenes": scenes,
        "scenes_skipped": skipped,
        "views": len(views),
        "positives_per_view": _percentiles(positives),
        "transferred_per_view": _percentiles([v.get("transferred", 0) for v in views]),
        "negatives_per_view": _percentiles([v["negatives"] for v in views]),
        "views_without_positive": int(sum(p == 0 for p in positives)),
        "fraction_views_without_positive": (
            float(np.mean([p == 0 for p in positives])) if positives else float("nan")
        ),
        "scene_objects": objects,
        "scene_objects_without_grasp": no_grasp,
    }


def format_summary(stats: dict[str, Any]) -> str:
    """One line for the log."""
    pos, neg = stats["positives_per_view"], stats["negatives_per_view"]
    return (
        f"{stats['views']} views of {stats['scenes']} scenes; positives per view median "
        f"{pos['median']:.0f} (p10 {pos['p10']:.0f}, p90 {pos['p90']:.0f}), negatives median "
        f"{neg['median']:.0f} (p10 {neg['p10']:.0f}, p90 {neg['p90']:.0f}); "
        f"{stats['views_without_positive']} views without a positive; "
        f"{stats['scene_objects_without_grasp']} of {stats['scene_objects']} scene objects "
        "without a grasp"
    )


def _store_summary(manifest_path: Path, stats: dict[str, Any]) -> None:
    """Add the summary to ``dataset.json`` (readers of the manifest ignore the key)."""
    data = json.loads(Path(manifest_path).read_text())
    data["summary"] = stats
    atomic_write_json(manifest_path, data, indent=1)


def _write_rrd(dataset_dir: Path, gripper: GripperSpec, count: int) -> None:
    from graspnet2.data.shards import iter_shard
    from graspnet2.vis.rerun_scenes import save_scene_samples_rrd

    samples = []
    for path in list_shards(dataset_dir):
        for sample in iter_shard(path):
            samples.append(sample)
            if len(samples) >= count:
                break
        if len(samples) >= count:
            break
    from graspnet2.vis.plots import plot_scene_samples

    out = save_scene_samples_rrd(samples, gripper, dataset_dir.parent / "scenes.rrd")
    png = plot_scene_samples(samples[:2], dataset_dir.parent / "scenes.png")
    log.info("first %d samples: rerun %s (figure: %s)", len(samples), out, png)
