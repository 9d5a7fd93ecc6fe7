"""The validated object mesh used by planning and simulation, and the checks and repairs behind it.

All lengths are metres; the object frame is the frame of the file the mesh came from (after the
object set's scale and, for URDFs, the visual origin).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import field
from functools import cached_property
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import QhullError

from graspnet2.objects.errors import InvalidMeshError
from graspnet2.validation import frozen_config, spec

log = logging.getLogger(__name__)

#: Plausible longest side of a graspable object, metres.
MIN_LONGEST_SIDE_M = 0.005
MAX_LONGEST_SIDE_M = 1.0
#: Below these a watertight surface is treated as degenerate (m^2, m^3).
_MIN_AREA_M2 = 1e-10
_MIN_VOLUME_M3 = 1e-12
#: Directions of an octahedron: the Minkowski sum of a convex piece with it moves every face
#: outward by between gap/sqrt(3) and gap (the support function of the octahedron).
_OCTAHEDRON = np.vstack([np.eye(3), -np.eye(3)])


@frozen_config(InvalidMeshError, coerce=True, eq=False)
class ObjectMesh:
    """One object ready for grasp planning and simulation (metres, object frame = file frame).

    Construction validates ``mesh`` (see :func:`validate_mesh`); the derived quantities are computed
    once, on first use. Treat ``mesh`` as read-only: the cached properties are not recomputed.

    Attributes:
        name: the object's name in its object set (e.g. "000", "003_cracker_box").
        mesh: one watertight, outward-wound triangle surface (it may have several disjoint bodies);
            used for grasp sampling, contacts and Ferrari-Canny.
        collision_pieces: convex pieces for PyBullet dynamic bodies, in the same frame; may be empty
            (the simulator then has to decompose or hull ``mesh`` itself).
        source: the file the object was read from.
        scale: the factor applied at load time on top of the file's (and URDF's) own scale to
            fit the gripper (:mod:`graspnet2.objects.size_fit`); 1.0 when sizes are kept.
    """

    name: str
    mesh: trimesh.Trimesh
    collision_pieces: tuple[trimesh.Trimesh, ...] = field(default=(), metadata=spec())
    source: Path = Path()
    scale: float = 1.0

    def __post_init__(self) -> None:
        validate_mesh(self.mesh, self.name)

    @cached_property
    def volume_m3(self) -> float:
        """Enclosed volume, m^3."""
        return float(self.mesh.volume)

    @cached_property
    def center_of_mass(self) -> np.ndarray:
        """(3,) centre of mass of the solid at uniform density, object frame, metres."""
        return np.array(self.mesh.center_mass, dtype=np.float64)

    @cached_property
    def extents_m(self) -> np.ndarray:
        """(3,) axis-aligned bounding-box side lengths in the object frame, metres."""
        return np.array(self.mesh.extents, dtype=np.float64)

    @cached_property
    def obb_extents_m(self) -> np.ndarray:
        """(3,) side lengths of the minimum-volume oriented bounding box, ascending, metres."""
        extents = self.mesh.bounding_box_oriented.primitive.extents
        return np.sort(np.array(extents, dtype=np.float64))

    @cached_property
    def min_width_m(self) -> float:
        """Smallest caliper width over the convex hull's face normals and the OBB axes, metres.

        An upper bound on the true minimum width (edge-edge directions are not searched) that is
        never larger than the smallest OBB side.
        """
        return min(float(self.obb_extents_m[0]), _face_normal_min_width(self.mesh))

    @cached_property
    def max_vertex_distance_from_com_m(self) -> float:
        """Largest distance from the centre of mass to a vertex, metres."""
        return float(np.linalg.norm(self.mesh.vertices - self.center_of_mass, axis=1).max())

    @property
    def torque_scale(self) -> float:
        """Ferrari-Canny torque scale 1 / max_vertex_distance_from_com_m, 1/m."""
        return 1.0 / self.max_vertex_distance_from_com_m

    @cached_property
    def body_count(self) -> int:
        """Number of disjoint closed bodies in ``mesh`` (1 for almost every object)."""
        return int(self.mesh.body_count)

    def mass_kg(self, density_kg_m3: float = 500.0) -> float:
        """Mass at uniform density; the paper uses 0.5 g/cm^3 = 500 kg/m^3."""
        return self.volume_m3 * float(density_kg_m3)

    def inertia_kg_m2(self, density_kg_m3: float = 500.0) -> np.ndarray:
        """(3, 3) inertia tensor about the centre of mass, object-frame axes, kg m^2."""
        return np.asarray(self.mesh.moment_inertia) * (float(density_kg_m3) / self.mesh.density)


def validate_mesh(mesh: trimesh.Trimesh, name: str) -> None:
    """Check that ``mesh`` is usable as an object surface; it is not modified.

    Run :func:`repair_mesh` first (or use :func:`prepare_mesh`): the watertightness and winding
    checks are meant to see the mesh after vertex merging and normal fixing.

    Args:
        mesh: the candidate surface, metres.
        name: the object's name, used in the error message.

    Raises:
        InvalidMeshError: the mesh is empty, has NaN/inf vertices, is degenerate (zero area or
            volume), has an implausible size (longest side outside [5 mm, 1 m], with a units hint),
            is not watertight, has inconsistent winding or is inside out (negative volume).
    """
    vertices = np.asarray(mesh.vertices)
    faces = np.asarray(mesh.faces)
    if len(faces) == 0 or len(vertices) == 0:
        raise InvalidMeshError(name, f"empty mesh: {len(vertices)} vertices, {len(faces)} faces")
    check_finite(vertices, name)
    area = float(mesh.area)
    if not area > _MIN_AREA_M2:
        raise InvalidMeshError(name, f"degenerate mesh: surface area {area:.3g} m^2")
    longest = float(np.ptp(vertices, axis=0).max())
    if not MIN_LONGEST_SIDE_M <= longest <= MAX_LONGEST_SIDE_M:
        raise InvalidMeshError(name, _size_reason(longest))
    boundary, non_manifold = _open_edge_counts(mesh)
    if boundary or non_manifold:
        raise InvalidMeshError(
            name,
            f"not watertight after merge_vertices/fix_normals: {boundary} boundary edges, "
            f"{non_manifold} edges shared by more than two faces",
        )
    if not mesh.is_winding_consistent:
        raise InvalidMeshError(name, "inconsistent face winding (neighbouring faces disagree)")
    volume = float(mesh.volume)
    if abs(volume) < _MIN_VOLUME_M3:
        raise InvalidMeshError(name, f"degenerate mesh: enclosed volume {volume:.3g} m^3")
    if volume < 0:
        raise InvalidMeshError(
            name, f"inverted winding: negative volume {volume:.3g} m^3 (repair_mesh inverts it)"
        )


def check_finite(vertices: np.ndarray, name: str, where: str = "") -> None:
    """Raise :class:`InvalidMeshError` if any of the (N, 3) ``vertices`` is NaN or infinite.

    Args:
        vertices: (N, 3) vertex positions.
        name: the object's name, for the message.
        where: optional file name added to the message.
    """
    bad = np.asarray(~np.isfinite(np.asarray(vertices, dtype=np.float64)).all(axis=1))
    if bad.any():
        suffix = f" in {where}" if where else ""
        raise InvalidMeshError(
            name, f"{int(bad.sum())} of {len(bad)} vertices are NaN or infinite{suffix}"
        )


def repair_mesh(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Return a repaired copy with consistent outward winding (inside-out bodies inverted).

    A mesh that is not watertight first gets its vertices merged (ignoring UV and normal seams,
    which split vertices in many OBJ exports) and its collapsed and duplicate faces removed. A
    watertight mesh keeps its vertices: merging the near-coincident vertices of a boolean result
    can itself open it. Meshes with non-finite vertices are returned unchanged (as a copy) for
    validation to reject.
    """
    out = mesh.copy()
    if len(out.faces) == 0 or not np.isfinite(out.vertices).all():
        return out
    if not (out.is_watertight and out.is_winding_consistent):
        out.merge_vertices(merge_tex=True, merge_norm=True)
        f = np.asarray(out.faces)
        out.update_faces((f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2]))
        out.update_faces(out.unique_faces())
        out.remove_unreferenced_vertices()
        if len(out.faces) == 0:
            return out
    trimesh.repair.fix_normals(out, multibody=True)
    if out.is_watertight and out.volume < 0:
        out.invert()
    return out


