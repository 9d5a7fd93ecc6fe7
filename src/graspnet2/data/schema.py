"""The scene sample: one camera view of one simulated scene with its per-point labels (paper IV.B).

A :class:`SceneSample` is what Algorithm 1 produces for one camera shot: the training cloud
``y_t`` (the observed points within the tote plus the added grasp points), the labels ``l_t``
and masks ``m_t``, where every point came from, which object it lies on, and the scene's
collision-free grasps for evaluation. All coordinates are in the WORLD frame: metres, z up,
ground plane at z = 0, the tote centre ``o_w`` at the origin.

Per-point columns (constants below)::

    labels (N, 8) = [n_x, n_y, n_z, r_x, r_y, r_z, Q_b, score]
    masks  (N, 4) = [m_normal, m_rotation, m_category, m_score]
    rotation_mask (N,) uint64, optional: the point's rotation set

``rotation_mask`` (samples generated since the grasp database's version 2; None in older
shards) holds every valid rotation of a point, relative to its label r: bit j is set when r
turned about n by j pi / N_r (``meta["num_rotations"]`` = N_r of the labelling sweep, 36 by
default; r and -r are one grasp, so j covers the half-turn) passes the labels' check, the
scene collision check and, for transferred labels, the same check re-anchored at the point.
Bit 0, the label r itself, is set wherever m_rotation = 1; the mask is 0 where m_rotation = 0.
A supplementary fall-back keeps bit 0 alone. Rotation j's opening vector is
``cos(j pi / N_r) r + sin(j pi / N_r) (n x r)``.

``score`` is the score label in [0, 1] that plays the role of the paper's Q_c
(docs/quality.md). The paper's initial values per point source are in :data:`PAPER_LABELS`
and :data:`PAPER_MASKS`; the schema checks the invariants every generator must keep (shapes,
dtypes, finite values, masks and Q_b in {0, 1}, unit vectors where they are supervised) but not
the per-source values, so a generator may label differently.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import numpy as np

from graspnet2.data.errors import SampleError
from graspnet2.plain import to_plain

# ---------------------------------------------------------------------------------- columns
LABEL_NORMAL = slice(0, 3)  # n: approach vector (outward surface normal), unit where m_normal = 1
LABEL_ROTATION = slice(3, 6)  # r: opening vector, unit and orthogonal to n where m_rotation = 1
LABEL_CATEGORY = 6  # Q_b in {0, 1}: a grasp can be made at this point
LABEL_SCORE = 7  # score label in [0, 1] (the paper's Q_c)
LABEL_DIM = 8
LABEL_NAMES = ("n_x", "n_y", "n_z", "r_x", "r_y", "r_z", "Q_b", "score")

MASK_NORMAL = 0
MASK_ROTATION = 1
MASK_CATEGORY = 2
MASK_SCORE = 3
MASK_DIM = 4
MASK_NAMES = ("m_normal", "m_rotation", "m_category", "m_score")

SPLITS = ("train", "val", "test")

# Sample keys become tar member names ``{key}.{field}``: no dots, slashes or spaces.
# At most 64 characters keeps every member name within the 100 bytes of a ustar tar header.
_SCENE_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$")
_UNIT_TOL = 1e-3


class PointSource(IntEnum):
    """Where a point of the training cloud y_t came from (``point_source`` values)."""

    GROUND = 0  # observed point on the ground plane
    OBSERVED = 1  # observed point on an object, no grasp label
    POSITIVE = 2  # p_pos: grasp point of a collision-free grasp, added to y_t
    SCENE_NEGATIVE = 3  # p~_neg: the major grasp and all its supplementary grasps collide here
    OBJECT_NEGATIVE = 4  # p_neg: no grasp at this point even for the object alone


NUM_POINT_SOURCES = len(PointSource)

# Paper IV.B, step 17: initial label and mask of each kind of point. Positive points take n and r
# from their grasp g in g_pos and score = its score label; negative ones take their normal.
PAPER_MASKS: dict[PointSource, tuple[float, float, float, float]] = {
    PointSource.GROUND: (0.0, 0.0, 1.0, 0.0),
    PointSource.OBSERVED: (0.0, 0.0, 0.0, 0.0),
    PointSource.POSITIVE: (1.0, 1.0, 1.0, 1.0),
    PointSource.SCENE_NEGATIVE: (1.0, 0.0, 1.0, 1.0),
    PointSource.OBJECT_NEGATIVE: (1.0, 0.0, 1.0, 1.0),
}
PAPER_CATEGORY: dict[PointSource, float] = {
    PointSource.GROUND: 0.0,
    PointSource.OBSERVED: 0.0,
    PointSource.POSITIVE: 1.0,
    PointSource.SCENE_NEGATIVE: 0.0,
    PointSource.OBJECT_NEGATIVE: 0.0,
}

# The scene's collision-free grasps (world frame, metres), all with first dimension G.
GRASP_FIELDS: dict[str, tuple[np.dtype, tuple[int, ...]]] = {
    "object_index": (np.dtype(np.int32), ()),  # index into meta["object_names"]
    "points": (np.dtype(np.float32), (3,)),  # grasp point p
    "approach": (np.dtype(np.float32), (3,)),  # n, unit, outward normal at p
    "opening": (np.dtype(np.float32), (3,)),  # r, unit, orthogonal to n
    "depth": (np.dtype(np.float32), ()),  # d: the fingertips reach p - d n
    "width": (np.dtype(np.float32), ()),  # jaw separation once closed
    "q_c": (np.dtype(np.float32), ()),  # Q_c = Q_b * Q_fc
    "score": (np.dtype(np.float32), ()),  # score label in [0, 1]
}

META_REQUIRED = ("object_names", "T_world_obj", "T_world_cam", "intrinsics")
INTRINSICS_KEYS = ("width", "height", "fx", "fy", "cx", "cy")


def sample_key(scene_id: str, view_index: int) -> str:
    """The key of one view, ``{scene_id}_{view_index:02d}``: its tar member prefix."""
    return f"{scene_id}_{view_index:02d}"


def empty_grasps() -> dict[str, np.ndarray]:
    """A grasps dict with G = 0 (a scene without collision-free grasps)."""
    return {k: np.zeros((0, *shape), dtype=dt) for k, (dt, shape) in GRASP_FIELDS.items()}


@dataclass(frozen=True, eq=False, repr=False)
class SceneSample:
    """One camera view of one scene: the training cloud y_t, labels l_t, masks m_t (paper IV.B).

    Construction validates every field and raises :class:`SampleError` naming the sample and
    the field. The constructor is strict about dtypes (it never copies or casts); use
    :meth:`from_arrays` to cast. Arrays are shared, not copied: do not change them in place.

    Attributes:
        scene_id: scene name, e.g. ``"s00000123"``: 1 to 64 letters, digits, ``_`` and ``-``.
        view_index: camera shot index within the scene, >= 0.
        seed: the seed the scene was generated from, >= 0.
        split: ``"train"``, ``"val"`` or ``"test"``; a whole scene belongs to one split.
        points_world: (N, 3) float32, metres, world frame; N >= 1.
        labels: (N, 8) float32 ``[n, r, Q_b, score]`` (LABEL_* columns).
        masks: (N, 4) float32 in {0, 1} (MASK_* columns).
        point_source: (N,) int8 :class:`PointSource` values.
        segment_id: (N,) int16: -1 on the ground, else the index of the object in
            ``meta["object_names"]``.
        meta: JSON-serialisable dict with ``object_names`` (K,), ``T_world_obj`` (K x 4 x 4),
            ``T_world_cam`` (4 x 4), ``intrinsics`` {width, height, fx, fy, cx, cy} (pixels),
            plus free-form keys. Stored in canonical JSON form (tuples become lists).
        grasps: the scene's collision-free grasps, world frame: :data:`GRASP_FIELDS` arrays of
            first dimension G (G may be 0); extra arrays of first dimension G are allowed.
        rotation_mask: (N,) uint64 rotation sets (module docstring), or None; with it,
            ``meta["num_rotations"]`` is required.
    """

    scene_id: str
    view_index: int
    seed: int
    split: str
    points_world: np.ndarray
    labels: np.ndarray
    masks: np.ndarray
    point_source: np.ndarray
    segment_id: np.ndarray
    meta: dict[str, Any]
    grasps: dict[str, np.ndarray]
    rotation_mask: np.ndarray | None = None

    def __post_init__(self) -> None:
        self._check_ids()
        n = self._check_points()
        self._check_array("labels", self.labels, np.float32, (n, LABEL_DIM))
        self._check_array("masks", self.masks, np.float32, (n, MASK_DIM))
        self._check_array("point_source", self.point_source, np.int8, (n,))
        self._check_array("segment_id", self.segment_id, np.int16, (n,))
        object.__setattr__(self, "meta", self._check_meta())
        num_objects = len(self.meta["object_names"])
        self._check_labels_and_masks()
        self._check_sources(num_objects)
        self._check_grasps(num_objects)
        self._check_rotation_mask(n)

    def _check_rotation_mask(self, n: int) -> None:
        if self.rotation_mask is None:
            return
        self._check_array("rotation_mask", self.rotation_mask, np.uint64, (n,))
        R = self.meta.get("num_rotations")
        if isinstance(R, bool) or not isinstance(R, int) or not 1 <= R <= 64:
            raise self._fail(f"a rotation_mask needs meta['num_rotations'] in [1, 64], got {R!r}")
        supervised = self.masks[:, MASK_ROTATION] > 0.5
        if np.any(self.rotation_mask[~supervised]):
            raise self._fail("rotation_mask is set on points whose rotation is not supervised")
        if not np.all(self.rotation_mask[supervised] & np.uint64(1)):
            raise self._fail("rotation_mask lacks bit 0 (the label r) on a supervised point")
        if R < 64 and np.any(self.rotation_mask >> np.uint64(R)):
            raise self._fail(f"rotation_mask has bits beyond num_rotations = {R}")

    # ----------------------------------------------------------------------- constructors
    @classmethod
    def from_arrays(
        cls,
        *,
        scene_id: str,
        view_index: int,
        seed: int,
        split: str,
        points_world: Any,
        labels: Any,
        masks: Any,
        point_source: Any,
        segment_id: Any,
        meta: Mapping[str, Any],
        grasps: Mapping[str, Any] | None = None,
        rotation_mask: Any | None = None,
    ) -> SceneSample:
        """Build a sample, casting arrays to the schema dtypes and meta to plain JSON values.

        numpy arrays and scalars inside ``meta`` become lists and Python numbers; ``grasps=None``
        means no grasps (G = 0). Values are then validated as by the constructor.

        Raises:
            SampleError: when a value cannot be cast or fails validation.
        """
        key = f"{scene_id}_{view_index}"
        try:
            arrays = {
                "points_world": np.ascontiguousarray(points_world, dtype=np.float32),
                "labels": np.ascontiguousarray(labels, dtype=np.float32),
                "masks": np.ascontiguousarray(masks, dtype=np.float32),
                "point_source": _cast_int(point_source, np.int8, "point_source"),
                "segment_id": _cast_int(segment_id, np.int16, "segment_id"),
            }
            if rotation_mask is not None:
                arrays["rotation_mask"] = np.ascontiguousarray(rotation_mask, dtype=np.uint64)
            cast_grasps = empty_grasps()
            if grasps is not None:
                cast_grasps = {}
                for name, value in grasps.items():
                    dtype = GRASP_FIELDS[name][0] if name in GRASP_FIELDS else None
                    if dtype is not None and dtype.kind == "i":
                        cast_grasps[name] = _cast_int(value, dtype, f"grasps[{name!r}]")
                    else:
                        cast_grasps[name] = np.ascontiguousarray(value, dtype=dtype)
        except (TypeError, ValueError) as exc:
            raise SampleError(f"scene sample {key}: cannot cast arrays: {exc}") from exc
        return cls(
            scene_id=scene_id,
            view_index=int(view_index),
            seed=int(seed),
            split=split,
            meta=to_plain(dict(meta)),
            grasps=cast_grasps,
            **arrays,
        )

    # ----------------------------------------------------------------------- properties
    @property
    def key(self) -> str:
        """``{scene_id}_{view_index:02d}``: the sample's key in a shard."""
        return sample_key(self.scene_id, self.view_index)

    @property
    def num_points(self) -> int:
        """N, the number of points in the view's cloud."""
        return int(self.points_world.shape[0])

    @property
    def num_grasps(self) -> int:
        """The number of grasp labels stored with the sample."""
        return int(self.grasps["points"].shape[0])

    @property
    def object_names(self) -> list[str]:
        """The names of the scene's objects, in the order of the segment ids and object poses."""
        return list(self.meta["object_names"])

    def __repr__(self) -> str:
        return (
            f"SceneSample(key={self.key!r}, split={self.split!r}, seed={self.seed}, "
            f"num_points={self.num_points}, num_objects={len(self.meta['object_names'])}, "
            f"num_grasps={self.num_grasps})"
        )

    def __eq__(self, other: object) -> bool:
        """Exact equality of every field, including array dtypes."""
        if not isinstance(other, SceneSample):
            return NotImplemented
        scalars = ("scene_id", "view_index", "seed", "split")
        if any(getattr(self, k) != getattr(other, k) for k in scalars) or self.meta != other.meta:
            return False
        arrays = ("points_world", "labels", "masks", "point_source", "segment_id")
        if not all(_same_array(getattr(self, k), getattr(other, k)) for k in arrays):
            return False
        if (self.rotation_mask is None) != (other.rotation_mask is None):
            return False
        if (
            self.rotation_mask is not None
            and other.rotation_mask is not None
            and not _same_array(self.rotation_mask, other.rotation_mask)
        ):
            return False
        if self.grasps.keys() != other.grasps.keys():
            return False
        return all(_same_array(self.grasps[k], other.grasps[k]) for k in self.grasps)

    __hash__ = None  # type: ignore[assignment]  # holds arrays: not hashable

    # ----------------------------------------------------------------------- validation
    def _fail(self, message: str) -> SampleError:
        name = f"{self.scene_id}_{self.view_index}" if isinstance(self.scene_id, str) else "?"
        return SampleError(f"scene sample {name}: {message}")

    def _check_ids(self) -> None:
        if not isinstance(self.scene_id, str) or not _SCENE_ID_RE.match(self.scene_id):
            raise self._fail(
                "scene_id must be 1 to 64 letters, digits, '_' and '-' (it becomes a tar "
                f"member name), got {self.scene_id!r}"
            )
        for name in ("view_index", "seed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
                raise self._fail(f"{name} must be an integer >= 0, got {value!r}")
            object.__setattr__(self, name, int(value))
        if self.split not in SPLITS:
            raise self._fail(f"split must be one of {SPLITS}, got {self.split!r}")

    def _check_array(self, name: str, value: Any, dtype: Any, shape: tuple[int, ...]) -> None:
        if not isinstance(value, np.ndarray):
            raise self._fail(f"{name} must be a numpy array, got {type(value).__name__}")
        if value.dtype != np.dtype(dtype):
            raise self._fail(
                f"{name} must have dtype {np.dtype(dtype)}, got {value.dtype} "
                "(SceneSample.from_arrays casts)"
            )
        if value.shape != shape:
            raise self._fail(f"{name} must have shape {shape}, got {value.shape}")
        if value.dtype.kind == "f" and not np.all(np.isfinite(value)):
            bad = int(np.count_nonzero(~np.isfinite(value)))
            raise self._fail(f"{name} has {bad} NaN or infinite values")

    def _check_points(self) -> int:
        pts = self.points_world
        if not isinstance(pts, np.ndarray) or pts.ndim != 2 or pts.shape[1] != 3:
            shape = getattr(pts, "shape", None)
            raise self._fail(f"points_world must have shape (N, 3), got {shape}")
        n = int(pts.shape[0])
        if n == 0:
            raise self._fail("points_world is empty (N = 0); a generator should skip such views")
        self._check_array("points_world", pts, np.float32, (n, 3))
        return n

    def _check_meta(self) -> dict[str, Any]:
        if not isinstance(self.meta, Mapping):
            raise self._fail(f"meta must be a dict, got {type(self.meta).__name__}")
        try:
            meta = json.loads(json.dumps(dict(self.meta), allow_nan=False))
        except (TypeError, ValueError) as exc:
            raise self._fail(
                f"meta must be JSON-serialisable without NaN (use .tolist() for arrays): {exc}"
            ) from exc
        missing = [k for k in META_REQUIRED if k not in meta]
        if missing:
            raise self._fail(f"meta lacks the keys {missing} (required: {list(META_REQUIRED)})")
        names = meta["object_names"]
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise self._fail("meta['object_names'] must be a list of strings")
        poses = _float_array(meta["T_world_obj"])
        if poses is None or poses.shape != (len(names), 4, 4):
            raise self._fail(
                f"meta['T_world_obj'] must be one 4x4 pose per object ({len(names)}, 4, 4), "
                f"got shape {None if poses is None else poses.shape}"
            )
        cam = _float_array(meta["T_world_cam"])
        if cam is None or cam.shape != (4, 4):
            raise self._fail("meta['T_world_cam'] must be a 4x4 pose")
        bottom = np.array([0.0, 0.0, 0.0, 1.0])
        if not np.allclose(poses[..., 3, :], bottom) or not np.allclose(cam[3], bottom):
            raise self._fail("poses in meta must be homogeneous (last row [0, 0, 0, 1])")
        intr = meta["intrinsics"]
        if not isinstance(intr, dict) or any(k not in intr for k in INTRINSICS_KEYS):
            raise self._fail(f"meta['intrinsics'] must be a dict with keys {INTRINSICS_KEYS}")
        for k in INTRINSICS_KEYS:
            if isinstance(intr[k], bool) or not isinstance(intr[k], int | float):
                raise self._fail(f"meta['intrinsics'][{k!r}] must be a number")
        if min(intr["width"], intr["height"], intr["fx"], intr["fy"]) <= 0:
            raise self._fail("meta['intrinsics'] width, height, fx and fy must be > 0")
        return meta

    def _check_labels_and_masks(self) -> None:
        m, lab = self.masks, self.labels
        if not np.all((m == 0.0) | (m == 1.0)):
            raise self._fail("masks must be 0 or 1")
        q_b = lab[:, LABEL_CATEGORY]
        if not np.all((q_b == 0.0) | (q_b == 1.0)):
            raise self._fail("labels[:, LABEL_CATEGORY] (Q_b) must be 0 or 1")
        score = lab[:, LABEL_SCORE]
        if np.any(score < 0.0) or np.any(score > 1.0):
            raise self._fail("labels[:, LABEL_SCORE] (score) must lie in [0, 1]")
        sup_n = m[:, MASK_NORMAL] == 1.0
        sup_r = m[:, MASK_ROTATION] == 1.0
        if np.any(sup_r & ~sup_n):
            # eq. 8 projects the predicted r with the normal label: it must be supervised too
            raise self._fail("points with m_rotation = 1 must also have m_normal = 1")
        n = lab[:, LABEL_NORMAL].astype(np.float64)
        r = lab[:, LABEL_ROTATION].astype(np.float64)
        if np.any(np.abs(np.linalg.norm(n[sup_n], axis=1) - 1.0) > _UNIT_TOL):
            raise self._fail("normal labels must be unit vectors where m_normal = 1")
        if np.any(np.abs(np.linalg.norm(r[sup_r], axis=1) - 1.0) > _UNIT_TOL):
            raise self._fail("rotation labels must be unit vectors where m_rotation = 1")
        if np.any(np.abs(np.sum(n[sup_r] * r[sup_r], axis=1)) > _UNIT_TOL):
            raise self._fail("rotation labels must be orthogonal to the normal labels")

    def _check_sources(self, num_objects: int) -> None:
        src, seg = self.point_source, self.segment_id
        if np.any(src < 0) or np.any(src >= NUM_POINT_SOURCES):
            raise self._fail(f"point_source values must be in 0..{NUM_POINT_SOURCES - 1}")
        if np.any(seg < -1) or np.any(seg >= num_objects):
            raise self._fail(f"segment_id values must be in -1..{num_objects - 1}")
        if np.any((src == PointSource.GROUND) != (seg == -1)):
            raise self._fail("segment_id must be -1 exactly on the ground points (point_source 0)")

    def _check_grasps(self, num_objects: int) -> None:
        if not isinstance(self.grasps, Mapping):
            raise self._fail(f"grasps must be a dict of arrays, got {type(self.grasps).__name__}")
        missing = [k for k in GRASP_FIELDS if k not in self.grasps]
        if missing:
            raise self._fail(f"grasps lacks {missing} (empty_grasps() gives G = 0)")
        g = self.grasps["points"].shape[0] if isinstance(self.grasps["points"], np.ndarray) else -1
        for name, (dtype, shape) in GRASP_FIELDS.items():
            self._check_array(f"grasps[{name!r}]", self.grasps[name], dtype, (g, *shape))
        for name, value in self.grasps.items():
            if name in GRASP_FIELDS:
                continue
            if not isinstance(name, str) or not re.match(r"^[A-Za-z0-9_]+$", name):
                raise self._fail(f"grasps key {name!r} must be letters, digits and '_'")
            if not isinstance(value, np.ndarray) or value.dtype.kind not in "biuf":
                raise self._fail(f"grasps[{name!r}] must be a numeric numpy array")
            if value.ndim == 0 or value.shape[0] != g:
                raise self._fail(f"grasps[{name!r}] must have first dimension G = {g}")
        idx = self.grasps["object_index"]
        if np.any(idx < 0) or np.any(idx >= num_objects):
            raise self._fail(f"grasps['object_index'] must be in 0..{num_objects - 1}")
        for name in ("approach", "opening"):
            norms = np.linalg.norm(self.grasps[name].astype(np.float64), axis=1)
            if np.any(np.abs(norms - 1.0) > _UNIT_TOL):
                raise self._fail(f"grasps[{name!r}] must be unit vectors")
        score = self.grasps["score"]
        if np.any(score < 0.0) or np.any(score > 1.0):
            raise self._fail("grasps['score'] must lie in [0, 1]")


# ----------------------------------------------------------------------------------- helpers
def _same_array(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b)


def _float_array(value: Any) -> np.ndarray | None:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    return arr if np.all(np.isfinite(arr)) else None


def _cast_int(value: Any, dtype: Any, name: str) -> np.ndarray:
    """Cast to an integer dtype, refusing values that would wrap around or lose a fraction."""
    arr = np.asarray(value)
    info = np.iinfo(dtype)
    if arr.dtype.kind == "f" and (not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr))):
        raise ValueError(f"{name} holds non-integer values")
    if arr.size and (arr.min() < info.min or arr.max() > info.max):
        raise ValueError(f"{name} has values outside the {np.dtype(dtype)} range")
    return np.ascontiguousarray(arr, dtype=dtype)
