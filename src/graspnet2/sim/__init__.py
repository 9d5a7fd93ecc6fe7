"""The one pybullet layer: dropping scenes into the tote, rendering depth, camera observations.

No other package imports pybullet; every simulation owns a ``BulletClient`` in DIRECT mode.
"""

from graspnet2.sim.drop import DropConfig, DroppedScene, DropStats, drop_scene
from graspnet2.sim.errors import RenderError, SimConfigError
from graspnet2.sim.observe import DepthNoiseConfig, Observation, ObserveConfig, observe
from graspnet2.sim.render import (
    GROUND_ID,
    NOTHING_ID,
    RENDER_BACKENDS,
    RenderConfig,
    RenderedImage,
    SceneMeshes,
    SceneRenderer,
    make_renderer,
    render_depth,
)
from graspnet2.sim.tote_physics import principal_frame, random_rotation

__all__ = [
    "GROUND_ID",
    "NOTHING_ID",
    "RENDER_BACKENDS",
    "DepthNoiseConfig",
    "DropConfig",
    "DropStats",
    "DroppedScene",
    "Observation",
    "ObserveConfig",
    "RenderConfig",
    "RenderError",
    "RenderedImage",
    "SceneMeshes",
    "SceneRenderer",
    "SimConfigError",
    "drop_scene",
    "make_renderer",
    "observe",
    "principal_frame",
    "random_rotation",
    "render_depth",
]
