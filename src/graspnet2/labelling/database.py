"""Per-object grasp database: the output of single-object planning (paper IV.A), versioned npz.

File format ``graspnet2.grasp_db`` version 1: one ``.npz`` per object holding

============================  =========  ==================================================
key                           shape      meaning (object frame, metres)
============================  =========  ==================================================
meta                          ()         JSON string: format, version, object name/source,
                                         centre of mass, mass, torque_scale, q_ref, gripper,
                                         labelling config (``labelling``; ``planner`` in
                                         files written before the rename, read as
                                         ``labelling``), counts and timings
major_points                  (G, 3)     grasp point p of each major grasp
major_approach                (G, 3)     n: outward surface normal at p
major_opening                 (G, 3)     r: opening vector, orthogonal to n
major_depth                   (G,)       d: approach distance (fingertips at p - d n)
major_width                   (G,)       jaw separation once closed on the object
major_q_fc / major_q_c        (G,)       Ferrari-Canny epsilon and Q_c = Q_b * Q_fc (eqs. 1-3)
major_score                   (G,)       the score label in [0, 1] (docs/quality.md)
major_sample_index            (G,)       index of p among the N sampled surface points
supp_offsets                  (G + 1,)   supplementary grasps of major g are rows
                                         supp_offsets[g]:supp_offsets[g+1] (same p, n, r)
supp_depth / supp_width       (S,)       their approach distance and closed width
supp_q_fc / supp_q_c          (S,)       quality; only Q_c > 0 kept, descending score
supp_score                    (S,)
neg_points / neg_normals      (M, 3)     negative grasp points and outward normals
============================  =========  ==================================================

Files are written atomically (temporary file in the same folder, then ``os.replace``), so a
reader never sees half a database and an interrupted run leaves no corrupt file behind.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from graspnet2.atomic import atomic_open
from graspnet2.exceptions import GraspDatabaseError
from graspnet2.geometry.grasp import GraspBatch

FORMAT_NAME = "graspnet2.grasp_db"
FORMAT_VERSION = 1
SUFFIX = ".grasps.npz"

_ARRAY_KEYS = (
    "major_points",
    "major_approach",
    "major_opening",
    "major_depth",
    "major_width",
    "major_q_fc",
    "major_q_c",
    "major_score",
    "major_sample_index",
    "supp_offsets",
    "supp_depth",
    "supp_width",
    "supp_q_fc",
    "supp_q_c",
    "supp_score",
    "neg_points",
    "neg_normals",
)


@dataclass(frozen=True)
class GraspDatabase:
    """Grasps of one object; arrays as in the module docstring."""

    object_name: str
    meta: dict[str, Any]
    major_points: np.ndarray
    major_approach: np.ndarray
    major_opening: np.ndarray
    major_depth: np.ndarray
    major_width: np.ndarray
    major_q_fc: np.ndarray
    major_q_c: np.ndarray
    major_score: np.ndarray
    major_sample_index: np.ndarray
    supp_offsets: np.ndarray
    supp_depth: np.ndarray
    supp_width: np.ndarray
    supp_q_fc: np.ndarray
    supp_q_c: np.ndarray
    supp_score: np.ndarray
    neg_points: np.ndarray
    neg_normals: np.ndarray
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def num_major(self) -> int:
        return int(self.major_points.shape[0])

    @property
    def num_negative(self) -> int:
        return int(self.neg_points.shape[0])

    def major_grasps(self) -> GraspBatch:
        """The major grasps as a GraspBatch (object frame)."""
        return GraspBatch(
            self.major_points, self.major_approach, self.major_opening, self.major_depth
        )

    def supplementary(self, major_index: int) -> tuple[GraspBatch, np.ndarray]:
        """Supplementary grasps of one major grasp, best first, and their Q_c (S_g,)."""
        lo, hi = int(self.supp_offsets[major_index]), int(self.supp_offsets[major_index + 1])
        count = hi - lo
        grasps = GraspBatch(
            np.repeat(self.major_points[major_index : major_index + 1], count, axis=0),
            np.repeat(self.major_approach[major_index : major_index + 1], count, axis=0),
            np.repeat(self.major_opening[major_index : major_index + 1], count, axis=0),
            self.supp_depth[lo:hi].copy(),
        )
        return grasps, self.supp_q_c[lo:hi]

    def validate(self) -> None:
        """Check shapes and invariants; raise GraspDatabaseError naming the object."""
        G = self.num_major
        checks = {
            "major_approach": (G, 3),
            "major_opening": (G, 3),
            "major_depth": (G,),
            "major_width": (G,),
            "major_q_fc": (G,),
            "major_q_c": (G,),
            "major_score": (G,),
            "major_sample_index": (G,),
            "supp_offsets": (G + 1,),
        }
        for key, shape in checks.items():
            if getattr(self, key).shape != shape:
                raise GraspDatabaseError(
                    f"{self.object_name}: {key} has shape {getattr(self, key).shape}, want {shape}"
                )
        S = int(self.supp_offsets[-1]) if G >= 0 and len(self.supp_offsets) else 0
        for key in ("supp_depth", "supp_width", "supp_q_fc", "supp_q_c", "supp_score"):
            if getattr(self, key).shape != (S,):
                raise GraspDatabaseError(f"{self.object_name}: {key} length != {S}")
        if self.neg_points.shape != self.neg_normals.shape:
            raise GraspDatabaseError(f"{self.object_name}: negative points/normals differ in shape")

    # ------------------------------------------------------------------ io
    def save(self, path: str | Path) -> Path:
        """Write atomically to ``path`` (conventionally ``<dir>/<object>.grasps.npz``)."""
        self.validate()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = dict(self.meta)
        meta.update(format=FORMAT_NAME, version=FORMAT_VERSION, object_name=self.object_name)
        arrays = {key: np.asarray(getattr(self, key)) for key in _ARRAY_KEYS}
        arrays.update({f"extra_{k}": np.asarray(v) for k, v in self.extra.items()})
        with atomic_open(path, "wb") as handle:
            np.savez_compressed(handle, meta=np.array(json.dumps(meta)), **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> GraspDatabase:
        """Read a database; raise GraspDatabaseError naming the file when it is unusable."""
        path = Path(path)
        if not path.is_file():
            raise GraspDatabaseError(f"grasp database {path} does not exist")
        try:
            with np.load(path, allow_pickle=False) as data:
                meta = json.loads(str(data["meta"]))
                arrays = {key: data[key] for key in _ARRAY_KEYS}
                extra = {k[6:]: data[k] for k in data.files if k.startswith("extra_")}
        except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError) as exc:
            raise GraspDatabaseError(
                f"grasp database {path} is corrupt or truncated: {exc}"
            ) from exc
        if meta.get("format") != FORMAT_NAME:
            raise GraspDatabaseError(f"{path} is not a graspnet2 grasp database")
        if meta.get("version") != FORMAT_VERSION:
            raise GraspDatabaseError(
                f"{path} has format version {meta.get('version')}; this graspnet2 reads "
                f"version {FORMAT_VERSION}: re-run `datagen/generate.py stage=objects`"
            )
        if "planner" in meta and "labelling" not in meta:
            # written before the label settings were renamed (same content, same format)
            meta["labelling"] = meta.pop("planner")
        db = cls(object_name=meta["object_name"], meta=meta, extra=extra, **arrays)
        db.validate()
        return db


def database_path(directory: str | Path, object_name: str) -> Path:
    """Where the database of ``object_name`` lives inside ``directory``."""
    return Path(directory) / f"{object_name}{SUFFIX}"
