"""Grasp-check scenes from a scene dataset: a sample's objects in place, a dataset's labelling."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from graspnet2.data.schema import SceneSample
from graspnet2.eval.errors import EvaluationError
from graspnet2.eval.judges.analytic import CheckScene, GraspCheckConfig, GraspChecker
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.labelling.database import GraspDatabase, database_path
from graspnet2.objects import ObjectMesh, ObjectSet, object_set_from_record


class SceneBuilder:
    """Builds :class:`CheckScene` / :class:`GraspChecker` for dataset samples.

    Object meshes are loaded once per name from ``object_set`` (the set the dataset was
    generated from); the checker of the last scene is reused for its other views.

    Args:
        object_set: where ``meta["object_names"]`` are loaded from.
        gripper: the dataset's gripper.
        config: the labelling settings.
    """

    def __init__(
        self,
        object_set: ObjectSet,
        gripper: GripperSpec,
        config: GraspCheckConfig | None = None,
    ) -> None:
        self.object_set = object_set
        self.gripper = gripper
        self.config = config or GraspCheckConfig()
        self._meshes: dict[str, ObjectMesh] = {}
        self._last: tuple[tuple, GraspChecker] | None = None

    def load(self, name: str) -> ObjectMesh:
        """One object, cached.

        Raises:
            EvaluationError: the object set cannot provide it.
        """
        if name not in self._meshes:
            try:
                self._meshes[name] = self.object_set.load(name)
            except (OSError, ValueError) as exc:
                raise EvaluationError(
                    f"object {name!r} of the dataset cannot be loaded from {self.object_set!r} "
                    f"(is it the object set the dataset was generated with?): {exc}"
                ) from exc
        return self._meshes[name]

    def scene(self, sample: SceneSample) -> CheckScene:
        """The objects of ``sample`` in their world poses."""
        names = sample.object_names
        return CheckScene(
            tuple(self.load(n) for n in names),
            np.asarray(sample.meta["T_world_obj"], dtype=np.float64),
            sample.scene_id,
        )

    def checker(self, sample: SceneSample) -> GraspChecker:
        """The checker of ``sample``'s scene (reused while consecutive samples share it)."""
        key = (
            sample.scene_id,
            tuple(sample.object_names),
            np.asarray(sample.meta["T_world_obj"]).tobytes(),
        )
        if self._last is None or self._last[0] != key:
            self._last = (key, GraspChecker(self.scene(sample), self.gripper, self.config))
        return self._last[1]


@dataclass(frozen=True, eq=False)
class LabellingSetup:
    """What :func:`labelling_from_dataset` recovers from a dataset directory.

    Attributes:
        object_set: the object set the scenes were made of.
        gripper: the gripper the grasps were labelled for.
        config: the labelling's collision, contact and quality settings.
        settings: the raw ``_done/settings.json``.
        labelling: the single-object planning settings of its grasp databases
            (``meta["labelling"]``, ``LabellingConfig.to_dict()``).
    """

    object_set: ObjectSet
    gripper: GripperSpec
    config: GraspCheckConfig
    settings: dict[str, Any]
    labelling: dict[str, Any] = field(default_factory=dict)

    def builder(self) -> SceneBuilder:
        """A scene builder with the dataset's object set, gripper and labelling settings."""
        return SceneBuilder(self.object_set, self.gripper, self.config)


def labelling_from_dataset(
    dataset_dir: str | Path, base_dir: str | Path | None = None, **object_overrides: Any
) -> LabellingSetup:
    """Object set, gripper and check config of a dataset made by ``datagen stage=scenes``.

    Reads ``DATASET/_done/settings.json`` (the objects config, gripper, ``generator.grasps``
    and ``objects_dir``) and the ``planner`` settings of one grasp database in
    ``objects_dir``. Relative paths there are relative to the directory datagen ran in: they
    are resolved against ``base_dir`` when given, else the working directory, else the
    nearest ancestor of ``dataset_dir`` where they exist.

    Args:
        dataset_dir: the dataset directory.
        base_dir: where relative paths of the settings start.
        **object_overrides: replace fields of the objects config (e.g. ``root=...``).

    Raises:
        EvaluationError: the settings or a grasp database cannot be found or read.
    """
    dataset_dir = Path(dataset_dir)
    path = dataset_dir / "_done" / "settings.json"
    try:
        settings = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise EvaluationError(
            f"{path} cannot be read ({exc}): evaluate a dataset made by "
            "`datagen/generate.py stage=scenes`, or build SceneBuilder yourself"
        ) from exc

    def resolve(value: str) -> str:
        p = Path(value).expanduser()
        if p.is_absolute():
            return str(p)
        starts = [Path(base_dir)] if base_dir is not None else [Path.cwd()]
        if base_dir is None:
            starts += list(dataset_dir.resolve().parents)
        for start in starts:
            if (start / p).exists():
                return str((start / p).resolve())
        return str(starts[0] / p)

    objects = dict(settings.get("objects", {}))
    if "_target_" not in objects and "kind" not in objects:
        raise EvaluationError(f"{path} has no objects._target_ (the object set's settings)")
    for key in ("root", "data_root"):
        if isinstance(objects.get(key), str):
            objects[key] = resolve(objects[key])
    objects.update(object_overrides)
    object_set = object_set_from_record(objects)
    gripper = GripperSpec.from_plain(settings["gripper"])
    objects_dir = Path(resolve(str(settings.get("objects_dir", ""))))
    planner = None
    for name in object_set.names():
        db_path = database_path(objects_dir, name)
        if db_path.is_file():
            planner = GraspDatabase.load(db_path).meta.get("labelling")
            break
    if planner is None:
        raise EvaluationError(
            f"no grasp database of {object_set!r} in {objects_dir}: the labelling's contact "
            "and quality settings are read from one"
        )
    grasps = settings.get("generator", {}).get("grasps")
    config = GraspCheckConfig.from_labelling(planner, grasps)
    return LabellingSetup(object_set, gripper, config, settings, planner)
