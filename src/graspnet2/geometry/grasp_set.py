"""Predicted grasps as a typed, sorted set: poses, the paper's (p, n, r, d), width, scores.

Conventions (metres, unit vectors; see ``geometry/grasp.py``):

* ``poses`` (K, 4, 4) ``T_frame_grasp``: origin at the fingertip midpoint ``p - d n``, x = r (the
  opening axis), z = -n (the approach direction), y = z x x.
* ``points`` p, ``approach`` n (the outward surface normal: the gripper travels along -n),
  ``opening`` r (orthogonal to n; r and -r are the same grasp), ``depth`` d (eq. 4).
* ``width``: finger separation the grasp needs (the maximum opening unless measured).
* ``score`` (predicted quality, P_score) and ``category_prob`` (P_category), in [0, 1].
* ``rank_key``: what a predictor ordered the set by, best first (``PredictorConfig.rank_by``:
  by default P_category x the rotation confidence), or None for a set that
  :meth:`GraspSet.create` sorted by score.

Files: ``.npz`` (exact round trip) and ``.json`` (one record per grasp; floats are written with
Python's shortest round-tripping repr, so float64 values survive too). Exports for other tools:

* ACRONYM (``grasps/transforms`` (K, 4, 4), object/scene frame, gripper base at the origin): the
  Franka hand frame has the same axes as ours (x opening, z approach) but its origin is the
  hand base, :data:`FRANKA_HAND_TO_TCP_M` = 0.1034 m behind the point between the fingertips
  along z (Franka's flange-free TCP offset; ACRONYM's gripper marker draws the fingertip ends at
  z = 0.1122 m). So ``T_acronym = T_grasp @ Trans(0, 0, -offset)``.
* GraspNet-1Billion (graspnetAPI ``GraspGroup`` array (K, 17)): ``[score, width, height, depth,
  R (9, row-major), t (3), object_id]``. graspnetAPI's gripper frame has x = approach, y =
  the closing axis, z = x x y, and its origin is the grasp point, the fingertips reaching
  ``depth`` along +x (``plot_gripper_pro_max``: fingers span x in [-depth_base, depth]). In our
  terms ``R = [-n, r, -n x r]`` (columns), ``t = p`` and ``depth = d``.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, overload

import numpy as np

from graspnet2.atomic import atomic_open, atomic_write_json
from graspnet2.exceptions import GraspSetError
from graspnet2.geometry.grasp import GraspBatch
from graspnet2.validation import checked, frozen_config, spec

GRASP_SET_FORMAT = "graspnet2.grasp_set"
GRASP_SET_VERSION = 1
#: Franka Panda: hand frame (ACRONYM's gripper origin) to the point between the fingertips, z, m.
FRANKA_HAND_TO_TCP_M = 0.1034
#: graspnetAPI's default grasp "height" (gripper thickness along its z), metres.
GRASPNET1B_HEIGHT_M = 0.02
#: Length of a graspnetAPI GraspGroup row.
GRASPNET1B_ARRAY_LEN = 17

_VECTORS = ("points", "approach", "opening")
_SCALARS = ("depth", "width", "score", "category_prob")
_FIELDS = ("poses", *_VECTORS, *_SCALARS)


@dataclass(frozen=True, eq=False)
class Grasp:
    """One grasp of a :class:`GraspSet` (conventions in the module docstring).

    Attributes:
        pose: (4, 4) T_frame_grasp.
        point: (3,) p, metres.
        approach: (3,) n.
        opening: (3,) r.
        depth: d, metres.
        width: finger separation, metres.
        score: predicted quality.
        category_prob: predicted probability of the "grasp" category.
        frame: name of the frame of pose and vectors.
        rank_key: the key its set was ordered by (None: the set has none).
    """

    pose: np.ndarray
    point: np.ndarray
    approach: np.ndarray
    opening: np.ndarray
    depth: float
    width: float
    score: float
    category_prob: float
    frame: str = "scene"
    rank_key: float | None = None


@frozen_config(GraspSetError, coerce=True, eq=False)
class GraspSet:
    """K grasps in one frame, normally sorted by decreasing score (:meth:`create` sorts).

    Build with :meth:`create` from (p, n, r, d) or with the constructor from complete arrays
    (validated, not re-sorted). Attributes as the module docstring; all float64. Two more
    describe how the set came about:

    Attributes:
        rank_key: (K,) the key the predictor ordered the set by, best first (a set re-sorted
            by :meth:`top` keeps each grasp's key, in score order): the predictor's
            ``PredictorConfig.rank_by`` key plus its height term (grasps demoted for an unseen
            fingertip keep their key and come last); None where no predictor ordered the set
            (:meth:`create` sorts by score).
        below_threshold: no grasp passed the predictor's category threshold, so these are the
            best ones below it (ranked as usual): use them knowing the network doubts them.
        note: why the set is empty or below threshold, in words ("" when neither).
    """

    poses: np.ndarray = field(metadata=spec(shape=("K", 4, 4)))  # K grasps in every array
    points: np.ndarray = field(metadata=spec(shape=("K", 3)))
    approach: np.ndarray = field(metadata=spec(shape=("K", 3)))
    opening: np.ndarray = field(metadata=spec(shape=("K", 3)))
    depth: np.ndarray = field(metadata=spec(shape=("K",)))
    width: np.ndarray = field(metadata=spec(shape=("K",)))
    score: np.ndarray = field(metadata=spec(shape=("K",)))
    category_prob: np.ndarray = field(metadata=spec(shape=("K",)))
    rank_key: np.ndarray | None = field(default=None, metadata=spec(shape=("K",)))
    frame: str = checked("scene", nonempty=True)
    below_threshold: bool = checked(False)
    note: str = checked("")

    # ----------------------------------------------------------------- constructors
    @classmethod
    def create(
        cls,
        points: np.ndarray,
        approach: np.ndarray,
        opening: np.ndarray,
        depth: np.ndarray | float,
        width: np.ndarray | float,
        score: np.ndarray,
        category_prob: np.ndarray | None = None,
        frame: str = "scene",
    ) -> GraspSet:
        """Grasps from (p, n, r, d): normalises n, orthogonalises r, computes the poses and
        sorts by decreasing score (stable).

        Raises:
            GraspSetError: on inconsistent shapes or degenerate vectors.
        """
        try:
            batch = GraspBatch.create(
                np.asarray(points, np.float64).reshape(-1, 3),
                np.asarray(approach, np.float64).reshape(-1, 3),
                np.asarray(opening, np.float64).reshape(-1, 3),
                depth,
            )
        except ValueError as exc:
            raise GraspSetError(f"invalid grasps: {exc}") from exc
        K = len(batch)
        score = np.asarray(score, dtype=np.float64).reshape(-1)
        prob = score if category_prob is None else np.asarray(category_prob, np.float64)
        width = np.broadcast_to(np.asarray(width, dtype=np.float64), (K,))
        if score.shape != (K,) or prob.reshape(-1).shape != (K,):
            raise GraspSetError(f"score and category_prob must have shape ({K},)")
        order = np.argsort(-score, kind="stable")
        return cls(
            poses=batch.poses()[order],
            points=batch.points[order],
            approach=batch.approach[order],
            opening=batch.opening[order],
            depth=batch.depth[order],
            width=width[order],
            score=score[order],
            category_prob=prob.reshape(-1)[order],
            frame=frame,
        )

    @classmethod
    def empty(cls, frame: str = "scene", note: str = "") -> GraspSet:
        """A set with no grasps; ``note`` says why."""
        return cls(
            poses=np.zeros((0, 4, 4)),
            points=np.zeros((0, 3)),
            approach=np.zeros((0, 3)),
            opening=np.zeros((0, 3)),
            depth=np.zeros(0),
            width=np.zeros(0),
            score=np.zeros(0),
            category_prob=np.zeros(0),
            frame=frame,
            note=note,
        )

    @classmethod
    def from_arrays(
        cls,
        arrays: dict[str, Any],
        frame: str = "scene",
        below_threshold: bool = False,
        note: str = "",
    ) -> GraspSet:
        """From a mapping holding every field (e.g. an .npz); unknown keys are ignored."""
        missing = [k for k in _FIELDS if k not in arrays]
        if missing:
            raise GraspSetError(f"grasp arrays lack {missing}")
        key = arrays.get("rank_key")  # absent from files written before it
        return cls(
            **{k: np.asarray(arrays[k]) for k in _FIELDS},
            rank_key=None if key is None else np.asarray(key),
            frame=frame,
            below_threshold=below_threshold,
            note=note,
        )

    def with_status(self, below_threshold: bool, note: str) -> GraspSet:
        """The same grasps with another :attr:`below_threshold` and :attr:`note`."""
        return dataclasses.replace(self, below_threshold=below_threshold, note=note)

    # ----------------------------------------------------------------- access
    def __len__(self) -> int:
        return int(self.poses.shape[0])

    @overload
    def __getitem__(self, index: int | np.integer) -> Grasp: ...
    @overload
    def __getitem__(self, index: slice | np.ndarray) -> GraspSet: ...
    def __getitem__(self, index: int | np.integer | slice | np.ndarray) -> Grasp | GraspSet:
        """An int gives one :class:`Grasp`; a slice, index or boolean array a :class:`GraspSet`."""
        if isinstance(index, (int, np.integer)):
            k = int(index)
            if not -len(self) <= k < len(self):
                raise GraspSetError(f"grasp index {k} out of range for {len(self)} grasps")
            return Grasp(
                pose=self.poses[k].copy(),
                point=self.points[k].copy(),
                approach=self.approach[k].copy(),
                opening=self.opening[k].copy(),
                depth=float(self.depth[k]),
                width=float(self.width[k]),
                score=float(self.score[k]),
                category_prob=float(self.category_prob[k]),
                frame=self.frame,
                rank_key=None if self.rank_key is None else float(self.rank_key[k]),
            )
        idx = np.arange(len(self))[index]
        key = None if self.rank_key is None else self.rank_key[idx]
        return dataclasses.replace(
            self, **{k: getattr(self, k)[idx] for k in _FIELDS}, rank_key=key
        )

    def best(self) -> Grasp:
        """The grasp with the largest predicted score (the one the paper executes).

        Raises:
            GraspSetError: when the set is empty.
        """
        if not len(self):
            why = f" ({self.note})" if self.note else ""
            raise GraspSetError(
                f"no grasps were predicted{why}: check that the cloud shows graspable objects "
                "standing on the ground plane, or disable collision filtering"
            )
        return self[int(np.argmax(self.score))]

    def first(self, k: int) -> GraspSet:
        """The first ``k`` grasps in the set's own order (a predictor's ``rank_by``: the ones a
        robot would execute first), unlike :meth:`top`, which re-sorts by score.
        """
        return self[: max(int(k), 0)]

    def top(self, k: int) -> GraspSet:
        """The ``k`` highest-scoring grasps, by decreasing score."""
        order = np.argsort(-self.score, kind="stable")[: max(int(k), 0)]
        return self[order]

    def ordering_key(self) -> np.ndarray:
        """(K,) what the set is ordered by: ``rank_key`` where a predictor set it, else the
        score (what a re-ranking stage combines with its own judgement).
        """
        return self.score if self.rank_key is None else self.rank_key

    def grasp_batch(self) -> GraspBatch:
        """The (p, n, r, d) of the grasps as a :class:`graspnet2.geometry.GraspBatch`."""
        return GraspBatch(self.points, self.approach, self.opening, self.depth)

    def transformed(self, T_new_frame: np.ndarray, frame: str) -> GraspSet:
        """The same grasps in another frame, given the (4, 4) pose of this frame in it."""
        T = np.asarray(T_new_frame, dtype=np.float64)
        if T.shape != (4, 4):
            raise GraspSetError(f"T_new_frame must have shape (4, 4), got {T.shape}")
        R, t = T[:3, :3], T[:3, 3]
        return dataclasses.replace(
            self,
            poses=T[None] @ self.poses,
            points=self.points @ R.T + t,
            approach=self.approach @ R.T,
            opening=self.opening @ R.T,
            frame=frame,
        )

    # ----------------------------------------------------------------- files
    def save(self, path: str | Path) -> Path:
        """Write ``.npz`` (exact) or ``.json``, chosen by the suffix; atomic.

        Raises:
            GraspSetError: for another suffix.
        """
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.suffix == ".npz":
            meta = json.dumps(self._meta())
            with atomic_open(path, "wb") as f:
                np.savez(f, meta=np.array(meta), **self._arrays())
        elif path.suffix == ".json":
            atomic_write_json(path, self.to_json_dict(), indent=1)
        else:
            raise GraspSetError(f"cannot save grasps as {path.name!r}: use a .npz or .json path")
        return path

    @classmethod
    def load(cls, path: str | Path) -> GraspSet:
        """Read a file written by :meth:`save`.

        Raises:
            GraspSetError: when the file is missing, unreadable or not a grasp set.
        """
        path = Path(path)
        if not path.is_file():
            raise GraspSetError(f"grasp file {path} does not exist")
        try:
            if path.suffix == ".npz":
                with np.load(path, allow_pickle=False) as data:
                    meta = json.loads(str(data["meta"])) if "meta" in data else {}
                    cls._check_meta(meta, path)
                    return cls.from_arrays(dict(data), **cls._status_of(meta))
            if path.suffix == ".json":
                return cls.from_json_dict(json.loads(path.read_text()), str(path))
        except GraspSetError:
            raise
        except (OSError, ValueError, KeyError) as exc:
            raise GraspSetError(f"cannot read grasps from {path}: {exc}") from exc
        raise GraspSetError(f"unknown grasp file type {path.suffix!r}: expected .npz or .json")

    def _arrays(self) -> dict[str, np.ndarray]:
        """Every per-grasp array by its field name (``rank_key`` where the set has one)."""
        arrays = {k: getattr(self, k) for k in _FIELDS}
        if self.rank_key is not None:
            arrays["rank_key"] = self.rank_key
        return arrays

    def to_json_dict(self) -> dict[str, Any]:
        """The JSON form: metadata and one record per grasp."""
        records = [
            {
                "pose": self.poses[k].tolist(),
                "point": self.points[k].tolist(),
                "approach": self.approach[k].tolist(),
                "opening": self.opening[k].tolist(),
                "depth": float(self.depth[k]),
                "width": float(self.width[k]),
                "score": float(self.score[k]),
                "category_prob": float(self.category_prob[k]),
                **({} if self.rank_key is None else {"rank_key": float(self.rank_key[k])}),
            }
            for k in range(len(self))
        ]
        return {**self._meta(), "grasps": records}

    @classmethod
    def from_json_dict(cls, data: dict[str, Any], where: str = "grasps") -> GraspSet:
        """Inverse of :meth:`to_json_dict`."""
        cls._check_meta(data, where)
        records = data.get("grasps")
        if not isinstance(records, list):
            raise GraspSetError(f"{where}: no 'grasps' list")
        status = cls._status_of(data)
        if not records:
            return cls.empty(status["frame"], status["note"])
        singular = {"poses": "pose", "points": "point"}
        arrays = {k: np.array([rec[singular.get(k, k)] for rec in records]) for k in _FIELDS}
        if all("rank_key" in rec for rec in records):
            arrays["rank_key"] = np.array([rec["rank_key"] for rec in records])
        return cls.from_arrays(arrays, **status)

    @staticmethod
    def _status_of(meta: dict[str, Any]) -> dict[str, Any]:
        """frame, below_threshold and note of a file's metadata (version 1 files lack the
        last two).
        """
        return {
            "frame": meta.get("frame", "scene"),
            "below_threshold": bool(meta.get("below_threshold", False)),
            "note": str(meta.get("note", "")),
        }

    def _meta(self) -> dict[str, Any]:
        return {
            "format": GRASP_SET_FORMAT,
            "version": GRASP_SET_VERSION,
            "frame": self.frame,
            "below_threshold": self.below_threshold,
            "note": self.note,
            "num_grasps": len(self),
            "conventions": (
                "metres; pose = T_frame_grasp with origin at the fingertips p - d n, x = r "
                "(opening), z = -n (approach); best first by the predictor's "
                "PredictorConfig.rank_by (by default category_prob x the rotation confidence), "
                "whose value each grasp holds as rank_key when a predictor made the set"
            ),
        }

    @staticmethod
    def _check_meta(meta: dict[str, Any], where: Any) -> None:
        if meta.get("format") != GRASP_SET_FORMAT:
            raise GraspSetError(
                f"{where} is not a graspnet2 grasp set (format {meta.get('format')!r})"
            )
        if int(meta.get("version", -1)) > GRASP_SET_VERSION:
            raise GraspSetError(
                f"{where} has grasp-set version {meta.get('version')}; this graspnet2 reads up "
                f"to {GRASP_SET_VERSION}: upgrade graspnet2"
            )

    # ----------------------------------------------------------------- exports
    def acronym_transforms(self, hand_offset_m: float = FRANKA_HAND_TO_TCP_M) -> np.ndarray:
        """(K, 4, 4) poses of an ACRONYM-style gripper base: ours moved ``hand_offset_m`` back
        along the approach axis (z). See the module docstring.
        """
        offset = np.eye(4)
        offset[2, 3] = -float(hand_offset_m)
        return self.poses @ offset

    def save_acronym(self, path: str | Path, hand_offset_m: float = FRANKA_HAND_TO_TCP_M) -> Path:
        """Write ACRONYM's grasp keys: ``grasps/transforms`` (K, 4, 4), ``grasps/qualities/
        graspnet2/score`` and ``.../category_prob`` (K,), ``grasps/width`` (K,) and
        ``gripper/hand_offset_m``. An ``.h5`` path is written with h5py (when installed) in
        ACRONYM's group layout; any other path as an ``.npz`` whose keys are those paths.
        """
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        data = {
            "grasps/transforms": self.acronym_transforms(hand_offset_m),
            "grasps/qualities/graspnet2/score": self.score,
            "grasps/qualities/graspnet2/category_prob": self.category_prob,
            "grasps/width": self.width,
            "gripper/hand_offset_m": np.float64(hand_offset_m),
        }
        if path.suffix in (".h5", ".hdf5"):
            try:
                import h5py
            except ImportError as exc:
                raise GraspSetError(
                    f"writing {path.name} needs h5py (pip install h5py), or use an .npz path"
                ) from exc
            with h5py.File(path, "w") as f:
                for key, value in data.items():
                    f[key] = value
            return path
        with atomic_open(path, "wb") as f:
            np.savez(f, **data)
        return path

    def graspnet1b_array(
        self, height_m: float = GRASPNET1B_HEIGHT_M, object_id: int = -1
    ) -> np.ndarray:
        """(K, 17) float64 rows of a graspnetAPI ``GraspGroup`` (see the module docstring)."""
        a = -self.approach
        R = np.stack([a, self.opening, np.cross(a, self.opening)], axis=-1)  # columns
        out = np.empty((len(self), GRASPNET1B_ARRAY_LEN))
        out[:, 0] = self.score
        out[:, 1] = self.width
        out[:, 2] = height_m
        out[:, 3] = self.depth
        out[:, 4:13] = R.reshape(-1, 9)
        out[:, 13:16] = self.points
        out[:, 16] = object_id
        return out

    @classmethod
    def from_graspnet1b_array(
        cls, array: np.ndarray, category_prob: np.ndarray | None = None, frame: str = "scene"
    ) -> GraspSet:
        """Inverse of :meth:`graspnet1b_array` (the height and object id are dropped)."""
        g = np.asarray(array, dtype=np.float64)
        if g.ndim != 2 or g.shape[1] != GRASPNET1B_ARRAY_LEN:
            raise GraspSetError(f"a GraspGroup array has shape (K, 17), got {g.shape}")
        R = g[:, 4:13].reshape(-1, 3, 3)
        return cls.create(
            points=g[:, 13:16],
            approach=-R[:, :, 0],
            opening=R[:, :, 1],
            depth=g[:, 3],
            width=g[:, 1],
            score=g[:, 0],
            category_prob=category_prob,
            frame=frame,
        )

    def save_graspnet1b(
        self, path: str | Path, height_m: float = GRASPNET1B_HEIGHT_M, object_id: int = -1
    ) -> Path:
        """Write the GraspGroup array as ``.npy`` (``GraspGroup().from_npy(path)`` reads it)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_open(path, "wb") as f:
            np.save(f, self.graspnet1b_array(height_m, object_id).astype(np.float32))
        return path
