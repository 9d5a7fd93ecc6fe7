"""Jaw closing by ray casting: where the finger pads first touch the mesh.

Each finger pad is sampled by a small grid of rays (along the finger length and width) cast
from the open finger's inner face towards the other finger along +-r. The pad's contact is
the centroid of the rays that hit first, within ``pad_tolerance_m`` (the patch the closing pad
touches first; a single ray on a curved surface, the centre of the face-to-face patch on a flat
one). With ``pad_contacts`` on, every ray of that patch is a contact of its own, which models
the pad as a patch rather than a point (an option for the score label).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from graspnet2.geometry.grasp import GraspBatch
from graspnet2.geometry.gripper import GripperSpec


@dataclass(frozen=True)
class ContactConfig:
    """How finger pads are sampled.

    Attributes:
        rays_along_length: rays along the finger length (approach axis).
        rays_along_width: rays across the finger width.
        pad_contacts: keep every ray of the first-touch patch as its own contact.
        pad_tolerance_m: rays hitting within this distance of the first hit form the patch.
    """

    rays_along_length: int = 3
    rays_along_width: int = 3
    pad_contacts: bool = False
    pad_tolerance_m: float = 0.0005

    def __post_init__(self) -> None:
        if self.rays_along_length < 1 or self.rays_along_width < 1:
            raise ValueError("ContactConfig needs at least one ray along each pad axis")

    @property
    def rays_per_pad(self) -> int:
        return self.rays_along_length * self.rays_along_width


@dataclass(frozen=True)
class JawContacts:
    """Contacts of K closing grasps.

    Attributes:
        points: (K, C, 3) contact points, metres; C = 2 (one per finger) or, with pad
            contacts, 2 x rays per pad (unused slots repeat the pad's first contact, which
            does not change a convex hull).
        normals: (K, C, 3) outward unit surface normals at the contacts.
        width: (K,) distance between the pads once closed, metres.
        valid: (K,) both pads touch the object from outside.
    """

    points: np.ndarray
    normals: np.ndarray
    width: np.ndarray
    valid: np.ndarray


def _pad_offsets(gripper: GripperSpec, config: ContactConfig) -> np.ndarray:
    """(P, 2) (y, z) grasp-frame offsets of the pad rays."""
    L, w = gripper.finger_length_m, gripper.finger_width_m
    z = -L * (np.arange(config.rays_along_length) + 0.5) / config.rays_along_length
    y = w * ((np.arange(config.rays_along_width) + 0.5) / config.rays_along_width - 0.5)
    yy, zz = np.meshgrid(y, z, indexing="ij")
    return np.stack([yy.ravel(), zz.ravel()], axis=1)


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
    offsets = _pad_offsets(gripper, config)
    P = len(offsets)
    w = gripper.max_opening_m
    T = grasps.poses()
    x, y, z, o = T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3]
    # origins (K, 2, P, 3): finger 0 at +w/2 casting along -x, finger 1 at -w/2 along +x.
    side = np.array([1.0, -1.0])
    base = o[:, None, None, :] + offsets[None, None, :, 0:1] * y[:, None, None, :]
    base = base + offsets[None, None, :, 1:2] * z[:, None, None, :]
    origins = base + (0.5 * w * side)[None, :, None, None] * x[:, None, None, :]
    directions = np.broadcast_to((-side)[None, :, None, None] * x[:, None, None, :], origins.shape)
    flat_o = origins.reshape(-1, 3)
    flat_d = np.ascontiguousarray(directions.reshape(-1, 3))

    dist = np.full(len(flat_o), np.inf)
    hit_point = np.zeros((len(flat_o), 3))
    hit_normal = np.zeros((len(flat_o), 3))
    entering = np.ones(len(flat_o), dtype=bool)
    if K:
        tri, ray, loc = mesh.ray.intersects_id(
            flat_o, flat_d, multiple_hits=False, return_locations=True
        )
        travel = np.einsum("ij,ij->i", loc - flat_o[ray], flat_d[ray])
        within = travel <= w + 1e-9
        tri, ray, loc, travel = tri[within], ray[within], loc[within], travel[within]
        dist[ray] = travel
        hit_point[ray] = loc
        hit_normal[ray] = mesh.face_normals[tri]
        entering[ray] = np.einsum("ij,ij->i", hit_normal[ray], flat_d[ray]) < 0.0

    dist = dist.reshape(K, 2, P)
    hit_point = hit_point.reshape(K, 2, P, 3)
    hit_normal = hit_normal.reshape(K, 2, P, 3)
    entering = entering.reshape(K, 2, P)
    first = np.argmin(dist, axis=2)  # (K, 2)
    first_dist = np.take_along_axis(dist, first[..., None], axis=2)[..., 0]
    first_entering = np.take_along_axis(entering, first[..., None], axis=2)[..., 0]
    width = w - first_dist.sum(axis=1)
    valid = np.all(np.isfinite(first_dist), axis=1) & np.all(first_entering, axis=1) & (width > 0)
    # A ray that starts inside the solid (exit hit) means the pad overlaps the object: reject.
    valid &= ~np.any(np.isfinite(dist) & ~entering, axis=(1, 2))

    # Rays touching within the tolerance of the first touch form the contact patch (a flat pad
    # on a flat face touches everywhere at once). Its centroid is the pad's contact point: picking
    # one of the tied rays instead would tilt the contact line at random and break antipodality.
    touching = np.isfinite(dist) & (dist <= first_dist[..., None] + config.pad_tolerance_m)
    count = np.maximum(touching.sum(axis=2), 1)[..., None]
    patch_point = (hit_point * touching[..., None]).sum(axis=2) / count
    patch_normal = (hit_normal * touching[..., None]).sum(axis=2)
    patch_normal /= np.maximum(np.linalg.norm(patch_normal, axis=-1, keepdims=True), 1e-12)
    if config.pad_contacts:
        points = np.where(touching[..., None], hit_point, patch_point[:, :, None, :])
        normals = np.where(touching[..., None], hit_normal, patch_normal[:, :, None, :])
        points = points.reshape(K, 2 * P, 3)
        normals = normals.reshape(K, 2 * P, 3)
    else:
        points, normals = patch_point, patch_normal
    points = np.where(valid[:, None, None], points, 0.0)
    normals = np.where(valid[:, None, None], normals, 0.0)
    width = np.where(valid, width, 0.0)
    return JawContacts(points=points, normals=normals, width=width, valid=valid)
