"""Jaw closing by ray casting: where the finger pads first touch the mesh.

Each finger pad is sampled by a grid of rays (along the finger length and width) cast from
the open finger's inner face towards the other finger along +-r. Rays that hit within
``pad_tolerance_m`` (the pad's compliance) of the first hit form the patch the closing pad
touches first, and the pad's contact is that patch's centroid, moved back to the first-touch
depth (a face-to-face touch is a patch; picking one of the
tied rays would tilt the contact line at random). Rows are ~2 mm apart, so on a curved
surface the rows within the compliance straddle the first touch and the centroid lands on
the widest point (a cylinder at its equator: a single nearest row would tilt the contact
normal by several degrees and skew Ferrari-Canny). With ``pad_contacts`` on,
every ray of the patch is a contact of its own (an option for the score label).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from graspnet2.geometry.grasp import GraspBatch
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.validation import checked, frozen_config

_CHUNK_GRASPS = 4096  # bounds the ray arrays' memory


@frozen_config(ValueError, prefix="ContactConfig.")
class ContactConfig:
    """How finger pads are sampled.

    Attributes:
        rays_along_length: rays along the finger length (approach axis); ~2 mm apart by
            default, so that the rows within the compliance of a curved surface's first touch
            straddle it symmetrically and their centroid sits on the widest point.
        rays_along_width: rays across the finger width.
        pad_contacts: keep every ray of the first-touch patch as its own contact.
        pad_tolerance_m: rays hitting within this distance of the first hit form the patch:
            the pad's compliance. Rigid pads (0) on a face a few degrees off parallel touch
            at opposite pad corners, a diagonal contact line that fails force closure where
            a real pad settles flat; 0.5 mm of compliance models that.
    """

    rays_along_length: int = checked(24, ge=1)
    rays_along_width: int = checked(3, ge=1)
    pad_contacts: bool = False
    pad_tolerance_m: float = 0.0005

    @property
    def max_rays_per_pad(self) -> int:
        """The most contact rays one finger pad casts: its length rows times its width columns."""
        return self.rays_along_width * self.rays_along_length


@dataclass(frozen=True)
class JawContacts:
    """Contacts of K closing grasps.

    Attributes:
        points: (K, C, 3) contact points, metres; C = 2 (one per finger) or, with pad
            contacts, 2 x ``max_rays_per_pad`` (unused slots repeat the pad's contact, which
            does not change a convex hull).
        normals: (K, C, 3) outward unit surface normals at the contacts.
        width: (K,) distance between the pads once closed, metres.
        valid: (K,) both pads touch the object from outside.
    """

    points: np.ndarray
    normals: np.ndarray
    width: np.ndarray
    valid: np.ndarray


@dataclass(frozen=True)
class _Hits:
    """Ray hits of a (K, 2, P) ray grid: distances travelled (inf: no hit), points, normals."""

    dist: np.ndarray
    point: np.ndarray
    normal: np.ndarray
    exiting: np.ndarray  # the ray started inside the solid
    direction: np.ndarray  # (K, 2, 3) closing direction of each pad

    def patch(self, tolerance: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per pad: first-hit distance (K, 2), touching mask (K, 2, P), centroid, normal."""
        first = self.dist.min(axis=2)
        touching = np.isfinite(self.dist) & (self.dist <= first[..., None] + tolerance)
        count = np.maximum(touching.sum(axis=2), 1)[..., None]
        centroid = (self.point * touching[..., None]).sum(axis=2) / count
        # Move the centroid back along the closing direction to the first-touch depth: on a
        # curved patch the mean hit lies slightly inside the solid, which would shrink the width.
        mean_travel = np.where(touching, self.dist, 0.0).sum(axis=2) / count[..., 0]
        shift = np.where(np.isfinite(first), mean_travel - first, 0.0)  # pads touching nothing
        centroid -= shift[..., None] * self.direction
        normal = (self.normal * touching[..., None]).sum(axis=2)
        normal /= np.maximum(np.linalg.norm(normal, axis=-1, keepdims=True), 1e-12)
        return first, touching, centroid, normal


