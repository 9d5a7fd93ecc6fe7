"""Collision (python-fcl) and visual (trimesh) models of a GripperSpec, from the same boxes."""

from __future__ import annotations

import fcl
import numpy as np
import trimesh

from graspnet2.geometry.gripper import GripperSpec


def gripper_mesh(gripper: GripperSpec, opening_m: float | None = None) -> trimesh.Trimesh:
    """The gripper boxes as one trimesh in the grasp frame (for visualisation)."""
    parts = [
        trimesh.creation.box(extents=box.extents_m, transform=box.T_grasp_box)
        for box in gripper.boxes(opening_m)
    ]
    mesh = trimesh.util.concatenate(parts)
    assert isinstance(mesh, trimesh.Trimesh)  # boxes concatenate to one mesh
    return mesh


class GripperCollisionModel:
    """python-fcl boxes of a gripper, posed per query.

    fcl objects are mutable (their transform is set per query), so one model is meant to be
    used by one thread at a time.
    """

    def __init__(self, gripper: GripperSpec, opening_m: float | None = None) -> None:
        self.gripper = gripper
        self._boxes = gripper.boxes(opening_m)
        self._objects = [fcl.CollisionObject(fcl.Box(*box.extents_m)) for box in self._boxes]

    def set_pose(self, T_world_grasp: np.ndarray) -> list[fcl.CollisionObject]:
        """Place the boxes for a grasp pose (4, 4) and return the fcl objects."""
        for box, obj in zip(self._boxes, self._objects, strict=True):
            T = T_world_grasp @ box.T_grasp_box
            obj.setTransform(fcl.Transform(T[:3, :3], T[:3, 3]))
        return self._objects

    def collides(self, T_world_grasp: np.ndarray, other: fcl.CollisionObject) -> bool:
        """Whether the gripper at ``T_world_grasp`` intersects ``other``."""
        request = fcl.CollisionRequest()
        for obj in self.set_pose(T_world_grasp):
            if fcl.collide(obj, other, request, fcl.CollisionResult()) > 0:
                return True
        return False


def mesh_collision_object(mesh: trimesh.Trimesh) -> fcl.CollisionObject:
    """A python-fcl BVH collision object of a triangle mesh (identity pose)."""
    bvh = fcl.BVHModel()
    bvh.beginModel(len(mesh.vertices), len(mesh.faces))
    bvh.addSubModel(
        np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int32)
    )
    bvh.endModel()
    return fcl.CollisionObject(bvh, fcl.Transform())