def prepare_mesh(mesh: trimesh.Trimesh, name: str) -> trimesh.Trimesh:
    """:func:`repair_mesh` then :func:`validate_mesh`; returns the repaired copy.

    Raises:
        InvalidMeshError: the repaired mesh is still unusable.
    """
    repaired = repair_mesh(mesh)
    validate_mesh(repaired, name)
    return repaired


def convex_pieces(pieces: Sequence[trimesh.Trimesh]) -> list[trimesh.Trimesh]:
    """Convex hull of each piece (what PyBullet uses for a dynamic mesh shape anyway).

    Pieces that have no volume (fewer than 4 points, flat) are dropped with a debug message.
    """
    hulls = []
    for piece in pieces:
        try:
            hull = trimesh.convex.convex_hull(np.asarray(piece.vertices))
        except (QhullError, ValueError) as err:
            log.debug("dropping a flat convex piece (%d vertices): %s", len(piece.vertices), err)
            continue
        if hull.is_volume and hull.volume > _MIN_VOLUME_M3:
            hulls.append(hull)
    return hulls


def weld_convex_pieces(pieces: Sequence[trimesh.Trimesh], gap_m: float) -> trimesh.Trimesh:
    """Merge touching convex pieces into one closed surface without internal faces.

    The pieces of a convex decomposition (pybullet's random_urdfs, V-HACD) touch along faces but
    are separated by gaps of a few micrometres, so a plain boolean union keeps them as separate
    bodies whose touching faces lie inside the solid. Each piece is first grown by the Minkowski sum
    with an octahedron of radius ``gap_m`` (faces move outward by gap/sqrt(3) to gap), then all are
    united with the manifold engine.

    Args:
        pieces: convex, closed pieces in one frame, metres.
        gap_m: gaps up to about this size are closed; the surface grows by at most this much.

    Returns:
        The united surface (several bodies only where pieces are really apart).

    Raises:
        ValueError: no pieces, or the boolean engine failed.
    """
    if not pieces:
        raise ValueError("no convex pieces to weld")
    if gap_m > 0:
        grown = [
            trimesh.convex.convex_hull(
                (np.asarray(p.vertices)[:, None, :] + gap_m * _OCTAHEDRON[None]).reshape(-1, 3)
            )
            for p in pieces
        ]
    else:
        grown = list(pieces)
    if len(grown) == 1:
        return grown[0]
    return trimesh.boolean.union(grown, engine="manifold")


