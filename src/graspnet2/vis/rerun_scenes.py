"""rerun logging of scene samples: the labelled cloud like paper Fig. 3/4, grasps, cameras."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun as rr

from graspnet2.data.schema import SceneSample
from graspnet2.geometry.grasp import GraspBatch
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.vis.gripper_lines import grasp_outlines, score_colours
from graspnet2.vis.plots.labels import display_source
from graspnet2.vis.recording import rrd_file

# Paper Fig. 3(b): observed points yellow-ish, p_neg red, p~_neg green, p_pos blue.
SOURCE_COLOURS = {
    0: (120, 120, 120),  # ground
    1: (235, 205, 80),  # observed object points
    2: (40, 90, 255),  # p_pos
    3: (40, 200, 60),  # p~_neg (blocked in the scene)
    4: (230, 30, 30),  # p_neg (no grasp even alone)
    5: (130, 30, 220),  # observed object points labelled positive by label transfer
}
SOURCE_NAMES = {
    0: "ground",
    1: "object",
    2: "p_pos",
    3: "p_neg_scene",
    4: "p_neg",
    5: "p_pos_transferred",
}


def log_scene_sample(
    rec: rr.RecordingStream,
    sample: SceneSample,
    gripper: GripperSpec,
    entity: str = "scene",
    max_grasps: int = 200,
) -> None:
    """Log one SceneSample: points per source, grasps at visible positive points, the camera.

    Args:
        rec: an open recording stream.
        sample: a ``graspnet2.data.SceneSample`` (world frame).
        gripper: the gripper to draw.
        entity: entity path prefix.
        max_grasps: draw at most this many grasps (best score first).
    """
    source = display_source(sample)
    points = np.asarray(sample.points_world)
    for value, name in SOURCE_NAMES.items():
        sel = source == value
        if np.any(sel):
            radius = 0.0008 if value < 2 else (0.0012 if value == 5 else 0.0025)
            rec.log(
                f"{entity}/points/{name}",
                rr.Points3D(points[sel], colors=SOURCE_COLOURS[value], radii=radius),
            )
    grasps = sample.grasps
    if len(grasps["points"]):
        positives = points[source == 2]
        if len(positives):
            # the grasps whose point the camera saw (their point was added as p_pos)
            d = np.linalg.norm(grasps["points"][:, None, :] - positives[None, :, :], axis=2)
            seen = np.flatnonzero(d.min(axis=1) < 1e-5)
        else:
            seen = np.zeros(0, dtype=int)
        if len(seen):
            seen = seen[np.argsort(-grasps["score"][seen])][:max_grasps]
            batch = GraspBatch(
                grasps["points"][seen].astype(np.float64),
                grasps["approach"][seen].astype(np.float64),
                grasps["opening"][seen].astype(np.float64),
                grasps["depth"][seen].astype(np.float64),
            )
            strips = grasp_outlines(batch.poses(), gripper, grasps["width"][seen])
            colours = np.repeat(score_colours(grasps["score"][seen]), 2, axis=0)
            rec.log(f"{entity}/grasps", rr.LineStrips3D(strips, colors=colours, radii=0.0004))
    T = np.asarray(sample.meta["T_world_cam"], dtype=np.float64)
    intr = sample.meta["intrinsics"]
    cam = f"{entity}/camera_{sample.view_index}"
    rec.log(cam, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
    K = np.array([[intr["fx"], 0, intr["cx"]], [0, intr["fy"], intr["cy"]], [0, 0, 1.0]])
    rec.log(
        cam,
        rr.Pinhole(
            image_from_camera=K,
            width=intr["width"],
            height=intr["height"],
            camera_xyz=rr.ViewCoordinates.RDF,
            image_plane_distance=0.05,
        ),
    )


def save_scene_samples_rrd(samples: Sequence, gripper: GripperSpec, out_path: str | Path) -> Path:
    """An .rrd with one timeline step per sample (``sample`` sequence)."""
    out_path = Path(out_path)
    with rrd_file("graspnet2_scenes", out_path) as rec:
        for k, sample in enumerate(samples):
            rec.set_time("sample", sequence=k)
            rec.log("scene", rr.Clear(recursive=True))
            rec.log("scene/key", rr.TextDocument(f"{sample.scene_id} view {sample.view_index}"))
            log_scene_sample(rec, sample, gripper, "scene")
    return out_path
