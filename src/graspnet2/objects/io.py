"""Reading mesh files and URDF mesh references into trimesh objects (metres, no validation)."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from graspnet2.objects.errors import InvalidMeshError

#: Mesh file types the object sets look for.
MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off", ".glb", ".gltf")


@dataclass(frozen=True)
class MeshRef:
    """A mesh file placed in a frame: vertices_frame = T_frame_mesh @ (scale * vertices_file).

    Attributes:
        path: the mesh file.
        scale: (3,) per-axis scale applied in the file's frame.
        T_frame_mesh: (4, 4) pose of the scaled mesh in the target frame.
    """

    path: Path
    scale: np.ndarray = field(default_factory=lambda: np.ones(3))
    T_frame_mesh: np.ndarray = field(default_factory=lambda: np.eye(4))

    def same_as(self, other: MeshRef) -> bool:
        """Whether both references give the same geometry (same file, scale and pose)."""
        return (
            self.path.resolve() == other.path.resolve()
            and np.allclose(self.scale, other.scale)
            and np.allclose(self.T_frame_mesh, other.T_frame_mesh)
        )


@dataclass(frozen=True)
class UrdfMeshes:
    """The mesh geometry of a single-link URDF, in the link frame."""

    visual: tuple[MeshRef, ...]
    collision: tuple[MeshRef, ...]


def parse_urdf_meshes(urdf: Path, name: str) -> UrdfMeshes:
    """Read the visual and collision mesh references of a single-link URDF.

    Args:
        urdf: the .urdf file; relative mesh filenames are resolved against its folder.
        name: the object's name, for error messages.

    Raises:
        InvalidMeshError: unreadable XML, several links, a non-mesh geometry, a package:// path, or
            no visual mesh.
    """
    try:
        root = ET.parse(urdf).getroot()
    except (ET.ParseError, OSError) as err:
        raise InvalidMeshError(name, f"cannot read URDF {urdf}: {err}") from err
    links = root.findall("link")
    if len(links) != 1:
        raise InvalidMeshError(name, f"{urdf} has {len(links)} links; only single-link URDFs load")
    link = links[0]
    visual = tuple(_mesh_ref(el, urdf, name) for el in link.findall("visual"))
    collision = tuple(_mesh_ref(el, urdf, name) for el in link.findall("collision"))
    if not visual:
        raise InvalidMeshError(name, f"{urdf} has no <visual> mesh")
    return UrdfMeshes(visual=visual, collision=collision)


def load_surface(path: Path, name: str) -> trimesh.Trimesh:
    """Read a mesh file as one triangle mesh (all groups concatenated), in the file's units.

    Raises:
        InvalidMeshError: the file cannot be read or holds no triangles.
    """
    try:
        loaded = trimesh.load(path, force="mesh", **_load_kwargs(path))
    except Exception as err:  # trimesh raises many types for malformed files
        raise InvalidMeshError(name, f"cannot read {path}: {type(err).__name__}: {err}") from err
    if not isinstance(loaded, trimesh.Trimesh):
        raise InvalidMeshError(name, f"{path} holds no triangle mesh")
    return loaded


def load_pieces(path: Path, name: str) -> list[trimesh.Trimesh]:
    """Read a mesh file as separate pieces, in the file's units, deterministic order.

    OBJ files are split at every ``o`` directive (one convex piece per group in V-HACD output);
    other formats are split into face-connected bodies.

    Raises:
        InvalidMeshError: the file cannot be read or holds no triangles.
    """
    if path.suffix.lower() != ".obj":
        return list(load_surface(path, name).split(only_watertight=False))
    try:
        scene = trimesh.load_scene(
            path, split_objects=True, group_material=False, process=False, **_load_kwargs(path)
        )
    except Exception as err:  # trimesh raises many types for malformed files
        raise InvalidMeshError(name, f"cannot read {path}: {type(err).__name__}: {err}") from err
    pieces = [
        geom.copy()
        for key, geom in sorted(scene.geometry.items(), key=lambda kv: _natural_key(kv[0]))
        if isinstance(geom, trimesh.Trimesh) and len(geom.faces)
    ]
    if not pieces:
        raise InvalidMeshError(name, f"{path} holds no triangle mesh")
    return pieces


def place(mesh: trimesh.Trimesh, ref: MeshRef) -> trimesh.Trimesh:
    """Apply ``ref``'s scale and pose to a copy of ``mesh``."""
    T = np.array(ref.T_frame_mesh, dtype=np.float64) @ np.diag([*np.asarray(ref.scale), 1.0])
    out = mesh.copy()
    if not np.allclose(T, np.eye(4)):
        out.apply_transform(T)
    return out


def _load_kwargs(path: Path) -> dict:
    # Materials and textures are irrelevant for geometry and slow to read.
    return {"skip_materials": True} if path.suffix.lower() == ".obj" else {}


def _natural_key(text: str) -> list:
    return [int(tok) if tok.isdigit() else tok for tok in re.split(r"(\d+)", text)]


def _mesh_ref(element: ET.Element, urdf: Path, name: str) -> MeshRef:
    mesh = element.find("geometry/mesh")
    if mesh is None:
        geom = element.find("geometry")
        kinds = [child.tag for child in geom] if geom is not None else []
        raise InvalidMeshError(
            name, f"{urdf}: <{element.tag}> geometry {kinds} is not a mesh; only meshes load"
        )
    filename = mesh.get("filename", "")
    if "://" in filename:
        raise InvalidMeshError(
            name, f"{urdf}: mesh filename {filename!r} uses a URI; only relative paths load"
        )
    scale = np.array([float(s) for s in mesh.get("scale", "1 1 1").split()], dtype=np.float64)
    if scale.size == 1:
        scale = np.repeat(scale, 3)
    origin = element.find("origin")
    xyz = _floats(origin.get("xyz", "0 0 0")) if origin is not None else np.zeros(3)
    rpy = _floats(origin.get("rpy", "0 0 0")) if origin is not None else np.zeros(3)
    # URDF: fixed-axis roll, pitch, yaw
    T = trimesh.transformations.euler_matrix(rpy[0], rpy[1], rpy[2], axes="sxyz")
    T[:3, 3] = xyz
    return MeshRef(path=urdf.parent / filename, scale=scale, T_frame_mesh=T)


def _floats(text: str) -> np.ndarray:
    return np.array([float(s) for s in text.split()], dtype=np.float64)
