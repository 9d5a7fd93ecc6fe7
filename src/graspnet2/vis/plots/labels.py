"""Figures of the labels datagen makes: objects with their grasps (paper Fig. 2) and labelled
scene clouds coloured by point source (paper Fig. 3).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from graspnet2.data.schema import SceneSample
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.labelling.database import GraspDatabase
from graspnet2.vis.gripper_lines import grasp_outlines, score_colours
from graspnet2.vis.plots.canvas import new_figure, save_figure

if TYPE_CHECKING:  # matplotlib is imported where a figure is drawn
    from mpl_toolkits.mplot3d.axes3d import Axes3D


def _draw_object(ax: Axes3D, db: GraspDatabase, max_grasps: int) -> None:
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    gripper = GripperSpec.from_plain(db.meta["gripper"])
    if "mesh_vertices" in db.extra:
        v, f = db.extra["mesh_vertices"], db.extra["mesh_faces"]
        ax.add_collection3d(
            Poly3DCollection(v[f], facecolor=(0.75, 0.75, 0.8, 0.25), edgecolor="none")
        )
        lo, hi = v.min(axis=0), v.max(axis=0)
    else:
        lo, hi = db.major_points.min(axis=0), db.major_points.max(axis=0)
    if db.num_major:
        order = np.argsort(db.major_score)[::-1][:max_grasps]
        grasps = db.major_grasps()[order]
        strips = grasp_outlines(grasps.poses(), gripper, db.major_width[order])
        colours = np.repeat(score_colours(db.major_score)[order] / 255.0, 2, axis=0)
        ax.add_collection3d(Line3DCollection(strips, colors=colours, linewidths=0.7))
    if db.num_negative:
        p, n = db.neg_points, db.neg_normals
        ax.scatter(*p.T, s=2, c="red", depthshade=False)
        ax.add_collection3d(
            Line3DCollection(np.stack([p, p + 0.006 * n], axis=1), colors="red", linewidths=0.4)
        )
    centre, half = 0.5 * (lo + hi), 0.5 * np.max(hi - lo) + 0.03
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1), zoom=1.5)
    ax.set_axis_off()
    ax.set_title(f"{db.object_name}: {db.num_major} grasps, {db.num_negative} negative", fontsize=8)


def plot_object_grasps(
    databases: list[GraspDatabase], out_path: str | Path, max_grasps: int = 40, columns: int = 4
) -> Path:
    """Grid of objects with their major grasps (red to green by score) and negative normals."""
    rows = int(np.ceil(len(databases) / columns))
    fig = new_figure(figsize=(3.2 * columns, 3.2 * rows), dpi=110)
    for k, db in enumerate(databases):
        ax = fig.add_subplot(rows, columns, k + 1, projection="3d")
        ax.view_init(elev=30, azim=45)
        _draw_object(ax, db, max_grasps)
    fig.tight_layout()
    return save_figure(fig, out_path)


# Paper Fig. 3(b) colours: observed points yellow, p_pos blue, p~_neg green, p_neg red.
_SOURCE_STYLE = {
    0: ("ground", (0.55, 0.55, 0.55), 0.3),
    1: ("object", (0.92, 0.80, 0.30), 0.3),
    2: ("p_pos", (0.15, 0.35, 1.0), 5.0),
    3: ("p~_neg (blocked in scene)", (0.15, 0.75, 0.25), 5.0),
    4: ("p_neg", (0.90, 0.10, 0.10), 5.0),
    5: ("observed positive (label transfer)", (0.45, 0.10, 0.85), 2.5),
}


def display_source(sample: SceneSample) -> np.ndarray:
    """(N,) point source for display: observed object points that carry a positive label
    (label transfer) get their own class 5.
    """
    src = np.asarray(sample.point_source).astype(np.int64)
    labels, masks = np.asarray(sample.labels), np.asarray(sample.masks)
    transferred = (src == 1) & (masks[:, 2] > 0) & (labels[:, 6] > 0.5)
    return np.where(transferred, 5, src)


def plot_scene_samples(samples: list[SceneSample], out_path: str | Path) -> Path:
    """Top and side views of labelled scene clouds, coloured by point source (paper Fig. 3)."""
    fig = new_figure(figsize=(10, 4.6 * len(samples)), dpi=100)
    axes = fig.subplots(len(samples), 2, squeeze=False)
    for row, sample in zip(axes, samples, strict=True):
        pts, src = np.asarray(sample.points_world), display_source(sample)
        for ax, (i, j), title in zip(
            row, [(0, 1), (0, 2)], ["top (x-y)", "side (x-z)"], strict=True
        ):
            for value, (name, colour, size) in _SOURCE_STYLE.items():
                sel = src == value
                label = f"{name} ({int(sel.sum())})"
                ax.scatter(
                    pts[sel, i], pts[sel, j], s=size, color=colour, label=label, linewidths=0
                )
            ax.set_aspect("equal")
            ax.set_title(f"{sample.scene_id} view {sample.view_index}: {title}", fontsize=9)
            ax.tick_params(labelsize=7)
        row[0].legend(fontsize=7, markerscale=3, loc="upper right")
    fig.tight_layout()
    return save_figure(fig, out_path)
