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
major_rotation_index          (G,)       version 2: k of the major's rotation in the N_r sweep
                                         (theta_k = pi k / N_r about n, ``labelling/sweep``)
major_rotation_mask           (G,)       version 2, uint64: bit k set when rotation k of the
                                         major's point passes the label check (force closure,
                                         Q_c > 0) and the object-frame sweep (d_deepest >
                                         D_min): every valid rotation, not only the best
major_rotation_tested         (G,)       version 2, uint64: bit k set when rotation k was
                                         swept and checked (the candidate bound may thin them)
major_rotation_depth          (G, N_r)   version 2, float32: d of each valid rotation (NaN
                                         where not valid)
major_rotation_score          (G, N_r)   version 2, float32: its score label (NaN: invalid)
============================  =========  ==================================================

Version 1 files (no ``major_rotation_*`` keys) are still read: their rotation sets hold the
major's rotation alone (:meth:`GraspDatabase.rotation_sets`). Rotation k of a major is its
opening vector turned about n by (k - major_rotation_index) pi / N_r
(:func:`rotated_openings`), in any frame the grasp is moved to.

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
FORMAT_VERSION = 2
#: Versions :meth:`GraspDatabase.load` reads.
READABLE_VERSIONS = (1, 2)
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
_ROTATION_KEYS = (
    "major_rotation_index",
    "major_rotation_mask",
    "major_rotation_tested",
    "major_rotation_depth",
    "major_rotation_score",
)
#: At most this many rotations fit the uint64 masks.
MAX_ROTATIONS = 64


@dataclass(frozen=True, eq=False)
class RotationSets:
    """Every valid rotation of each major's grasp point (module docstring, version 2 keys).

    Attributes:
        num_rotations: N_r of the sweep.
        index: (G,) int64 the major's own rotation k.
        mask: (G,) uint64 valid rotations.
        tested: (G,) uint64 rotations that were checked.
        depth: (G, N_r) float32 d per valid rotation, NaN elsewhere.
        score: (G, N_r) float32 score label per valid rotation, NaN elsewhere.
    """

    num_rotations: int
    index: np.ndarray
    mask: np.ndarray
    tested: np.ndarray
    depth: np.ndarray
    score: np.ndarray

    def counts(self) -> np.ndarray:
        """(G,) valid rotations per major."""
        return np.array([int(m).bit_count() for m in self.mask.tolist()], dtype=np.int64)

    def valid(self) -> np.ndarray:
        """(G, N_r) bool: bit k of each mask."""
        bits = np.arange(self.num_rotations, dtype=np.uint64)
        return ((self.mask[:, None] >> bits[None, :]) & np.uint64(1)).astype(bool)


def rotation_rows(
    best: np.ndarray,
    passes: np.ndarray,
    tested: np.ndarray,
    depth: np.ndarray,
    score: np.ndarray,
) -> dict[str, np.ndarray]:
    """The majors' rotation sets as the database stores them, from the planner's (G, N_r)
    grids: the best rotation, which pass, which were checked, their depth and score.
    """
    bits = np.left_shift(np.uint64(1), np.arange(passes.shape[1], dtype=np.uint64))
    return {
        "index": np.asarray(best).astype(np.int64),
        "mask": (passes.astype(np.uint64) * bits).sum(axis=1, dtype=np.uint64),
        "tested": (tested.astype(np.uint64) * bits).sum(axis=1, dtype=np.uint64),
        "depth": np.where(passes, depth, np.nan).astype(np.float32),
        "score": np.where(passes, score, np.nan).astype(np.float32),
    }


def rotated_openings(
    approach: np.ndarray, opening: np.ndarray, index: np.ndarray, num_rotations: int
) -> np.ndarray:
    """(G, N_r, 3) opening vector of every rotation k: r turned about n by (k - index) pi / N_r.

    theta_k = pi k / N_r and r_theta = cos(theta) e1 + sin(theta) e2 with e1 x e2 = n, so
    d r / d theta = n x r: turning r by delta gives cos(delta) r + sin(delta) (n x r).
    """
    n = np.asarray(approach, dtype=np.float64)
    r = np.asarray(opening, dtype=np.float64)
    delta = np.pi * (np.arange(num_rotations)[None, :] - np.asarray(index)[:, None]) / num_rotations
    side = np.cross(n, r)
    return np.cos(delta)[..., None] * r[:, None, :] + np.sin(delta)[..., None] * side[:, None, :]


