"""A simulated depth-camera observation of a scene: render, add sensor noise, deproject, crop.

This is step 16 of the paper's Algorithm 1: the point cloud y seen by a camera whose optical axis
passes through the tote centre, cropped to the 200 x 200 mm tote region.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from graspnet2.geometry.camera import CameraIntrinsics, deproject, transform_points
from graspnet2.sim.errors import SimConfigError
from graspnet2.sim.render import RenderConfig, SceneMeshes, SceneRenderer, make_renderer
from graspnet2.validation import checked, frozen_config


@frozen_config(SimConfigError, prefix="depth noise ", coerce=True)
class DepthNoiseConfig:
    """An optional depth-sensor noise model (off by default: exact geometry).

    A pixel's depth z becomes ``z + N(0, sigma(z)^2)`` with
    ``sigma(z) = sigma_m + sigma_per_m2 * z^2`` (structured-light / stereo error grows with the
    square of the depth), and a random ``dropout_fraction`` of the valid pixels is lost (depth 0).

    Attributes:
        enabled: apply the model at all.
        sigma_m: depth-independent standard deviation, metres.
        sigma_per_m2: coefficient of z^2 in the standard deviation, 1/m; with the defaults
            sigma is 0.6 mm at 0.5 m and 1.2 mm at 0.8 m (RealSense-like).
        dropout_fraction: probability that a valid pixel has no measurement, in [0, 1).
    """

    enabled: bool = False
    sigma_m: float = checked(0.0002, ge=0)
    sigma_per_m2: float = checked(0.0015, ge=0)
    dropout_fraction: float = checked(0.0, ge=0, lt=1)

    def apply(self, depth_m: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """A noisy copy of ``depth_m`` (H, W) float32 metres; pixels at 0 stay 0.

        Raises:
            SimConfigError: the model is enabled but no ``rng`` was given.
        """
        out = np.array(depth_m, dtype=np.float32, copy=True)
        if not self.enabled:
            return out
        if rng is None:
            raise SimConfigError("depth noise is enabled: pass an rng to observe()")
        valid = out > 0
        z = out[valid].astype(np.float64)
        noisy = z + rng.normal(size=z.shape) * (self.sigma_m + self.sigma_per_m2 * z * z)
        if self.dropout_fraction > 0:
            noisy[rng.random(size=z.shape) < self.dropout_fraction] = 0.0
        out[valid] = np.maximum(noisy, 0.0)
        return out


@frozen_config(SimConfigError, coerce=True)
class ObserveConfig:
    """How a camera view becomes the training point cloud.

    Attributes:
        tote_size_m: keep points with |x|, |y| <= tote_size_m / 2 in the world frame (paper:
            the points within 200 x 200 mm).
        min_z_m: drop points below this world height (far below the ground: noise outliers),
            metres.
        render: the renderer.
        noise: the depth-noise model (off by default).
    """

    tote_size_m: float = checked(0.2, gt=0)
    min_z_m: float = checked(-0.01)
    render: RenderConfig = field(default_factory=RenderConfig)
    noise: DepthNoiseConfig = field(default_factory=DepthNoiseConfig)


@dataclass(frozen=True, eq=False)
class Observation:
    """One camera's view of a scene, cropped to the tote region.

    Attributes:
        points_world: (N, 3) float32 world-frame points, metres.
        segment: (N,) int16 per point: k = object index in the scene list, -1 = ground.
        pixel_index: (N,) int64 flat pixel index ``v * W + u`` of each point.
        depth: (H, W) float32 depth image as measured (noise included), metres, 0 = none.
        segment_image: (H, W) int16 noise-free segment ids (-2 where nothing is seen).
        T_world_cam: (4, 4) camera pose (OpenCV frame).
        intrinsics: the camera.
    """

    points_world: np.ndarray
    segment: np.ndarray
    pixel_index: np.ndarray
    depth: np.ndarray
    segment_image: np.ndarray
    T_world_cam: np.ndarray
    intrinsics: CameraIntrinsics

    def __len__(self) -> int:
        return len(self.points_world)


def observe(
    scene: SceneMeshes | SceneRenderer,
    T_world_cam: np.ndarray,
    intrinsics: CameraIntrinsics,
    config: ObserveConfig | None = None,
    rng: np.random.Generator | None = None,
) -> Observation:
    """Render a view, apply the noise model, deproject to the world and crop to the tote.

    Args:
        scene: (mesh, T_world_obj) per object, or a :class:`SceneRenderer` of the scene (build one
            with ``make_renderer`` to reuse it across the cameras of one scene).
        T_world_cam: (4, 4) camera pose, OpenCV frame, metres.
        intrinsics: the camera.
        config: crop, renderer and noise settings (defaults: 200 mm tote, embree, no noise).
        rng: random generator of the noise model; needed only when noise is enabled.

    Returns:
        The cropped observation; points whose depth pixel is 0 (nothing seen, dropout) are absent.

    Raises:
        SimConfigError: noise enabled without an ``rng``.
    """
    config = config or ObserveConfig()
    if isinstance(scene, SceneRenderer):
        image = scene.render(T_world_cam, intrinsics)
    else:
        with make_renderer(scene, config.render) as renderer:
            image = renderer.render(T_world_cam, intrinsics)
    depth = config.noise.apply(image.depth, rng)
    points_cam, pixel_index = deproject(depth, intrinsics)
    points_world = transform_points(T_world_cam, points_cam)
    segment = image.segment.reshape(-1)[pixel_index]
    half = 0.5 * config.tote_size_m
    keep = (
        (np.abs(points_world[:, 0]) <= half)
        & (np.abs(points_world[:, 1]) <= half)
        & (points_world[:, 2] >= config.min_z_m)
        & (segment >= -1)  # a noisy pixel never turns "nothing" into a point, but be explicit
    )
    return Observation(
        points_world=points_world[keep].astype(np.float32),
        segment=segment[keep].astype(np.int16),
        pixel_index=pixel_index[keep],
        depth=depth,
        segment_image=image.segment,
        T_world_cam=np.asarray(T_world_cam, dtype=np.float64).copy(),
        intrinsics=intrinsics,
    )
