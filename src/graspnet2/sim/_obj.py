"""Writing triangle meshes as Wavefront OBJ files for pybullet (which reads shapes from files)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np


def write_obj(path: Path, vertices: Sequence[np.ndarray], faces: Sequence[np.ndarray]) -> None:
    """Write meshes as the groups ("o" lines) of one OBJ file.

    pybullet turns each group of a dynamic body's OBJ into one convex hull of a compound shape.

    Args:
        path: the file to write.
        vertices: (V_k, 3) vertices of each group, metres.
        faces: (F_k, 3) 0-based vertex indices of each group.
    """
    lines, offset = [], 1
    for k, (v, f) in enumerate(zip(vertices, faces, strict=True)):
        lines.append(f"o piece{k}")
        lines += [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in np.asarray(v, dtype=np.float64)]
        lines += [f"f {a + offset} {b + offset} {c + offset}" for a, b, c in np.asarray(f)]
        offset += len(v)
    Path(path).write_text("\n".join(lines) + "\n")
