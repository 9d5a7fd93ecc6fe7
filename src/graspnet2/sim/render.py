"""Depth and segmentation images of a scene (object meshes + the ground plane z = 0).

Three interchangeable backends, picked by :class:`RenderConfig.backend`:

* ``"embree"`` (default): trimesh + embreex ray casting through every pixel centre against the
  very triangles that label the scene, and the ground as the exact plane z = 0. The depth is
  recomputed in float64 from the hit triangle's plane, so deprojected points lie on the mesh
  surfaces to about 1e-9 m, and the segment id comes from the hit triangle.
* ``"tiny"``: pybullet's ER_TINY_RENDERER (software rasteriser).
* ``"egl"``: pybullet's EGL renderer plugin (OpenGL; software GL on a machine without a GPU).

The pybullet backends rasterise the same triangles and a finite ground square; their depth
comes from a non-linear depth buffer. ``bench/render.py`` measures speed and agreement of all
three (docs/simulation.md has the numbers).

Images: depth (H, W) float32 distance along the optical axis in metres, 0 where nothing is seen
(or beyond ``max_depth_m``); segment (H, W) int16: k = index of the object in the scene list,
-1 = ground, -2 = nothing. Camera conventions are those of ``graspnet2.geometry.camera``.
"""

from __future__ import annotations

import importlib.util
import logging
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet
import trimesh
from scipy.spatial.transform import Rotation

from graspnet2.geometry.camera import CameraError, CameraIntrinsics, pixel_rays_cam
from graspnet2.sim._obj import write_obj
from graspnet2.sim.client import direct_client
from graspnet2.sim.errors import RenderError, SimConfigError
from graspnet2.validation import checked, frozen_config

log = logging.getLogger(__name__)

#: Backends of :class:`RenderConfig`.
RENDER_BACKENDS = ("embree", "tiny", "egl")
#: Segment ids of the ground and of pixels that see nothing.
GROUND_ID = -1
NOTHING_ID = -2

#: (mesh in its object frame, (4, 4) T_world_obj) per object, in segment-id order.
SceneMeshes = Sequence[tuple[trimesh.Trimesh, np.ndarray]]


@frozen_config(SimConfigError, coerce=True)
class RenderConfig:
    """Which renderer draws the depth images and its range limits.

    Attributes:
        backend: one of :data:`RENDER_BACKENDS`.
        max_depth_m: pixels farther than this along the optical axis read as nothing (0 depth,
            segment -2), like a sensor's range limit, metres.
        near_m: near clipping plane of the pybullet backends, metres.
        ground_half_size_m: the pybullet backends draw the ground as a square of this half size
            centred on the origin; the embree backend uses the infinite plane.
    """

    backend: str = checked(
        "embree",
        choices=RENDER_BACKENDS,
        message="unknown render backend {value}; choose one of {options}",
    )
    max_depth_m: float = checked(3.0, gt=0)
    near_m: float = checked(0.02, gt=0, lt="max_depth_m")
    ground_half_size_m: float = checked(5.0, gt=0)


@dataclass(frozen=True, eq=False)
class RenderedImage:
    """A rendered view.

    Attributes:
        depth: (H, W) float32 depth along the optical axis, metres; 0 where nothing is seen.
        segment: (H, W) int16: object index k, -1 ground, -2 nothing.
    """

    depth: np.ndarray
    segment: np.ndarray