def union_bodies(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Unite the disjoint face-connected bodies of ``mesh`` where they overlap.

    A mesh made by concatenating overlapping closed pieces is "watertight" but has surfaces inside
    its solid; the union removes them. Returns ``mesh`` unchanged when it has one body or when a
    body is not a closed volume (validation then reports the problem).
    """
    if mesh.body_count <= 1:
        return mesh
    bodies = mesh.split(only_watertight=False)
    if len(bodies) <= 1 or not all(b.is_volume for b in bodies):
        return mesh
    return trimesh.boolean.union(bodies, engine="manifold")


def wider_than_opening(obj: ObjectMesh, max_opening_m: float, *, measure: str = "obb") -> bool:
    """Whether ``obj`` is wider than a gripper opening along every axis (so it cannot be pinched).

    Args:
        obj: the object.
        max_opening_m: the gripper's largest finger separation, metres.
        measure: "obb" compares the smallest oriented-bounding-box side; "min_width" the smallest
            caliper width (:attr:`ObjectMesh.min_width_m`), which is never larger.

    Raises:
        ValueError: unknown ``measure``.
    """
    if measure == "obb":
        width = float(obj.obb_extents_m[0])
    elif measure == "min_width":
        width = obj.min_width_m
    else:
        raise ValueError(f"unknown measure {measure!r}; use 'obb' or 'min_width'")
    return width > max_opening_m


def fraction_wider_than_opening(
    objects: Sequence[ObjectMesh], max_opening_m: float, *, measure: str = "obb"
) -> float:
    """Fraction of ``objects`` wider than ``max_opening_m`` on every axis (see
    :func:`wider_than_opening`); NaN for an empty sequence.
    """
    if not objects:
        return float("nan")
    return float(np.mean([wider_than_opening(o, max_opening_m, measure=measure) for o in objects]))


def _face_normal_min_width(mesh: trimesh.Trimesh) -> float:
    hull = mesh.convex_hull
    normals = np.unique(np.round(np.asarray(hull.face_normals), 9), axis=0)
    projections = np.asarray(hull.vertices) @ normals.T
    return float((projections.max(axis=0) - projections.min(axis=0)).min())


def _open_edge_counts(mesh: trimesh.Trimesh) -> tuple[int, int]:
    """(edges used by one face, edges used by more than two faces)."""
    edges = np.asarray(mesh.edges_sorted, dtype=np.int64)
    _, counts = np.unique(edges[:, 0] * (int(edges.max()) + 1) + edges[:, 1], return_counts=True)
    return int((counts == 1).sum()), int((counts > 2).sum())


def _size_reason(longest_m: float) -> str:
    if longest_m > MAX_LONGEST_SIDE_M:
        for factor, unit in ((0.001, "millimetres"), (0.01, "centimetres")):
            if 0.01 <= longest_m * factor <= MAX_LONGEST_SIDE_M:
                return (
                    f"longest side {longest_m:.3g} m: looks like {unit} read as metres; "
                    f"rescale by {factor:g} or set the object set's scale"
                )
        return (
            f"longest side {longest_m:.3g} m is above {MAX_LONGEST_SIDE_M:g} m: check the units "
            "or set the object set's scale"
        )
    return (
        f"longest side {longest_m * 1e3:.3g} mm is below {MIN_LONGEST_SIDE_M * 1e3:g} mm: "
        "check the units or the object set's scale (applied twice?)"
    )
