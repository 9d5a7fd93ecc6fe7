"""One scene of paper Algorithm 1: choose and drop objects, label grasps, render N_cam views.

Steps 2-3: m objects (uniform in [min, max]) chosen at random among those with a grasp database,
dropped into the invisible tote (``graspnet2.sim.drop_scene``). Steps 4-15: their grasps
filtered against the scene (``labelling.scene_grasps``). Step 16: N_cam random cameras whose
optical axis passes through the tote centre (``geometry.camera.sample_camera_pose``), rendered
and cropped (``sim.observe``). Step 17: per-point labels and masks (``labelling.point_labels``).
Each view becomes a ``data.SceneSample``.
"""

from __future__ import annotations

import dataclasses
import logging
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from graspnet2.data.schema import SPLITS, SceneSample
from graspnet2.geometry.camera import CameraIntrinsics, sample_camera_pose
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.labelling.database import GraspDatabase, database_path
from graspnet2.labelling.label_transfer import (
    LabelTransferConfig,
    TransferObject,
    TransferredLabels,
    check_fallback_rotation_sets,
    transfer_labels,
    transfer_object,
)
from graspnet2.labelling.point_labels import LabelledCloud, label_view
from graspnet2.labelling.scene_grasps import (
    SceneCollisionChecker,
    SceneGraspConfig,
    SceneGrasps,
    SceneObject,
    label_scene_grasps,
)
from graspnet2.objects import ObjectMesh, ObjectSet
from graspnet2.sim import (
    DropConfig,
    DroppedScene,
    Observation,
    ObserveConfig,
    SceneRenderer,
    drop_scene,
    make_renderer,
    observe,
)
from graspnet2.validation import checked, frozen_config

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CameraPoseConfig:
    """Random camera poses looking at the tote centre (paper step 16), metres and degrees."""

    target_world: tuple[float, float, float] = (0.0, 0.0, 0.0)
    distance_range_m: tuple[float, float] = (0.5, 0.8)
    elevation_range_deg: tuple[float, float] = (40.0, 90.0)
    azimuth_range_deg: tuple[float, float] = (0.0, 360.0)


@frozen_config(ValueError)
class SceneGeneratorConfig:
    """Everything that shapes a scene sample.

    Attributes:
        drop: object count, tote and physics.
        grasps: scene collision checking of grasps.
        observe: crop, renderer and depth noise.
        intrinsics: the camera (640 x 480 by default).
        camera: random camera poses.
        cameras_per_scene: N_cam (paper: 5).
        label_radius_m: R of the kd-tree labelling (paper: 1 mm).
        split_fractions: (train, val, test) share of SCENES (never views).
        transfer: label transfer to observed points (off here, i.e. the paper's labels;
            the scene configs turn it on).
    """

    drop: DropConfig = field(default_factory=DropConfig)
    grasps: SceneGraspConfig = field(default_factory=SceneGraspConfig)
    observe: ObserveConfig = field(default_factory=ObserveConfig)
    intrinsics: CameraIntrinsics = field(default_factory=CameraIntrinsics)
    camera: CameraPoseConfig = field(default_factory=CameraPoseConfig)
    cameras_per_scene: int = checked(5, ge=1)
    label_radius_m: float = 0.001
    split_fractions: tuple[float, float, float] = checked(
        (0.8, 0.1, 0.1), ge=0, note="summing to 1"
    )
    transfer: LabelTransferConfig = field(
        default_factory=lambda: LabelTransferConfig(enabled=False)
    )

    def __post_init__(self) -> None:
        if not np.isclose(sum(self.split_fractions), 1):
            raise ValueError(f"split_fractions must sum to 1, got {self.split_fractions}")


def scene_split(seed: int, scene_index: int, fractions: tuple[float, float, float]) -> str:
    """The split of a scene: a deterministic function of (seed, index), so all views agree."""
    u = np.random.default_rng([seed, scene_index, 0x5EED]).random()
    edges = np.cumsum(fractions)
    return SPLITS[int(np.searchsorted(edges, u, side="right").clip(0, 2))]