class SceneRenderer:
    """Renders one fixed scene from any number of cameras; build with :func:`make_renderer`.

    Subclasses hold the backend's state (BVH, pybullet client); use as a context manager or call
    :meth:`close` to release it.
    """

    def __init__(self, scene: SceneMeshes, config: RenderConfig) -> None:
        self.config = config
        self.num_objects = len(scene)

    def render(self, T_world_cam: np.ndarray, intrinsics: CameraIntrinsics) -> RenderedImage:
        """Depth and segment images of the scene seen from ``T_world_cam`` (OpenCV frame).

        Raises:
            CameraError: ``T_world_cam`` is not a finite (4, 4) rigid transform.
        """
        T = _check_pose(T_world_cam)
        depth, segment = self._render(T, intrinsics)
        far = (depth > self.config.max_depth_m) | ~np.isfinite(depth)
        depth[far] = 0.0
        segment[far | (depth <= 0)] = NOTHING_ID
        depth[segment == NOTHING_ID] = 0.0
        return RenderedImage(depth=depth.astype(np.float32), segment=segment.astype(np.int16))

    def _render(
        self, T_world_cam: np.ndarray, intrinsics: CameraIntrinsics
    ) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def close(self) -> None:
        """Release the backend's resources (idempotent)."""

    def __enter__(self) -> SceneRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def make_renderer(scene: SceneMeshes, config: RenderConfig | None = None) -> SceneRenderer:
    """A renderer of ``scene`` (meshes in their object frames with their world poses).

    Args:
        scene: (mesh, T_world_obj) per object; an object's segment id is its position here.
        config: backend and limits; the default config uses the embree backend.

    Raises:
        RenderError: the backend is not available here (no embreex, no EGL plugin).
    """
    config = config or RenderConfig()
    if config.backend == "embree":
        return EmbreeRenderer(scene, config)
    return PybulletRenderer(scene, config)


def render_depth(
    scene: SceneMeshes,
    T_world_cam: np.ndarray,
    intrinsics: CameraIntrinsics,
    config: RenderConfig | None = None,
) -> RenderedImage:
    """One-shot :func:`make_renderer` + :meth:`SceneRenderer.render` (build a renderer to reuse it
    across several cameras of the same scene).
    """
    with make_renderer(scene, config) as renderer:
        return renderer.render(T_world_cam, intrinsics)


