"""Object sets: named collections of objects that load lazily (each worker loads its own), and
their settings classes, which the ``objects`` config group names with ``_target_``.
"""

from __future__ import annotations

import importlib
import logging
import os
from collections.abc import Iterable, Sequence
from dataclasses import field, fields, is_dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import trimesh

from graspnet2.objects.errors import InvalidMeshError, ObjectSetError
from graspnet2.objects.io import (
    MESH_SUFFIXES,
    MeshRef,
    load_pieces,
    load_surface,
    parse_urdf_meshes,
    place,
)
from graspnet2.objects.mesh import (
    ObjectMesh,
    check_finite,
    convex_pieces,
    prepare_mesh,
    union_bodies,
    validate_mesh,
    weld_convex_pieces,
)
from graspnet2.objects.size_fit import SizeFitConfig, fit_to_gripper
from graspnet2.validation import checked, frozen_config, spec

log = logging.getLogger(__name__)


@runtime_checkable
class ObjectSet(Protocol):
    """What every object set provides. Implementations hold only configuration and file listings,
    so they pickle cheaply into process-pool workers.
    """

    def names(self) -> list[str]:
        """Object names in a deterministic order."""
        ...

    def load(self, name: str) -> ObjectMesh:
        """Read, repair and validate one object.

        Raises:
            InvalidMeshError: the object is unusable (the reason says why).
            FileNotFoundError: its files are missing.
        """
        ...


# --------------------------------------------------------------------------------------------
# pybullet_data random_urdfs


@frozen_config(ObjectSetError, prefix="random_urdfs ", coerce=True)
class RandomUrdfsConfig:
    """Which of pybullet_data's 1000 random_urdfs objects to use.

    Attributes:
        limit: keep at most this many (after ``start``); None keeps all.
        start: skip this many from the start of the (sorted or given) list.
        ids: explicit object numbers (e.g. (0, 17, 168)), in this order; None means all found.
        data_root: the folder holding NNN/NNN.urdf; None uses pybullet_data's random_urdfs.
        weld_gap_m: gaps between touching convex pieces up to about this size are closed when the
            pieces are merged into one surface, metres. The weld tries weld_gap_m / 5 first and
            uses weld_gap_m only where that joins more pieces; the surface grows by the gap used.
        size_fit: rescale each object to a seeded smallest width relative to the gripper's
            opening (:class:`SizeFitConfig`; the configs' default, since these shapes have no
            true size); None keeps the URDF's 0.015 scale.
    """

    limit: int | None = checked(None, ge=0)
    start: int = checked(0, ge=0)
    ids: tuple[int, ...] | None = checked(None, ge=0)
    data_root: str | None = None
    weld_gap_m: float = checked(
        5e-5, ge=0, le=1e-3, unit="m", note="larger gaps change the shape, not just close seams"
    )
    size_fit: SizeFitConfig | None = field(default=None, metadata=spec())

    def object_set(self) -> RandomUrdfsObjectSet:
        """The object set these settings choose (conf/objects/random_urdfs.yaml)."""
        return RandomUrdfsObjectSet(self)


def default_random_urdfs_root() -> Path:
    """pybullet_data's random_urdfs folder (pybullet_data is imported only for its path)."""
    import pybullet_data

    return Path(pybullet_data.getDataPath()) / "random_urdfs"