@dataclass
class SceneResult:
    """The samples of one scene (empty when skipped) and where the time went."""

    scene_id: str
    split: str
    samples: list[SceneSample]
    skipped: str | None = None
    num_objects: int = 0
    timings_s: dict[str, float] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    # per stored view: category positives (inserted + transferred), negatives, points
    views: list[dict[str, int]] = field(default_factory=list)
    # the resting objects with their databases (for evaluation and benchmarks; not stored)
    scene_objects: list[SceneObject] = field(default_factory=list, repr=False)


@dataclass(frozen=True)
class _SharedByViews:
    """What every view of a dropped scene shares: its labels and the sample fields."""

    scene_id: str
    split: str
    seed: int
    grasps: SceneGrasps
    checker: SceneCollisionChecker
    transfer_objects: list[TransferObject]
    world_grasps: dict[str, np.ndarray]  # the scene's positives, stored with every view
    base_meta: dict


def _world_grasps(grasps: SceneGrasps) -> dict[str, np.ndarray]:
    """The scene's positive grasps as stored with each sample (world frame)."""
    return {
        "object_index": grasps.pos_object.astype(np.int32),
        "points": grasps.pos_grasps.points,
        "approach": grasps.pos_grasps.approach,
        "opening": grasps.pos_grasps.opening,
        "depth": grasps.pos_grasps.depth,
        "width": grasps.pos_width,
        "q_c": grasps.pos_q_c,
        "score": grasps.pos_score,
        "supplementary": grasps.pos_supplementary.astype(np.int8),
    }


def _base_meta(
    chosen: list[str],
    objects: list[ObjectMesh],
    dropped: DroppedScene,
    kept: list[int],
    scene_index: int,
) -> dict:
    """The sample meta every view of the scene shares: its objects and their poses."""
    return {
        "object_names": [chosen[i] for i in kept],
        "T_world_obj": dropped.T_world_obj.tolist(),
        "removed_objects": [list(r) for r in dropped.removed],
        "scene_index": int(scene_index),
        "object_sources": [str(objects[i].source) for i in kept],
    }


def _view_summary(cloud: LabelledCloud, transferred: TransferredLabels | None) -> dict[str, int]:
    """A stored view's category positives (inserted + transferred), negatives and points."""
    category = cloud.masks[:, 2] > 0
    return {
        "positives": int(np.sum(category & (cloud.labels[:, 6] > 0.5))),
        "transferred": 0 if transferred is None else len(transferred.index),
        "negatives": int(np.sum(np.isin(cloud.source, (3, 4)))),
        "points": len(cloud.points_world),
    }


def _scene_counts(grasps: SceneGrasps, num_objects: int) -> dict[str, int]:
    """The scene's grasp counts (read after the views: the transfer adds fcl calls)."""
    return {
        "objects": num_objects,
        "grasps_free": grasps.num_pos,
        "grasps_supplementary": int(grasps.pos_supplementary.sum()),
        "scene_negatives": len(grasps.scene_neg_points),
        "fcl_calls": grasps.timings.fcl_calls,
        "objects_without_grasp": int(
            np.sum(np.bincount(grasps.pos_object, minlength=num_objects) == 0)
        ),
    }