def world_meshes(scene: SceneMeshes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All objects' triangles in the world frame, concatenated.

    Returns:
        vertices: (V, 3) float64 world-frame vertices, metres.
        faces: (F, 3) int64 vertex indices.
        owner: (F,) int64 object index of each face.
    """
    vertices, faces, owner, offset = [], [], [], 0
    for k, (mesh, T) in enumerate(scene):
        T = np.asarray(T, dtype=np.float64)
        v = np.asarray(mesh.vertices, dtype=np.float64)
        vertices.append(v @ T[:3, :3].T + T[:3, 3])
        faces.append(np.asarray(mesh.faces, dtype=np.int64) + offset)
        owner.append(np.full(len(mesh.faces), k, dtype=np.int64))
        offset += len(v)
    if not vertices:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), np.zeros(0, dtype=np.int64)
    return np.concatenate(vertices), np.concatenate(faces), np.concatenate(owner)


class EmbreeRenderer(SceneRenderer):
    """Ray casting with Embree (through embreex, trimesh's backend); the ground is z = 0 exactly.

    Embree finds the first triangle along each pixel ray in float32; the depth is then the
    float64 intersection of the ray with that triangle's plane.
    """

    def __init__(self, scene: SceneMeshes, config: RenderConfig) -> None:
        super().__init__(scene, config)
        if not trimesh.ray.has_embree:
            raise RenderError(
                "the embree render backend needs the embreex package (pip install embreex); "
                "or set the render backend to 'tiny'"
            )
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        vertices, faces, owner = world_meshes(scene)
        self._owner = owner
        self._embree = None
        if len(faces):
            # Coordinates relative to the scene's centre keep float32 precision where it is needed.
            self._center = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
            self._embree = rtcore_scene.EmbreeScene()
            TriangleMesh(
                scene=self._embree,
                vertices=(vertices - self._center).astype(np.float32),
                indices=faces.astype(np.int32),
            )
            tri = vertices[faces]
            # Unnormalised plane normal and offset of every face, for the float64 hit distance.
            self._normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            self._offset = np.einsum("ij,ij->i", self._normal, tri[:, 0])
        self._rays: dict[CameraIntrinsics, tuple[np.ndarray, np.ndarray]] = {}

    def _pixel_rays(self, intrinsics: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
        """(rays with camera z = 1 (float64), the same rays normalised (float32)), cached."""
        rays = self._rays.get(intrinsics)
        if rays is None:
            rays_cam = pixel_rays_cam(intrinsics)
            unit = rays_cam / np.linalg.norm(rays_cam, axis=1, keepdims=True)
            rays = self._rays.setdefault(intrinsics, (rays_cam, unit.astype(np.float32)))
        return rays

    def _render(
        self, T_world_cam: np.ndarray, intrinsics: CameraIntrinsics
    ) -> tuple[np.ndarray, np.ndarray]:
        rays_cam, unit_cam = self._pixel_rays(intrinsics)
        R, eye = T_world_cam[:3, :3], T_world_cam[:3, 3]
        n = len(rays_cam)
        depth = np.full(n, np.inf)
        segment = np.full(n, NOTHING_ID, dtype=np.int64)
        # Camera-frame z of rays_cam is 1, so a ray parameter along it is the depth.
        dir_z = rays_cam @ R[2]
        if eye[2] > 0:  # the ground z = 0, seen from above only
            down = dir_z < 0
            depth[down] = -eye[2] / dir_z[down]
            segment[down] = GROUND_ID
        if self._embree is not None:
            origins = np.empty((n, 3), dtype=np.float32)
            origins[:] = eye - self._center
            tri = self._embree.run(origins, unit_cam @ R.T.astype(np.float32))
            hit = np.flatnonzero(tri >= 0)
            f = tri[hit]
            dirs = rays_cam[hit] @ R.T
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (self._offset[f] - self._normal[f] @ eye) / np.einsum(
                    "ij,ij->i", self._normal[f], dirs
                )
            closer = np.isfinite(t) & (t > 0) & (t < depth[hit])
            depth[hit[closer]] = t[closer]
            segment[hit[closer]] = self._owner[f[closer]]
        shape = intrinsics.shape
        return depth.reshape(shape), segment.reshape(shape)


class PybulletRenderer(SceneRenderer):
    """pybullet's TinyRenderer or EGL plugin, drawing the scene as static visual-only bodies."""

    def __init__(self, scene: SceneMeshes, config: RenderConfig) -> None:
        super().__init__(scene, config)
        self._tmp = tempfile.TemporaryDirectory(prefix="graspnet2_render_")
        self.client = direct_client()
        self._plugin = None
        try:
            if config.backend == "egl":
                # The plugin must be loaded before any body is created, else images come back empty.
                spec = importlib.util.find_spec("eglRenderer")
                if spec is None or spec.origin is None:
                    raise RenderError("pybullet's eglRenderer plugin is not installed")
                self._plugin = self.client.loadPlugin(spec.origin, "_eglRendererPlugin")
                if self._plugin < 0:
                    raise RenderError("loading pybullet's EGL renderer plugin failed (no EGL?)")
                self._renderer = pybullet.ER_BULLET_HARDWARE_OPENGL
            else:
                self._renderer = pybullet.ER_TINY_RENDERER
            self._body_to_segment = self._build(scene)
        except Exception:
            self.close()
            raise

    def _build(self, scene: SceneMeshes) -> dict[int, int]:
        # Meshes go through OBJ files: the EGL plugin crashes on in-memory vertices.
        c = self.client
        folder = Path(self._tmp.name)
        g = self.config.ground_half_size_m
        quad = np.array([[-g, -g, 0.0], [g, -g, 0.0], [g, g, 0.0], [-g, g, 0.0]])
        write_obj(folder / "ground.obj", [quad], [np.array([[0, 1, 2], [0, 2, 3]])])
        ground = c.createMultiBody(
            baseMass=0.0,
            baseVisualShapeIndex=c.createVisualShape(
                pybullet.GEOM_MESH, fileName=str(folder / "ground.obj")
            ),
        )
        mapping = {ground: GROUND_ID}
        for k, (mesh, T) in enumerate(scene):
            T = np.asarray(T, dtype=np.float64)
            path = folder / f"object{k:03d}.obj"
            write_obj(path, [mesh.vertices], [mesh.faces])
            visual = c.createVisualShape(pybullet.GEOM_MESH, fileName=str(path))
            if visual < 0:
                raise RenderError(f"pybullet could not make a visual shape of scene object {k}")
            body = c.createMultiBody(
                baseMass=0.0,
                baseVisualShapeIndex=visual,
                basePosition=T[:3, 3].tolist(),
                baseOrientation=Rotation.from_matrix(T[:3, :3]).as_quat().tolist(),
            )
            mapping[body] = k
        return mapping

    def _render(
        self, T_world_cam: np.ndarray, intrinsics: CameraIntrinsics
    ) -> tuple[np.ndarray, np.ndarray]:
        near, far = self.config.near_m, 2.0 * self.config.max_depth_m
        _, _, _, buffer, seg = self.client.getCameraImage(
            intrinsics.width,
            intrinsics.height,
            viewMatrix=opengl_view_matrix(T_world_cam),
            projectionMatrix=opengl_projection_matrix(intrinsics, near, far),
            renderer=self._renderer,
            shadow=0,
        )
        buffer = np.asarray(buffer, dtype=np.float64).reshape(intrinsics.shape)
        seg = np.asarray(seg, dtype=np.int64).reshape(intrinsics.shape)
        depth = far * near / (far - (far - near) * buffer)
        segment = np.full(intrinsics.shape, NOTHING_ID, dtype=np.int64)
        for body, segment_id in self._body_to_segment.items():
            segment[seg == body] = segment_id
        depth[(segment == NOTHING_ID) | (buffer >= 1.0)] = np.inf
        return depth, segment

    def close(self) -> None:
        """Unload the EGL plugin, disconnect and delete the temporary files (idempotent)."""
        client = getattr(self, "client", None)
        if client is None:
            return
        try:
            if self._plugin is not None and self._plugin >= 0:
                client.unloadPlugin(self._plugin)
            client.disconnect()
        finally:
            self.client = None
            self._tmp.cleanup()


def opengl_view_matrix(T_world_cam: np.ndarray) -> list[float]:
    """pybullet/OpenGL view matrix (16 floats, column-major) of an OpenCV camera pose."""
    T_world_gl = np.asarray(T_world_cam, dtype=np.float64) @ np.diag([1.0, -1.0, -1.0, 1.0])
    return np.linalg.inv(T_world_gl).T.ravel().tolist()


def opengl_projection_matrix(intrinsics: CameraIntrinsics, near: float, far: float) -> list[float]:
    """pybullet/OpenGL projection matrix (16 floats, column-major) matching the pinhole
    intrinsics exactly (pixel centres at integer coordinates, image row 0 at the top).
    """
    w, h = float(intrinsics.width), float(intrinsics.height)
    P = np.zeros((4, 4))
    P[0, 0] = 2.0 * intrinsics.fx / w
    P[0, 2] = 1.0 - 2.0 * (intrinsics.cx + 0.5) / w
    P[1, 1] = 2.0 * intrinsics.fy / h
    P[1, 2] = 2.0 * (intrinsics.cy + 0.5) / h - 1.0
    P[2, 2] = -(far + near) / (far - near)
    P[2, 3] = -2.0 * far * near / (far - near)
    P[3, 2] = -1.0
    return P.T.ravel().tolist()


def _check_pose(T_world_cam: np.ndarray) -> np.ndarray:
    T = np.asarray(T_world_cam, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise CameraError(f"T_world_cam must be a finite (4, 4) matrix, got shape {T.shape}")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise CameraError("T_world_cam's rotation is not orthonormal with determinant +1")
    return T