class RandomUrdfsObjectSet:
    """pybullet_data's random_urdfs: blobs made of convex pieces, scaled by the URDF (0.015).

    The planning surface is the welded union of the visual mesh's convex pieces (one surface, no
    faces inside the solid); the collision pieces are the collision mesh's convex pieces.
    Object names are the folder names ("000" ... "999").
    """

    def __init__(self, config: RandomUrdfsConfig | None = None) -> None:
        self.config = config or RandomUrdfsConfig()
        root = self.config.data_root
        self.root = Path(root).expanduser() if root is not None else default_random_urdfs_root()
        self._names: list[str] | None = None

    def __repr__(self) -> str:
        return f"RandomUrdfsObjectSet(root={str(self.root)!r}, config={self.config!r})"

    def names(self) -> list[str]:
        """Object names ("000", ...), sorted by number or in ``ids`` order, then start/limit.

        Raises:
            FileNotFoundError: the root folder, or a requested id, does not exist.
        """
        if self._names is None:
            self._names = self._list_names()
        return list(self._names)

    def load(self, name: str) -> ObjectMesh:
        """Read NAME/NAME.urdf and its meshes; weld, repair and validate the surface.

        Raises:
            InvalidMeshError: the object is unusable (the reason says why).
            FileNotFoundError: the URDF does not exist.
        """
        urdf = self.root / name / f"{name}.urdf"
        if not urdf.is_file():
            raise FileNotFoundError(f"random_urdfs object {name!r}: {urdf} does not exist")
        refs = parse_urdf_meshes(urdf, name)
        visual = _placed_pieces(refs.visual, name)
        # Convex pieces of the visual mesh: the input of the weld and, usually, the collision shape.
        hulls = convex_pieces(visual)
        if not hulls:
            raise InvalidMeshError(name, f"{refs.visual[0].path} has no piece with volume")
        try:
            surface = self.weld_pieces(hulls)
        except (ValueError, RuntimeError) as err:  # the boolean engine's failures
            reason = f"merging {len(hulls)} convex pieces failed: {err}"
            raise InvalidMeshError(name, reason) from err
        surface = prepare_mesh(surface, name)
        same = len(refs.collision) == len(refs.visual) and all(
            c.same_as(v) for c, v in zip(refs.collision, refs.visual, strict=True)
        )
        collision = hulls if same else convex_pieces(_placed_pieces(refs.collision, name))
        obj = ObjectMesh(name=name, mesh=surface, collision_pieces=tuple(collision), source=urdf)
        return _fit(obj, self.config.size_fit)

    def weld_pieces(self, pieces: Sequence[trimesh.Trimesh]) -> trimesh.Trimesh:
        """Merge an object's convex pieces into one surface, as :meth:`load` does.

        A small gap (weld_gap_m / 5) first, since the surface grows by the gap used, which matters
        for the mass of thin-walled blobs; the full gap only where it joins bodies the small one
        leaves apart.

        Raises:
            ValueError: no pieces, or the boolean engine failed.
        """
        gap = float(self.config.weld_gap_m)
        surface = weld_convex_pieces(pieces, gap / 5)
        if surface.body_count > 1 and gap > 0:
            wider = weld_convex_pieces(pieces, gap)
            if wider.body_count < surface.body_count:
                surface = wider
        return surface

    def _list_names(self) -> list[str]:
        if not self.root.is_dir():
            raise FileNotFoundError(
                f"random_urdfs folder {self.root} does not exist (set objects.data_root to the "
                "folder holding NNN/NNN.urdf)"
            )
        found = {
            int(d.name): d.name
            for d in self.root.iterdir()
            if d.is_dir() and d.name.isdigit() and (d / f"{d.name}.urdf").is_file()
        }
        if self.config.ids is None:
            names = [found[i] for i in sorted(found)]
        else:
            missing = [i for i in self.config.ids if i not in found]
            if missing:
                raise FileNotFoundError(
                    f"random_urdfs ids {missing} have no NNN/NNN.urdf under {self.root} "
                    f"({len(found)} objects there)"
                )
            names = [found[i] for i in self.config.ids]
        return _window(names, self.config.start, self.config.limit)


def _placed_pieces(refs: Sequence[MeshRef], name: str) -> list[trimesh.Trimesh]:
    pieces: list[trimesh.Trimesh] = []
    for ref in refs:
        raw = load_pieces(ref.path, name)
        for piece in raw:
            check_finite(piece.vertices, name, ref.path.name)
        pieces.extend(place(p, ref) for p in raw)
    return pieces


# --------------------------------------------------------------------------------------------
# a folder of meshes (YCB or your own)


