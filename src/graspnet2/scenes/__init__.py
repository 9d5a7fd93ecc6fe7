"""Multi-object scene samples end to end (paper Algorithm 1): drop, grasp labels, views, points."""

from graspnet2.scenes.generator import (
    CameraPoseConfig,
    SceneGenerator,
    SceneGeneratorConfig,
    SceneResult,
    scene_split,
)

__all__ = [
    "CameraPoseConfig",
    "SceneGenerator",
    "SceneGeneratorConfig",
    "SceneResult",
    "scene_split",
]