def _first_hits(
    mesh: trimesh.Trimesh, origins: np.ndarray, directions: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First hit of each ray: (triangle, ray index, location), as trimesh's ``intersects_id``
    with ``multiple_hits=False, return_locations=True`` gives them.

    With Embree, the same scene query and float64 plane-line step as trimesh's, without its
    multi-hit bookkeeping and copies: measured 2x faster closing on millions of pad rays
    (bench/single_object.py), the hits identical.
    """
    scene = getattr(mesh.ray, "_scene", None) if trimesh.ray.has_embree else None
    if scene is None:  # rtree backend: trimesh's own path
        return mesh.ray.intersects_id(
            origins, directions, multiple_hits=False, return_locations=True
        )
    directions = trimesh.util.unitize(directions)
    query = scene.run(origins, directions)
    ray = np.flatnonzero(query != -1)
    tri = query[ray]
    normal = mesh.face_normals[tri]
    d, o = directions[ray], origins[ray]
    # trimesh.intersections.planes_lines: the same arithmetic, so the same bits
    projection_ori = trimesh.util.diagonal_dot(mesh.vertices[mesh.faces[tri, 0]] - o, normal)
    projection_dir = trimesh.util.diagonal_dot(d, normal)
    valid = np.abs(projection_dir) > 1e-5  # near-parallel: trimesh drops these hits
    distance = projection_ori[valid] / projection_dir[valid]
    location = d[valid] * distance[:, None]
    location += o[valid]
    return tri[valid], ray[valid], location


def _cast(mesh: trimesh.Trimesh, T: np.ndarray, offsets_yz: np.ndarray, opening: float) -> _Hits:
    """Cast the pad rays of K grasps.

    Args:
        mesh: the object surface.
        T: (K, 4, 4) grasp poses.
        offsets_yz: (K, 2, P, 2) grasp-frame (y, z) ray offsets per pad.
        opening: distance between the open inner finger faces.
    """
    K, _, P, _ = offsets_yz.shape
    x, y, z, o = (
        T[:, None, None, :3, 0],
        T[:, None, None, :3, 1],
        T[:, None, None, :3, 2],
        T[:, None, None, :3, 3],
    )
    side = np.array([1.0, -1.0])[None, :, None, None]  # finger 0 at +w/2 casting along -x
    origins = o + offsets_yz[..., 0:1] * y + offsets_yz[..., 1:2] * z + 0.5 * opening * side * x
    directions = np.broadcast_to(-side * x, origins.shape)
    flat_o = origins.reshape(-1, 3)
    flat_d = np.ascontiguousarray(directions.reshape(-1, 3))
    n = len(flat_o)
    dist = np.full(n, np.inf)
    point = np.zeros((n, 3))
    normal = np.zeros((n, 3))
    exiting = np.zeros(n, dtype=bool)
    if n:
        tri, ray, loc = _first_hits(mesh, flat_o, flat_d)
        travel = np.einsum("ij,ij->i", loc - flat_o[ray], flat_d[ray])
        keep = travel <= opening + 1e-9
        tri, ray, loc, travel = tri[keep], ray[keep], loc[keep], travel[keep]
        dist[ray] = travel
        point[ray] = loc
        normal[ray] = mesh.face_normals[tri]
        exiting[ray] = np.einsum("ij,ij->i", normal[ray], flat_d[ray]) >= 0.0
    return _Hits(
        dist.reshape(K, 2, P),
        point.reshape(K, 2, P, 3),
        normal.reshape(K, 2, P, 3),
        exiting.reshape(K, 2, P),
        directions[:, :, 0],
    )


def _grid(ys: np.ndarray, zs: np.ndarray) -> np.ndarray:
    """(..., len(ys) * Z, 2) offsets from ys (W,) and per-pad zs (..., Z)."""
    W, Z = len(ys), zs.shape[-1]
    yy = np.broadcast_to(ys[:, None], zs.shape[:-1] + (W, Z))
    zz = np.broadcast_to(zs[..., None, :], zs.shape[:-1] + (W, Z))
    return np.stack([yy, zz], axis=-1).reshape(zs.shape[:-1] + (W * Z, 2))


def _close_chunk(
    mesh: trimesh.Trimesh, T: np.ndarray, gripper: GripperSpec, config: ContactConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    K = len(T)
    L, fw, w = gripper.finger_length_m, gripper.finger_width_m, gripper.max_opening_m
    n_len, n_wid = config.rays_along_length, config.rays_along_width
    zs = -L * (np.arange(n_len) + 0.5) / n_len
    ys = fw * ((np.arange(n_wid) + 0.5) / n_wid - 0.5)
    hits = _cast(mesh, T, np.broadcast_to(_grid(ys, zs), (K, 2, n_wid * n_len, 2)), w)
    first, touching, centroid, normal = hits.patch(config.pad_tolerance_m)
    width = w - first.sum(axis=1)
    # A ray that starts inside the solid means the pad overlaps the object: no valid closing.
    exiting = hits.exiting.any(axis=(1, 2))
    valid = np.all(np.isfinite(first), axis=1) & ~exiting & (width > 0)
    if config.pad_contacts:
        points = np.where(touching[..., None], hits.point, centroid[:, :, None, :])
        normals = np.where(touching[..., None], hits.normal, normal[:, :, None, :])
        return points.reshape(K, -1, 3), normals.reshape(K, -1, 3), width, valid
    return centroid, normal, width, valid


def close_jaws(
    mesh: trimesh.Trimesh, grasps: GraspBatch, gripper: GripperSpec, config: ContactConfig
) -> JawContacts:
    """Close the fully open jaws of each grasp onto ``mesh``.

    Args:
        mesh: watertight object surface (same frame as the grasps), metres.
        grasps: K grasps; the fingertips sit at p - d n.
        gripper: gripper geometry (opening, finger length and width).
        config: pad ray sampling.

    Returns:
        The contacts; grasps where a pad touches nothing, or starts inside the object, are
        marked invalid (their contact arrays hold zeros).
    """
    K = len(grasps)
    C = 2 * config.max_rays_per_pad if config.pad_contacts else 2
    points, normals = np.zeros((K, C, 3)), np.zeros((K, C, 3))
    width, valid = np.zeros(K), np.zeros(K, dtype=bool)
    T = grasps.poses()
    for lo in range(0, K, _CHUNK_GRASPS):
        hi = min(K, lo + _CHUNK_GRASPS)
        p, n, wd, v = _close_chunk(mesh, T[lo:hi], gripper, config)
        points[lo:hi, : p.shape[1]] = p
        normals[lo:hi, : n.shape[1]] = n
        if p.shape[1] < C:  # repeat the first contact in unused slots
            points[lo:hi, p.shape[1] :] = p[:, :1]
            normals[lo:hi, n.shape[1] :] = n[:, :1]
        width[lo:hi], valid[lo:hi] = wd, v
    points[~valid] = 0.0
    normals[~valid] = 0.0
    width[~valid] = 0.0
    return JawContacts(points=points, normals=normals, width=width, valid=valid)
