"""rerun logging of a single object's grasp database (paper Fig. 2)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr

from graspnet2.geometry.gripper import GripperSpec
from graspnet2.labelling.database import GraspDatabase
from graspnet2.vis.gripper_lines import grasp_outlines, score_colours
from graspnet2.vis.recording import rrd_file

NEGATIVE_RGB = (230, 30, 30)
SUPPLEMENTARY_FOCUS_RGB = (40, 90, 255)


def log_object_database(
    rec: rr.RecordingStream,
    db: GraspDatabase,
    entity: str = "object",
    focus_major: int | None = None,
    normal_length_m: float = 0.01,
) -> None:
    """Log one object's mesh, major grasps (red to green by score), negative points and
    normals (red) and the supplementary grasps of one chosen major grasp (blue).

    Args:
        rec: an open recording stream.
        db: the object's grasp database (its mesh must be stored in ``db.extra``).
        entity: entity path prefix.
        focus_major: index of the major grasp whose supplementary grasps are drawn; default
            the major grasp with the most supplementary grasps.
        normal_length_m: length of the drawn negative normals.
    """
    gripper = GripperSpec.from_plain(db.meta["gripper"])
    if "mesh_vertices" in db.extra:
        rec.log(
            f"{entity}/mesh",
            rr.Mesh3D(
                vertex_positions=db.extra["mesh_vertices"],
                triangle_indices=db.extra["mesh_faces"],
                albedo_factor=(170, 170, 190, 255),
            ),
        )
    if db.num_major:
        strips = grasp_outlines(db.major_grasps().poses(), gripper, db.major_width)
        colours = np.repeat(score_colours(db.major_score), 2, axis=0)
        rec.log(f"{entity}/major_grasps", rr.LineStrips3D(strips, colors=colours, radii=0.0004))
        rec.log(
            f"{entity}/grasp_points",
            rr.Points3D(db.major_points, colors=score_colours(db.major_score), radii=0.0012),
        )
    if db.num_negative:
        rec.log(
            f"{entity}/negative_points",
            rr.Points3D(db.neg_points, colors=NEGATIVE_RGB, radii=0.0012),
        )
        lines = np.stack([db.neg_points, db.neg_points + normal_length_m * db.neg_normals], axis=1)
        rec.log(
            f"{entity}/negative_normals", rr.LineStrips3D(lines, colors=NEGATIVE_RGB, radii=0.0003)
        )
    if db.num_major:
        counts = np.diff(db.supp_offsets)
        g = int(np.argmax(counts)) if focus_major is None else int(focus_major)
        supp, _ = db.supplementary(g)
        lo, hi = db.supp_offsets[g], db.supp_offsets[g + 1]
        if len(supp):
            strips = grasp_outlines(supp.poses(), gripper, db.supp_width[lo:hi])
            colours = np.repeat(score_colours(db.supp_score[lo:hi]), 2, axis=0)
            rec.log(
                f"{entity}/supplementary", rr.LineStrips3D(strips, colors=colours, radii=0.0003)
            )
        major = grasp_outlines(db.major_grasps()[g].poses(), gripper, db.major_width[g : g + 1])
        rec.log(
            f"{entity}/supplementary/major",
            rr.LineStrips3D(
                major, colors=SUPPLEMENTARY_FOCUS_RGB, radii=0.0008, labels=[f"major {g}", ""]
            ),
        )


def save_object_databases_rrd(
    databases: list[GraspDatabase], out_path: str | Path, spacing_m: float = 0.25
) -> Path:
    """Write an .rrd with each object on its own timeline step (``object`` sequence)."""
    out_path = Path(out_path)
    with rrd_file("graspnet2_objects", out_path) as rec:
        for k, db in enumerate(databases):
            rec.set_time("object", sequence=k)
            rec.log("object", rr.Clear(recursive=True))
            rec.log("object/name", rr.TextDocument(db.object_name))
            log_object_database(rec, db, "object")
    return out_path
