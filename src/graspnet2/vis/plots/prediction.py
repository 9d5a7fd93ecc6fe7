"""A PNG of a prediction: the scene cloud from the top and from the side, the best grasps drawn.

``predict.py`` writes it next to ``predict.rrd`` (``predict.png``) because a user would rather
look than read. Two orthographic views of the scene frame (top: x-y, side: x-z; z up), the
cloud grey and lighter with height, the set's first ``max_grasps`` grasps (its order is the
predictor's ``rank_by``) as gripper outlines (fingers and palm at their measured width, and the
approach stem) coloured red to green by the key the set is ordered by (``GraspSet.ordering_key``:
its rank_key, else its score; a set ranked by confidence, or re-ranked by the classifier stage,
coloured by score would show a first grasp less green than later ones), the first one blue and
thicker.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from graspnet2.geometry.grasp_set import GraspSet
from graspnet2.geometry.gripper import GripperSpec
from graspnet2.vis.plots.canvas import new_figure, save_figure

#: Points drawn at most (an even stride of the cloud): enough to see, fast to render.
MAX_DRAWN_POINTS = 30000


def prediction_title(grasps: GraspSet, drawn: int) -> str:
    """The figure title: how many grasps, the score of the first (the one a robot executes
    first: the set is in the predictor's ``rank_by`` order), and whether they are below the
    category threshold or why there are none (the set's ``note``).
    """
    if not len(grasps):
        return "no grasps: " + _wrapped(grasps.note or "none predicted")
    keyed = grasps.rank_key is not None
    title = (
        f"{len(grasps)} grasps, the first (blue) of score {grasps[0].score:.3f}; "
        f"the {drawn} first drawn, red to green by {'rank key' if keyed else 'score'}"
    )
    if grasps.below_threshold:
        title += "\nBELOW THE CATEGORY THRESHOLD: the network doubts every one of them"
    return title


def _wrapped(text: str, width: int = 110) -> str:
    import textwrap

    return "\n".join(textwrap.wrap(text, width))


def write_prediction_png(
    path: str | Path,
    points_scene: np.ndarray,
    grasps: GraspSet,
    gripper: GripperSpec,
    max_grasps: int = 10,
    title: str | None = None,
) -> Path:
    """Top and side views of the cloud and the ``max_grasps`` best grasps, as a PNG.

    Args:
        path: the file to write (parents are created).
        points_scene: (N, 3) the scene cloud, metres (z up).
        grasps: the prediction, sorted best first (may be empty).
        gripper: the gripper whose outline is drawn.
        max_grasps: how many of the best grasps to draw.
        title: the figure title (default: the number of grasps and the best score).

    Returns:
        The path written.
    """
    from graspnet2.vis.gripper_lines import grasp_outlines, ranked_colours

    pts = np.asarray(points_scene, dtype=np.float64)
    pts = pts[:: max(1, len(pts) // MAX_DRAWN_POINTS)]
    top = grasps.first(max_grasps)
    strips = grasp_outlines(top.poses, gripper, top.width) if len(top) else []
    colours = ranked_colours(top) / 255.0 if len(top) else np.zeros((0, 3))

    fig = new_figure(figsize=(11, 5.2), dpi=110)
    views = (("top (x-y)", 0, 1), ("side (x-z)", 0, 2))
    z = pts[:, 2] if len(pts) else np.zeros(0)
    shade = 0.75 - 0.45 * np.clip(z / max(float(z.max()) if len(z) else 0.0, 1e-3), 0, 1)
    for k, (name, a, b) in enumerate(views):
        ax = fig.add_subplot(1, 2, k + 1)
        # the side view draws far points first so that nearer ones (smaller y) cover them
        order = np.argsort(-pts[:, 1]) if b == 2 else np.argsort(pts[:, 2])
        ax.scatter(
            pts[order, a],
            pts[order, b],
            s=0.6,
            c=np.repeat(shade[order, None], 3, 1),
            linewidths=0,
            rasterized=True,
        )
        for i in range(len(top) - 1, -1, -1):  # the best drawn last, on top
            best = i == 0
            colour = (0.15, 0.35, 1.0) if best else colours[i]
            for strip in strips[2 * i : 2 * i + 2]:
                ax.plot(strip[:, a], strip[:, b], color=colour, lw=2.2 if best else 1.0)
        if len(top):
            ax.scatter(top.points[:, a], top.points[:, b], s=8, c=colours, zorder=3)
        ax.set_aspect("equal")
        ax.set_xlabel(f"{'xyz'[a]} (m)")
        ax.set_ylabel(f"{'xyz'[b]} (m)")
        ax.set_title(name)
        ax.grid(alpha=0.3)
    if title is None:
        title = prediction_title(grasps, len(top))
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)
