"""The label oracle: Algorithm 1's collision-free label grasps on the TRUE current scene.

A PRIVILEGED planner (``needs_scene_state = True``, :mod:`graspnet2.eval.grasp_planner`): at each
attempt the clutter loop hands it the simulator's objects (meshes as loaded) and their current
poses; it moves each object's single-object grasp database (paper IV.A) into its pose and runs
Algorithm 1 steps 4-15 (:func:`graspnet2.labelling.scene_grasps.label_scene_grasps`): a major
grasp whose open gripper and approach volume are free of the ground and the other objects is
kept, a blocked one falls back to its best free supplementary grasp. The kept grasps come back
best score first, ``category_prob`` 1, ``score`` = the label score.

What it measures: executing the labels themselves, so its clutter removal is the ceiling of a
network that learned the labels perfectly. Objects without a collision-free label grasp (thin
objects lying flat under a large D_min) stay in the tote however good the network is.

No retrying a failed label (``skip_failed``): a planner never sees outcomes, but a success
removes the held object, so when the object of the grasp it ranked first last time is still
there at the next call of the same round (``SceneState.episode``), that grasp failed. Its grasp
point (major and supplementary grasps share it) is not offered again in that round; otherwise
one label that fails without disturbing the scene would be executed until the round's attempts
run out, and completion would measure that, not whether the labels exist.

Databases are planned on demand with the oracle's labelling config (the project's labelling
defaults unless overridden) and cached atomically under ``cache_dir/<config key>/`` with the
mesh's fingerprint in the file name, so a rerun, another worker or another D_min setting with
the same labelling config reuses them, and a rescaled object is never mistaken for the original.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import time
import zlib
from pathlib import Path

import numpy as np

from graspnet2.atomic import atomic_write_json
from graspnet2.eval.errors import EvaluationError
from graspnet2.eval.grasp_planner import PlannerInput, SceneState
from graspnet2.exceptions import GraspDatabaseError
from graspnet2.geometry.grasp_set import GraspSet
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.labelling.config import LabellingConfig
from graspnet2.labelling.database import GraspDatabase, database_path
from graspnet2.labelling.scene_grasps import SceneGraspConfig, SceneObject, label_scene_grasps
from graspnet2.labelling.single_object import plan_object
from graspnet2.objects import ObjectMesh

log = logging.getLogger(__name__)


def mesh_fingerprint(obj: ObjectMesh) -> str:
    """12 hex digits of a hash of the object's mesh (vertices and faces, exact bits)."""
    h = hashlib.sha1()
    h.update(np.ascontiguousarray(obj.mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(obj.mesh.faces, dtype=np.int64).tobytes())
    return h.hexdigest()[:12]


def config_key(gripper: GripperSpec, labelling: LabellingConfig, seed: int) -> str:
    """12 hex digits naming a database directory: gripper, labelling config and seed.

    The labelling config is hashed under its old name ``"planner"``, so existing cache
    directories keep their keys.
    """
    text = json.dumps(
        {"gripper": gripper.to_dict(), "planner": labelling.to_dict(), "seed": int(seed)},
        sort_keys=True,
        default=str,
    )
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def deepest_supplementary_first(db: GraspDatabase) -> GraspDatabase:
    """``db`` with each major's supplementary grasps sorted deepest first (stored: best score
    first), so Algorithm 1's "first free supplementary" becomes the deepest free one.
    """
    order = np.concatenate(
        [
            lo + np.argsort(-db.supp_depth[lo:hi], kind="stable")
            for lo, hi in zip(db.supp_offsets[:-1], db.supp_offsets[1:], strict=True)
        ]
        or [np.zeros(0, dtype=np.int64)]
    ).astype(np.int64)
    return dataclasses.replace(
        db,
        supp_depth=db.supp_depth[order],
        supp_width=db.supp_width[order],
        supp_q_fc=db.supp_q_fc[order],
        supp_q_c=db.supp_q_c[order],
        supp_score=db.supp_score[order],
    )


def _object_rng(seed: int, name: str) -> np.random.Generator:
    # the stream of graspnet2.pipelines.datagen.object_rng (library code does not import pipelines)
    return np.random.default_rng([int(seed), zlib.crc32(name.encode())])


class LabelOraclePlanner:
    """The label oracle (module docstring): privileged, clutter removal only.

    Args:
        gripper: the gripper (the evaluation's, so the labels fit the simulated gripper).
        labelling_config: label generation of the databases (single-object planning
            constants: D_min, N, ...).
        scene_config: Algorithm 1's scene collision check (approach volume, ground clearance).
        cache_dir: where databases are cached (None: in memory only).
        seed: base seed of planning; object ``name`` is planned with the generator that
            ``datagen`` uses for it (``pipelines.datagen.object_rng``), so the databases equal
            datagen's for the same object, gripper, config and seed.
        name: the name in reports.
        skip_failed: do not offer a grasp point again in a round once its grasp was ranked
            first and its object is still there at the next call (module docstring).
        supplementary_order: which free supplementary grasp replaces a blocked major:
            "score" (Algorithm 1: the best) or "deepest" (the deepest free one; shallow
            fall-backs hold less in the simulator, docs/evaluation.md).

    Raises:
        EvaluationError: an unknown ``supplementary_order``.
    """

    #: The clutter loop passes the true scene (:class:`graspnet2.eval.grasp_planner.SceneState`).
    needs_scene_state = True

    def __init__(
        self,
        gripper: GripperSpec,
        labelling_config: LabellingConfig,
        scene_config: SceneGraspConfig | None = None,
        cache_dir: str | Path | None = None,
        seed: int = 0,
        name: str = "label_oracle",
        skip_failed: bool = True,
        supplementary_order: str = "score",
    ) -> None:
        self.gripper = gripper
        self.labelling_config = labelling_config
        self.scene_config = scene_config or SceneGraspConfig()
        self.seed = int(seed)
        self.name = name
        self.key = config_key(gripper, labelling_config, self.seed)
        self.cache_dir = None if cache_dir is None else Path(cache_dir) / self.key
        self._memory: dict[tuple[str, str], GraspDatabase] = {}
        self.skip_failed = bool(skip_failed)
        if supplementary_order not in ("score", "deepest"):
            raise EvaluationError(
                f"supplementary_order must be 'score' or 'deepest', got {supplementary_order!r}"
            )
        self.supplementary_order = supplementary_order
        self.planning_seconds = 0.0
        self.planned = 0
        self.loaded = 0
        # memory of the current round: (object index, grasp point in the object frame, 0.1 mm)
        self._episode: tuple[int, ...] | None = None
        self._last: tuple[int, tuple[int, int, int]] | None = None
        self._failed: set[tuple[int, tuple[int, int, int]]] = set()

    @classmethod
    def from_settings(
        cls,
        gripper: GripperSpec,
        labelling: LabellingConfig,
        scene_grasps: SceneGraspConfig | None = None,
        cache_dir: str | None = None,
        seed: int = 0,
        name: str = "label_oracle",
        skip_failed: bool = True,
        supplementary_order: str = "score",
    ) -> LabelOraclePlanner:
        """The oracle under the names of conf/grasp_planner/label_oracle.yaml (its
        ``labelling`` and ``scene_grasps`` nodes); the arguments as the constructor's.
        """
        planner = cls(
            gripper,
            labelling,
            scene_grasps,
            cache_dir,
            seed=seed,
            name=name,
            skip_failed=skip_failed,
            supplementary_order=supplementary_order,
        )
        log.info("%r", planner)
        return planner

    def __repr__(self) -> str:
        return (
            f"LabelOraclePlanner(name={self.name!r}, d_min_m={self.labelling_config.d_min_m}, "
            f"num_points={self.labelling_config.num_points}, cache={self.cache_dir})"
        )

    # ------------------------------------------------------------------ databases
    def database_file(self, obj: ObjectMesh) -> Path | None:
        """Where the cached database of ``obj`` lives (None without a cache)."""
        if self.cache_dir is None:
            return None
        return database_path(self.cache_dir, f"{obj.name}-{mesh_fingerprint(obj)}")

    def database(self, obj: ObjectMesh) -> GraspDatabase:
        """The grasp database of ``obj``: from memory, the cache, or planned now (and cached)."""
        fingerprint = mesh_fingerprint(obj)
        key = (obj.name, fingerprint)
        if key in self._memory:
            return self._memory[key]
        path = self.database_file(obj)
        db = None
        if path is not None and path.is_file():
            try:
                db = GraspDatabase.load(path)
                self.loaded += 1
            except GraspDatabaseError as exc:
                log.warning("label oracle: re-planning %s: %s", obj.name, exc)
        if db is None:
            t0 = time.perf_counter()
            db = plan_object(
                obj, self.gripper, self.labelling_config, _object_rng(self.seed, obj.name)
            )
            seconds = time.perf_counter() - t0
            self.planning_seconds += seconds
            self.planned += 1
            db.meta["mesh_fingerprint"] = fingerprint
            log.info(
                "label oracle: planned %s in %.1f s (%d majors, %d supplementary)",
                obj.name,
                seconds,
                db.num_major,
                int(db.supp_offsets[-1]) if len(db.supp_offsets) else 0,
            )
            if path is not None:
                self._write_config()
                db.save(path)
        if self.supplementary_order == "deepest":
            db = deepest_supplementary_first(db)
        self._memory[key] = db
        return db

    def _write_config(self) -> None:
        assert self.cache_dir is not None
        path = self.cache_dir / "config.json"
        if not path.is_file():
            atomic_write_json(
                path,
                {
                    "gripper": self.gripper.to_dict(),
                    "planner": self.labelling_config.to_dict(),  # as existing caches record it
                    "seed": self.seed,
                },
                indent=1,
                default=str,
            )

    # ------------------------------------------------------------------ planning
    def __call__(self, observation: PlannerInput) -> GraspSet:
        """The free label grasps of the true scene state, best first.

        With ``skip_failed``, none at a point whose grasp came first last call and failed.
        """
        state = observation.scene_state
        if state is None:
            raise EvaluationError(
                "the label oracle needs the privileged scene state (PlannerInput.scene_state), "
                "which only simulated clutter removal provides"
            )
        if len(state) == 0:
            return GraspSet.empty()
        scene = [
            SceneObject(obj.name, self.database(obj), obj.mesh, T)
            for obj, T in zip(state.objects, state.T_scene_obj, strict=True)
        ]
        labels = label_scene_grasps(scene, self.gripper, self.scene_config)
        if log.isEnabledFor(logging.DEBUG):
            free = np.bincount(labels.pos_object, minlength=len(scene))
            log.debug(
                "label oracle: %d free label grasps; per object %s",
                labels.num_pos,
                {o.name: int(n) for o, n in zip(scene, free, strict=True)},
            )
        g = labels.pos_grasps
        keep = np.ones(labels.num_pos, dtype=bool)
        keys = []
        if self.skip_failed:
            keys = self._point_keys(state, labels.pos_object, g.points)
            self._remember_failure(state)
            keep = np.array([k not in self._failed for k in keys], dtype=bool)
            if not keep.all():
                log.debug("label oracle: %d grasps at failed points skipped", int((~keep).sum()))
        if not keep.any():
            self._last = None
            return GraspSet.empty()
        grasps = GraspSet.create(
            points=g.points[keep],
            approach=g.approach[keep],
            opening=g.opening[keep],
            depth=g.depth[keep],
            width=labels.pos_width[keep],
            score=labels.pos_score[keep],
            category_prob=np.ones(int(keep.sum())),
        )
        if self.skip_failed:
            kept = [k for k, ok in zip(keys, keep, strict=True) if ok]
            # GraspSet.create sorts stably by decreasing score: its first is this one
            self._last = kept[int(np.argsort(-labels.pos_score[keep], kind="stable")[0])]
        return grasps

    @staticmethod
    def _point_keys(
        state: SceneState, pos_object: np.ndarray, points: np.ndarray
    ) -> list[tuple[int, tuple[int, int, int]]]:
        """(object index, grasp point in the object frame in 0.1 mm steps) of each grasp."""
        keys = []
        for i, p in zip(pos_object, points, strict=True):
            T = state.T_scene_obj[i]
            p_obj = T[:3, :3].T @ (p - T[:3, 3])
            q = np.round(p_obj * 1e4)
            keys.append((state.indices[i], (int(q[0]), int(q[1]), int(q[2]))))
        return keys

    def _remember_failure(self, state: SceneState) -> None:
        """A new round forgets; the last first-ranked grasp failed if its object is still here."""
        if state.episode is None or state.episode != self._episode:
            self._episode = state.episode
            self._failed.clear()
        elif self._last is not None and self._last[0] in state.indices:
            self._failed.add(self._last)
        self._last = None

    def free_grasps_per_object(self, observation: PlannerInput) -> dict[int, int]:
        """Round object index -> number of collision-free label grasps (for diagnostics)."""
        state = observation.scene_state
        if state is None or len(state) == 0:
            return {}
        scene = [
            SceneObject(obj.name, self.database(obj), obj.mesh, T)
            for obj, T in zip(state.objects, state.T_scene_obj, strict=True)
        ]
        labels = label_scene_grasps(scene, self.gripper, self.scene_config)
        counts = np.bincount(labels.pos_object, minlength=len(scene))
        return {int(i): int(n) for i, n in zip(state.indices, counts, strict=True)}
