"""Hydra overrides shared by the integration tests."""

from __future__ import annotations

# A 320 x 240 camera with the default's field of view: a quarter of the rays per view, the
# same scene geometry and labels to test.
SMALL_CAMERA = [
    "camera.intrinsics.width=320",
    "camera.intrinsics.height=240",
    "camera.intrinsics.fx=307.5",
    "camera.intrinsics.fy=307.5",
    "camera.intrinsics.cx=159.5",
    "camera.intrinsics.cy=119.5",
]