@frozen_config(ObjectSetError, prefix="mesh_folder ", coerce=True)
class MeshFolderConfig:
    """A folder of meshes laid out as ``meshes/NAME.obj`` (+ optional ``collision/NAME.obj``).

    Attributes:
        root: the folder (absolute, or relative to the working directory).
        limit: keep at most this many (sorted by name); None keeps all.
        scale: multiplies every vertex; 0.001 for meshes in millimetres.
        union_bodies: unite overlapping bodies of a planning mesh made of concatenated pieces
            (removes faces inside the solid; disjoint bodies are kept as they are).
        size_fit: rescale each object to fit the gripper (:class:`SizeFitConfig`); None (the
            default) keeps real sizes such as YCB's.
    """

    root: str
    limit: int | None = checked(None, ge=0)
    scale: float = checked(1.0, gt=0)
    union_bodies: bool = True
    size_fit: SizeFitConfig | None = field(default=None, metadata=spec())

    def __post_init__(self) -> None:
        if not isinstance(self.root, (str, os.PathLike)) or str(self.root) in ("", "???"):
            raise ObjectSetError(
                "objects.root is not set: objects=mesh_folder needs the folder of meshes, "
                "objects.root=/path/to/folder (holding meshes/NAME.obj)"
            )

    def object_set(self) -> MeshFolderObjectSet:
        """The object set of this folder (conf/objects/mesh_folder.yaml)."""
        return MeshFolderObjectSet(self)


class MeshFolderObjectSet:
    """Objects from a folder of mesh files (e.g. a YCB copy).

    Layout::

        ROOT/meshes/NAME.obj      one watertight surface per object, in metres (after ``scale``)
        ROOT/collision/NAME.obj   optional convex decomposition, one ``o`` group per convex piece

    Other formats (.stl, .ply, .off, .glb) work for both; a collision file that is not an OBJ is
    split into face-connected bodies. Each collision piece is replaced by its convex hull (what
    PyBullet does for dynamic mesh shapes). Object names are the file stems.
    """

    def __init__(self, config: MeshFolderConfig) -> None:
        self.config = config
        self.root = Path(config.root).expanduser()
        self._files: dict[str, Path] | None = None

    def __repr__(self) -> str:
        return f"MeshFolderObjectSet(root={str(self.root)!r}, config={self.config!r})"

    def names(self) -> list[str]:
        """File stems under ``meshes/``, sorted, then ``limit``.

        Raises:
            FileNotFoundError: the root or its ``meshes/`` folder does not exist.
            ObjectSetError: two mesh files share a name.
        """
        return list(self._listing())

    def load(self, name: str) -> ObjectMesh:
        """The object ``name``: scaled, bodies united if asked, collision pieces, size-fitted."""
        files = self._listing()
        if name not in files:
            raise FileNotFoundError(f"mesh folder {self.root} has no object {name!r}")
        path = files[name]
        scale = float(self.config.scale)
        surface = load_surface(path, name)
        check_finite(surface.vertices, name, path.name)
        if scale != 1.0:
            surface.apply_scale(scale)
        surface = prepare_mesh(surface, name)
        if self.config.union_bodies and surface.body_count > 1:
            try:
                united = union_bodies(surface)
            except (ValueError, RuntimeError) as err:  # the boolean engine's failures
                raise InvalidMeshError(
                    name, f"uniting {surface.body_count} bodies failed: {err}"
                ) from err
            surface = prepare_mesh(united, name)
        collision: list = []
        collision_path = _find_mesh(self.root / "collision", name)
        if collision_path is not None:
            pieces = load_pieces(collision_path, name)
            for piece in pieces:
                check_finite(piece.vertices, name, collision_path.name)
                if scale != 1.0:
                    piece.apply_scale(scale)
            collision = convex_pieces(pieces)
        obj = ObjectMesh(name=name, mesh=surface, collision_pieces=tuple(collision), source=path)
        return _fit(obj, self.config.size_fit)

    def _listing(self) -> dict[str, Path]:
        if self._files is None:
            meshes = self.root / "meshes"
            if not self.root.is_dir():
                raise FileNotFoundError(
                    f"mesh folder objects.root={self.root} does not exist"
                    + (" (it is a file)" if self.root.exists() else "")
                )
            if not meshes.is_dir():
                raise FileNotFoundError(
                    f"mesh folder {self.root} has no meshes/ subfolder (expected "
                    f"{meshes}/NAME.obj, optional {self.root / 'collision'}/NAME.obj)"
                )
            files: dict[str, Path] = {}
            for path in sorted(meshes.iterdir()):
                if not (path.is_file() and path.suffix.lower() in MESH_SUFFIXES):
                    continue
                if path.stem in files:
                    raise ObjectSetError(
                        f"two meshes named {path.stem!r} in {meshes}: {files[path.stem].name}, "
                        f"{path.name}"
                    )
                files[path.stem] = path
            if not files:
                raise ObjectSetError(
                    f"{meshes} holds no mesh files ({', '.join(sorted(MESH_SUFFIXES))}): "
                    "nothing to load; put one NAME.obj per object there"
                )
            names = _window(sorted(files), 0, self.config.limit)
            self._files = {n: files[n] for n in names}
        return self._files


