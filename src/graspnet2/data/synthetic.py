"""Synthetic scene samples and datasets (spheres on a ground plane) for tests and smoke runs.

The samples follow the schema and the paper's per-source labels and masks (PAPER_MASKS) but
carry no physics: objects are spheres, grasp points are random sphere points with the radial
normal. numpy only; nothing here is used to train a real model.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from graspnet2.data.schema import (
    LABEL_CATEGORY,
    LABEL_DIM,
    LABEL_NORMAL,
    LABEL_ROTATION,
    LABEL_SCORE,
    MASK_DIM,
    PAPER_CATEGORY,
    PAPER_MASKS,
    SPLITS,
    PointSource,
    SceneSample,
)
from graspnet2.data.shard_names import ShardInfo, shard_path
from graspnet2.data.shards import write_shard

_TOTE_HALF_M = 0.1  # the paper's 200 mm x 200 mm tote


def random_scene_sample(
    rng: np.random.Generator,
    *,
    scene_id: str = "s00000000",
    view_index: int = 0,
    split: str = "train",
    seed: int = 0,
    num_points: int = 2048,
    num_objects: int = 3,
    num_grasps: int = 16,
) -> SceneSample:
    """A valid SceneSample of ``num_points`` points: ground, spheres, grasp and negative points.

    About 40 % of the points are ground, 40 % observed sphere points, and the rest split between
    positive, scene-negative and single-object-negative points.
    """
    k = max(int(num_objects), 1)
    radii, centres = _random_spheres(rng, k)
    sources, n_ground = _point_sources(num_points)
    n_obj_pts = num_points - n_ground
    segment = np.concatenate([np.full(n_ground, -1), rng.integers(0, k, size=n_obj_pts)]).astype(
        np.int16
    )
    points, normals = _sphere_scene_points(rng, radii, centres, segment[n_ground:], n_ground)
    labels, masks = _point_labels(rng, sources, normals, n_ground)
    return SceneSample.from_arrays(
        scene_id=scene_id,
        view_index=view_index,
        seed=seed,
        split=split,
        points_world=points,
        labels=labels,
        masks=masks,
        point_source=sources,
        segment_id=segment,
        meta=_scene_meta(centres),
        grasps=_sphere_grasps(rng, radii, centres, num_grasps),
    )


def _random_spheres(rng: np.random.Generator, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(radii (k,), centres (k, 3)) of ``k`` random spheres on the ground, metres."""
    radii = rng.uniform(0.02, 0.04, size=k)
    centres = np.column_stack(
        [rng.uniform(-0.06, 0.06, size=(k, 2)), radii]  # resting on the ground
    )
    return radii, centres


def _point_sources(num_points: int) -> tuple[np.ndarray, int]:
    """(the (N,) int8 PointSource of each point, ground first; the number of ground points)."""
    n_ground = max(1, int(0.4 * num_points))
    n_rest = num_points - n_ground
    n_obs = int(0.6 * n_rest)
    n_extra = n_rest - n_obs
    n_pos = (n_extra + 1) // 2
    n_sneg = (n_extra - n_pos + 1) // 2
    n_oneg = n_extra - n_pos - n_sneg
    sources = np.concatenate(
        [
            np.full(n_ground, PointSource.GROUND),
            np.full(n_obs, PointSource.OBSERVED),
            np.full(n_pos, PointSource.POSITIVE),
            np.full(n_sneg, PointSource.SCENE_NEGATIVE),
            np.full(n_oneg, PointSource.OBJECT_NEGATIVE),
        ]
    ).astype(np.int8)
    return sources, n_ground


def _sphere_scene_points(
    rng: np.random.Generator,
    radii: np.ndarray,
    centres: np.ndarray,
    obj_seg: np.ndarray,
    n_ground: int,
) -> tuple[np.ndarray, np.ndarray]:
    """(points (N, 3): ground then sphere points; the sphere points' radial normals)."""
    normals = _unit(rng.normal(size=(len(obj_seg), 3)))
    normals[:, 2] = np.abs(normals[:, 2])  # the visible upper half
    obj_points = centres[obj_seg] + radii[obj_seg, None] * normals
    ground = np.column_stack(
        [rng.uniform(-_TOTE_HALF_M, _TOTE_HALF_M, size=(n_ground, 2)), np.zeros(n_ground)]
    )
    return np.concatenate([ground, obj_points]), normals