class SceneGenerator:
    """Generates scenes from an object set whose grasp databases live in ``db_dir``.

    Objects and databases are cached per generator (one per worker process).
    """

    def __init__(
        self,
        object_set: ObjectSet,
        db_dir: str | Path,
        gripper: GripperSpec,
        config: SceneGeneratorConfig,
    ) -> None:
        self.object_set = object_set
        self.db_dir = Path(db_dir)
        self.gripper = gripper
        self.config = config
        self.names = [n for n in object_set.names() if database_path(self.db_dir, n).is_file()]
        if not self.names:
            raise FileNotFoundError(
                f"no grasp databases in {self.db_dir}: run `datagen/generate.py stage=objects` "
                "with the same objects and run_name first"
            )
        self._objects: dict[str, ObjectMesh] = {}
        self._dbs: dict[str, GraspDatabase] = {}
        self._transfer: dict[str, TransferObject] = {}

    def _load(self, name: str) -> tuple[ObjectMesh, GraspDatabase]:
        if name not in self._objects:
            self._objects[name] = self.object_set.load(name)
            self._dbs[name] = GraspDatabase.load(database_path(self.db_dir, name))
        return self._objects[name], self._dbs[name]

    def generate(self, scene_index: int, seed: int) -> SceneResult:
        """Generate the N_cam samples of scene ``scene_index`` (deterministic in (seed, index))."""
        cfg = self.config
        rng = np.random.default_rng([seed, scene_index])
        scene_id = f"s{scene_index:08d}"
        split = scene_split(seed, scene_index, cfg.split_fractions)
        timings = {"drop": 0.0, "collision": 0.0, "render": 0.0, "labelling": 0.0, "transfer": 0.0}
        t0 = time.perf_counter()
        chosen, loaded, dropped = self._drop_objects(rng)
        timings["drop"] = time.perf_counter() - t0
        if dropped.empty:
            log.info("scene %s skipped: %s", scene_id, dropped.skip_reason)
            return SceneResult(scene_id, split, [], skipped=dropped.skip_reason, timings_s=timings)

        t0 = time.perf_counter()
        kept = [int(i) for i in dropped.indices]
        objects = [o for o, _ in loaded]
        scene_objects = [
            SceneObject(chosen[i], loaded[i][1], objects[i].mesh, T)
            for i, T in zip(kept, dropped.T_world_obj, strict=True)
        ]
        checker = SceneCollisionChecker(scene_objects, self.gripper, cfg.grasps)
        grasps = label_scene_grasps(scene_objects, self.gripper, cfg.grasps, checker)
        timings["collision"] = time.perf_counter() - t0
        transfer_objects = (
            [self._transfer_object(o) for o in scene_objects] if cfg.transfer.enabled else []
        )
        if transfer_objects and cfg.transfer.check and cfg.transfer.fallback_rotations:
            t0 = time.perf_counter()
            grasps = check_fallback_rotation_sets(grasps, transfer_objects, checker, self.gripper)
            timings["fallback_rotations"] = time.perf_counter() - t0
        shared = _SharedByViews(
            scene_id=scene_id,
            split=split,
            seed=int(seed),
            grasps=grasps,
            checker=checker,
            transfer_objects=transfer_objects,
            world_grasps=_world_grasps(grasps),
            base_meta=_base_meta(chosen, objects, dropped, kept, scene_index),
        )
        with make_renderer(dropped.placed_meshes(objects), cfg.observe.render) as renderer:
            samples, views, counts = self._views(shared, renderer, rng, timings)
        counts.update(_scene_counts(grasps, len(kept)))
        return SceneResult(
            scene_id, split, samples, None, len(kept), timings, counts, views, scene_objects
        )

    def _drop_objects(
        self, rng: np.random.Generator
    ) -> tuple[list[str], list[tuple[ObjectMesh, GraspDatabase]], DroppedScene]:
        """Choose m objects at random and drop them into the tote (Algorithm 1 steps 2-3)."""
        m = min(self.config.drop.sample_object_count(rng), len(self.names))
        chosen = [self.names[i] for i in rng.choice(len(self.names), size=m, replace=False)]
        loaded = [self._load(n) for n in chosen]
        dropped = drop_scene([o for o, _ in loaded], self.config.drop, rng)
        return chosen, loaded, dropped

    def _views(
        self,
        shared: _SharedByViews,
        renderer: SceneRenderer,
        rng: np.random.Generator,
        timings: dict[str, float],
    ) -> tuple[list[SceneSample], list[dict[str, int]], dict[str, int]]:
        """Render and label the N_cam views (step 16-17): samples, per-view sizes and counts."""
        cfg = self.config
        samples: list[SceneSample] = []
        views: list[dict[str, int]] = []
        counts = {
            "p_pos": 0,
            "p_neg_scene": 0,
            "p_neg": 0,
            "points": 0,
            "empty_views": 0,
            "transfer_candidates": 0,
            "transfer_checked": 0,
            "transferred": 0,
        }
        for view in range(cfg.cameras_per_scene):
            t1 = time.perf_counter()
            T_world_cam, obs = self._observe(renderer, rng)
            t2 = time.perf_counter()
            timings["render"] += t2 - t1
            if len(obs) == 0:
                counts["empty_views"] += 1
                continue
            transferred = None
            if cfg.transfer.enabled:
                t3 = time.perf_counter()
                transferred = self._transfer_view(shared, obs, rng)
                timings["transfer"] += time.perf_counter() - t3
                counts["transfer_candidates"] += transferred.candidates
                counts["transfer_checked"] += transferred.checked
                counts["transferred"] += len(transferred.index)
            cloud = label_view(
                obs.points_world, obs.segment, shared.grasps, cfg.label_radius_m, transferred
            )
            samples.append(self._sample(shared, view, T_world_cam, cloud))
            counts["points"] += len(cloud.points_world)
            views.append(_view_summary(cloud, transferred))
            for key, value in (("p_pos", 2), ("p_neg_scene", 3), ("p_neg", 4)):
                counts[key] += int(np.sum(cloud.source == value))
            timings["labelling"] += time.perf_counter() - t2
        return samples, views, counts

    def _observe(
        self, renderer: SceneRenderer, rng: np.random.Generator
    ) -> tuple[np.ndarray, Observation]:
        """A random camera pose looking at the tote centre (4, 4) and its cropped view."""
        cfg = self.config
        c = cfg.camera
        T_world_cam = sample_camera_pose(
            rng,
            np.asarray(c.target_world),
            c.distance_range_m,
            c.elevation_range_deg,
            c.azimuth_range_deg,
        )
        return T_world_cam, observe(renderer, T_world_cam, cfg.intrinsics, cfg.observe, rng)

    def _transfer_view(
        self, shared: _SharedByViews, obs: Observation, rng: np.random.Generator
    ) -> TransferredLabels:
        """The view's observed points that take a planned positive's grasp."""
        return transfer_labels(
            obs.points_world,
            obs.segment,
            shared.grasps,
            shared.transfer_objects,
            shared.checker,
            self.gripper,
            self.config.transfer,
            rng,
        )

    def _sample(
        self, shared: _SharedByViews, view: int, T_world_cam: np.ndarray, cloud: LabelledCloud
    ) -> SceneSample:
        """The stored sample of one labelled view."""
        intr = self.config.intrinsics
        meta = dict(shared.base_meta)
        meta.update(
            T_world_cam=T_world_cam.tolist(),
            intrinsics={
                "width": intr.width,
                "height": intr.height,
                "fx": intr.fx,
                "fy": intr.fy,
                "cx": intr.cx,
                "cy": intr.cy,
            },
        )
        return SceneSample.from_arrays(
            scene_id=shared.scene_id,
            view_index=view,
            seed=shared.seed,
            split=shared.split,
            points_world=cloud.points_world,
            labels=cloud.labels,
            masks=cloud.masks,
            point_source=cloud.source,
            segment_id=cloud.segment,
            meta={**meta, "num_rotations": shared.grasps.num_rotations},
            grasps=shared.world_grasps,
            rotation_mask=cloud.rotation_mask,
        )

    def _transfer_object(self, obj: SceneObject) -> TransferObject:
        """The object's transfer data in its resting pose (normal samples cached per name)."""
        if obj.name not in self._transfer:
            rng = np.random.default_rng(object_seed(0, obj.name))
            self._transfer[obj.name] = transfer_object(
                obj.mesh, np.eye(4), obj.db.meta, self.config.transfer, rng
            )
        cached = self._transfer[obj.name]
        return dataclasses.replace(cached, T_world_obj=np.asarray(obj.T_world_obj, float))


def object_seed(seed: int, name: str) -> int:
    """A stable per-name integer (used for per-object streams)."""
    return int(zlib.crc32(f"{seed}:{name}".encode()))