def _fit(obj: ObjectMesh, size_fit: SizeFitConfig | None) -> ObjectMesh:
    if size_fit is None:
        return obj
    fitted = fit_to_gripper(obj, size_fit)
    # the scaled surface must still pass the checks (a longest side within [5 mm, 1 m])
    validate_mesh(fitted.mesh, obj.name)
    return fitted


def _find_mesh(folder: Path, name: str) -> Path | None:
    for suffix in MESH_SUFFIXES:
        for candidate in (folder / f"{name}{suffix}", folder / f"{name}{suffix.upper()}"):
            if candidate.is_file():
                return candidate
    return None


def _window(names: list[str], start: int, limit: int | None) -> list[str]:
    start = int(start)
    return names[start:] if limit is None else names[start : start + int(limit)]


# --------------------------------------------------------------------------------------------
# factory and batch loading


@runtime_checkable
class ObjectSetConfig(Protocol):
    """The settings of an object set: what an ``objects`` node (conf/objects/*.yaml) builds
    through its ``_target_`` (a frozen dataclass, so it pickles into workers). A new object set
    is its settings class with this method, the set class, and one YAML file.
    """

    def object_set(self) -> ObjectSet:
        """The object set these settings choose."""
        ...


#: Object sets recorded by datasets made before ``objects`` nodes named their class
#: (``kind: random_urdfs`` in ``_done/settings.json``): read, never written.
_RECORDED_KINDS: dict[str, str] = {
    "random_urdfs": "graspnet2.objects.RandomUrdfsConfig",
    "mesh_folder": "graspnet2.objects.MeshFolderConfig",
}


def object_set_from_record(record: dict[str, Any]) -> ObjectSet:
    """The object set of an ``objects`` node as a dataset recorded it (plain values: its
    ``_target_``, a settings class of :mod:`graspnet2.objects`, and that class's fields).

    Raises:
        ObjectSetError: no or a foreign ``_target_``, an unknown field, or an invalid value.
    """
    values = dict(record)
    target = values.pop("_target_", None) or _RECORDED_KINDS.get(str(values.pop("kind", None)))
    module, _, name = str(target).rpartition(".")
    cls = getattr(importlib.import_module("graspnet2.objects"), name, None)
    if module != "graspnet2.objects" or not (
        isinstance(cls, type) and is_dataclass(cls) and hasattr(cls, "object_set")
    ):
        raise ObjectSetError(
            f"objects._target_={target!r} is not an object-set settings class of "
            "graspnet2.objects (RandomUrdfsConfig, MeshFolderConfig)"
        )
    accepted = [f.name for f in fields(cls)]
    unknown = sorted(set(values) - set(accepted))
    if unknown:
        raise ObjectSetError(f"{name} has no field(s) {unknown}; accepted: {', '.join(accepted)}")
    try:
        config: Any = cls(**values)
    except TypeError as err:  # a required field is missing
        raise ObjectSetError(f"{name}: {err}") from err
    return config.object_set()


def load_valid_objects(
    object_set: ObjectSet, names: Iterable[str] | None = None
) -> tuple[list[ObjectMesh], list[tuple[str, str]]]:
    """Load objects, skipping the unusable ones: one bad object never stops a run.

    Args:
        object_set: where the objects come from.
        names: which to load, in this order; None loads ``object_set.names()``.

    Returns:
        (valid objects in order, [(name, reason), ...] for the rejected ones). Each rejection is
        logged as a warning, and a summary line at info level.
    """
    names = object_set.names() if names is None else list(names)
    valid: list[ObjectMesh] = []
    rejects: list[tuple[str, str]] = []
    for name in names:
        try:
            valid.append(object_set.load(name))
        except InvalidMeshError as err:
            rejects.append((name, err.reason))
        except OSError as err:  # missing or unreadable files
            rejects.append((name, f"{type(err).__name__}: {err}"))
        else:
            continue
        log.warning("rejecting object %s: %s", name, rejects[-1][1])
    log.info("loaded %d of %d objects (%d rejected)", len(valid), len(names), len(rejects))
    return valid, rejects