def rotation_index_of(approach: np.ndarray, opening: np.ndarray, num_rotations: int) -> np.ndarray:
    """(G,) the sweep index k whose theta_k is nearest each opening (r and -r alike)."""
    from graspnet2.labelling.sweep import tangent_basis

    out = np.empty(len(approach), dtype=np.int64)
    for g, (n, r) in enumerate(zip(approach, opening, strict=True)):
        e1, e2 = tangent_basis(n)
        theta = np.arctan2(float(r @ e2), float(r @ e1)) % np.pi
        out[g] = int(np.rint(theta / (np.pi / num_rotations))) % num_rotations
    return out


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
    major_rotation_index: np.ndarray | None = None
    major_rotation_mask: np.ndarray | None = None
    major_rotation_tested: np.ndarray | None = None
    major_rotation_depth: np.ndarray | None = None
    major_rotation_score: np.ndarray | None = None

    @property
    def num_rotations(self) -> int:
        """N_r of the labelling sweep (from ``meta``)."""
        counts = self.meta.get("counts", {})
        labelling = self.meta.get("labelling", {})
        return int(counts.get("rotations", labelling.get("num_rotations", 36)))

    def rotation_sets(self) -> RotationSets:
        """Every valid rotation of each major (version 2), or, for a version 1 database, the
        major's own rotation alone.
        """
        R, G = self.num_rotations, self.num_major
        if self.major_rotation_mask is not None:
            arrays = [getattr(self, k) for k in _ROTATION_KEYS]
            return RotationSets(R, *(np.asarray(a) for a in arrays))
        index = rotation_index_of(self.major_approach, self.major_opening, R)
        mask = np.left_shift(np.uint64(1), index.astype(np.uint64))
        depth = np.full((G, R), np.nan, dtype=np.float32)
        score = np.full((G, R), np.nan, dtype=np.float32)
        depth[np.arange(G), index] = self.major_depth
        score[np.arange(G), index] = self.major_score
        return RotationSets(R, index, mask, mask.copy(), depth, score)

    @property
    def num_major(self) -> int:
        """G, the number of major grasps (one per positive sampled point)."""
        return int(self.major_points.shape[0])

    @property
    def num_negative(self) -> int:
        """M, the number of negative grasp points."""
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
        present = [getattr(self, k) is not None for k in _ROTATION_KEYS]
        if any(present) and not all(present):
            raise GraspDatabaseError(f"{self.object_name}: some major_rotation_* arrays missing")
        if all(present):
            R = self.num_rotations
            shapes = {
                "major_rotation_index": (G,),
                "major_rotation_mask": (G,),
                "major_rotation_tested": (G,),
                "major_rotation_depth": (G, R),
                "major_rotation_score": (G, R),
            }
            for key, shape in shapes.items():
                if np.shape(getattr(self, key)) != shape:
                    raise GraspDatabaseError(
                        f"{self.object_name}: {key} has shape {np.shape(getattr(self, key))}, "
                        f"want {shape}"
                    )

    # ------------------------------------------------------------------ io
    def save(self, path: str | Path) -> Path:
        """Write atomically to ``path`` (conventionally ``<dir>/<object>.grasps.npz``)."""
        self.validate()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = dict(self.meta)
        meta.update(format=FORMAT_NAME, version=FORMAT_VERSION, object_name=self.object_name)
        arrays = {key: np.asarray(getattr(self, key)) for key in _ARRAY_KEYS}
        sets = self.rotation_sets()
        arrays.update(
            major_rotation_index=sets.index.astype(np.int16),
            major_rotation_mask=sets.mask.astype(np.uint64),
            major_rotation_tested=sets.tested.astype(np.uint64),
            major_rotation_depth=sets.depth.astype(np.float32),
            major_rotation_score=sets.score.astype(np.float32),
        )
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
                arrays.update({key: data[key] for key in _ROTATION_KEYS if key in data.files})
                if "major_rotation_index" in arrays:
                    arrays["major_rotation_index"] = arrays["major_rotation_index"].astype(np.int64)
                extra = {k[6:]: data[k] for k in data.files if k.startswith("extra_")}
        except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError) as exc:
            raise GraspDatabaseError(
                f"grasp database {path} is corrupt or truncated: {exc}"
            ) from exc
        if meta.get("format") != FORMAT_NAME:
            raise GraspDatabaseError(f"{path} is not a graspnet2 grasp database")
        if meta.get("version") not in READABLE_VERSIONS:
            raise GraspDatabaseError(
                f"{path} has format version {meta.get('version')}; this graspnet2 reads "
                f"versions {list(READABLE_VERSIONS)}: re-run `datagen/generate.py stage=objects`"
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