def _point_labels(
    rng: np.random.Generator, sources: np.ndarray, normals: np.ndarray, n_ground: int
) -> tuple[np.ndarray, np.ndarray]:
    """(labels, masks) per point: the paper's per-source ones, normals and positives' r, score."""
    num_points = len(sources)
    labels = np.zeros((num_points, LABEL_DIM))
    masks = np.zeros((num_points, MASK_DIM))
    for src in PointSource:
        masks[sources == src] = PAPER_MASKS[src]
        labels[sources == src, LABEL_CATEGORY] = PAPER_CATEGORY[src]
    supervised = sources >= PointSource.POSITIVE
    obj_normals = np.concatenate([np.zeros((n_ground, 3)), normals])
    labels[supervised, LABEL_NORMAL] = obj_normals[supervised]
    positive = sources == PointSource.POSITIVE
    labels[positive, LABEL_ROTATION] = _orthogonal(obj_normals[positive], rng)
    labels[positive, LABEL_SCORE] = rng.uniform(0.05, 1.0, size=int(positive.sum()))
    return labels, masks


def _sphere_grasps(
    rng: np.random.Generator, radii: np.ndarray, centres: np.ndarray, num_grasps: int
) -> dict[str, np.ndarray]:
    """``num_grasps`` random grasps on the spheres' upper halves (the schema's grasp arrays)."""
    k = len(radii)
    g_index = rng.integers(0, k, size=num_grasps)
    g_normal = _unit(rng.normal(size=(num_grasps, 3)))
    g_normal[:, 2] = np.abs(g_normal[:, 2])
    return {
        "object_index": g_index.astype(np.int32),
        "points": (centres[g_index] + radii[g_index, None] * g_normal).astype(np.float32),
        "approach": g_normal.astype(np.float32),
        "opening": _orthogonal(g_normal, rng).astype(np.float32),
        "depth": rng.uniform(0.02, 0.04, size=num_grasps).astype(np.float32),
        "width": (2 * radii[g_index]).astype(np.float32),
        "q_c": rng.uniform(0.0, 0.1, size=num_grasps).astype(np.float32),
        "score": rng.uniform(0.0, 1.0, size=num_grasps).astype(np.float32),
    }


def _scene_meta(centres: np.ndarray) -> dict[str, object]:
    """The sample's meta: sphere names and poses, a camera 0.6 m above the origin."""
    k = len(centres)
    T_world_obj = np.tile(np.eye(4), (k, 1, 1))
    T_world_obj[:, :3, 3] = centres
    T_world_cam = np.eye(4)
    T_world_cam[:3, 3] = [0.0, 0.0, 0.6]
    return {
        "object_names": [f"sphere_{i}" for i in range(k)],
        "T_world_obj": T_world_obj,
        "T_world_cam": T_world_cam,
        "intrinsics": {
            "width": 640,
            "height": 480,
            "fx": 450.0,
            "fy": 450.0,
            "cx": 320.0,
            "cy": 240.0,
        },
        "synthetic": True,
    }


def write_synthetic_dataset(
    root: str | Path,
    *,
    scenes: dict[str, int] | None = None,
    views_per_scene: int = 2,
    scenes_per_shard: int = 2,
    num_points: int = 512,
    seed: int = 0,
) -> list[ShardInfo]:
    """Write a small dataset of synthetic scenes, split by scene, to ``root``.

    Args:
        root: the dataset directory.
        scenes: scenes per split (default train 8, val 2, test 2); scene ids are global.
        views_per_scene: samples per scene (all in the scene's shard).
        scenes_per_shard: scenes in each shard.
        num_points: points per sample.
        seed: base seed; scene i uses seed + i.

    Returns:
        The written shards.
    """
    scenes = scenes if scenes is not None else {"train": 8, "val": 2, "test": 2}
    infos = []
    scene_counter = 0
    for split in SPLITS:
        count = scenes.get(split, 0)
        for shard_index, first in enumerate(range(0, count, scenes_per_shard)):
            samples = []
            for offset in range(min(scenes_per_shard, count - first)):
                scene_seed = seed + scene_counter + offset
                rng = np.random.default_rng(scene_seed)
                for view in range(views_per_scene):
                    samples.append(
                        random_scene_sample(
                            rng,
                            scene_id=f"s{scene_counter + offset:08d}",
                            view_index=view,
                            split=split,
                            seed=scene_seed,
                            num_points=num_points,
                        )
                    )
            scene_counter += min(scenes_per_shard, count - first)
            infos.append(write_shard(shard_path(root, split, shard_index), samples))
    return infos


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _orthogonal(n: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Random unit vectors orthogonal to the unit vectors ``n`` (K, 3)."""
    r = rng.normal(size=n.shape)
    r -= np.sum(r * n, axis=1, keepdims=True) * n
    return _unit(r)
