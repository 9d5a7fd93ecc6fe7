"""Reading prediction inputs: point clouds, depth images and camera intrinsics from files."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from graspnet2.geometry.camera import CameraError, CameraIntrinsics
from graspnet2.inference.errors import InputFileError

#: Suffixes read as point clouds (metres, scene frame).
CLOUD_SUFFIXES = (".ply", ".pcd", ".xyz", ".txt", ".npz")
#: Suffixes read as depth images.
DEPTH_SUFFIXES = (".png", ".tif", ".tiff")
#: Suffixes whose content decides: an (N, 3) array is a cloud, an (H, W) array a depth image.
ARRAY_SUFFIXES = (".npy",)
INPUT_KINDS = ("auto", "cloud", "depth")


def _existing(path: str | Path, what: str) -> Path:
    path = Path(path)
    if not path.exists():
        raise InputFileError(f"{what} file {path} does not exist")
    if not path.is_file():
        raise InputFileError(f"{what} path {path} is not a file")
    return path


def input_kind(path: str | Path, kind: str = "auto") -> str:
    """``"cloud"`` or ``"depth"`` for an input file (``kind`` forces one).

    Raises:
        InputFileError: missing file, unknown suffix, or an ``.npy`` of another shape.
    """
    if kind not in INPUT_KINDS:
        raise InputFileError(f"input_type must be one of {INPUT_KINDS}, got {kind!r}")
    path = _existing(path, "input")
    if kind != "auto":
        return kind
    suffix = path.suffix.lower()
    if suffix in CLOUD_SUFFIXES:
        return "cloud"
    if suffix in DEPTH_SUFFIXES:
        return "depth"
    if suffix in ARRAY_SUFFIXES:
        shape = _npy_shape(path)
        if len(shape) == 2 and shape[1] == 3:
            return "cloud"
        looks_like_cloud = len(shape) == 2 and min(shape) <= MAX_CLOUD_COLUMNS
        if looks_like_cloud:  # (N, 4), (N, 2), (3, N): a cloud of the wrong layout
            raise InputFileError(f"{path} holds an array of shape {shape}: {_cloud_hint(shape)}")
        if (len(shape) == 2 or (len(shape) == 3 and shape[2] == 1)) and min(shape[:2]) > 1:
            return "depth"
        raise InputFileError(
            f"{path} holds an array of shape {shape}: expected (N, 3) points or an (H, W) "
            "depth image"
        )
    known = sorted(CLOUD_SUFFIXES + DEPTH_SUFFIXES + ARRAY_SUFFIXES)
    raise InputFileError(f"unknown input file type {suffix!r} of {path}; supported: {known}")


#: An .npy with a side this short is a point array, not a depth image (no camera is 8 pixels
#: wide), so its shape is reported as a cloud's, not taken for an image without intrinsics.
MAX_CLOUD_COLUMNS = 8


def _cloud_hint(shape: tuple[int, ...]) -> str:
    """What to do with a point array that is not (N, 3)."""
    if len(shape) == 2 and shape[0] == 3 and shape[1] != 3:
        return "a cloud must be (N, 3) rows of x, y, z metres; this looks transposed: save points.T"
    if len(shape) == 2 and shape[1] > 3:
        return (
            f"a cloud must be (N, 3) x, y, z metres; this has {shape[1]} columns (colours, "
            "intensity or normals after x, y, z?): save points[:, :3]"
        )
    if len(shape) == 2 and shape[1] < 3:
        return f"a cloud must be (N, 3) x, y, z metres; this has only {shape[1]} column(s)"
    return "a cloud must be (N, 3) x, y, z metres"


_NPY_MAGIC = b"\x93NUMPY"
_ZIP_MAGIC = b"PK\x03\x04"


def load_array_file(path: Path, mmap: bool = False) -> Any:
    """``np.load`` of a .npy / .npz without unpickling: a file that is not a plain array is
    named as such (numpy's own message advises ``allow_pickle=True``, which would run code
    from the file, and it is no help for a file that is not an array at all).

    Raises:
        InputFileError: not a .npy / .npz file, or one holding pickled objects.
    """
    with open(path, "rb") as handle:
        head = handle.read(len(_NPY_MAGIC))
    expected = _ZIP_MAGIC if path.suffix.lower() == ".npz" else _NPY_MAGIC
    if not head.startswith(expected[: len(head)]) or len(head) < len(expected):
        raise InputFileError(
            f"{path} is not a readable {path.suffix} array file (it lacks the "
            f"{path.suffix} header): save arrays with np.save / np.savez"
        )
    try:
        return np.load(path, mmap_mode="r" if mmap else None, allow_pickle=False)
    except ValueError as exc:
        if "pickle" not in str(exc) and "Python objects" not in str(exc):
            raise
        raise InputFileError(
            f"{path} holds pickled Python objects, not a plain numeric array; input files "
            "are never unpickled (that would run code from the file): save the array itself, "
            "e.g. np.save(path, np.asarray(points, dtype=np.float32))"
        ) from exc


def _npy_shape(path: Path) -> tuple[int, ...]:
    try:
        return tuple(load_array_file(path, mmap=True).shape)
    except InputFileError:
        raise
    except (OSError, ValueError) as exc:
        raise InputFileError(f"cannot read {path} as a .npy array: {exc}") from exc


def load_cloud(path: str | Path) -> np.ndarray:
    """An (N, 3) float64 cloud from .npy / .npz (key ``points``, or the only array), .ply /
    .pcd (open3d) or .xyz / .txt (whitespace columns x y z ...).

    Raises:
        InputFileError: missing, unreadable, empty, or not (N, 3).
    """
    path = _existing(path, "cloud")
    suffix = path.suffix.lower()
    try:
        if suffix == ".npy":
            points = load_array_file(path)
        elif suffix == ".npz":
            with load_array_file(path) as data:
                keys = list(data.keys())
                key = next((k for k in ("points", "points_scene", "xyz") if k in keys), None)
                if key is None and len(keys) == 1:
                    key = keys[0]
                if key is None:
                    raise InputFileError(
                        f"{path} holds arrays {keys}: name the cloud 'points' (N, 3)"
                    )
                points = data[key]
        elif suffix in (".ply", ".pcd"):
            points = _read_open3d(path)
        elif suffix in (".xyz", ".txt"):
            points = np.loadtxt(path, ndmin=2)[:, :3]
        else:
            raise InputFileError(
                f"unknown cloud file type {suffix!r} of {path}; supported: "
                f"{sorted(CLOUD_SUFFIXES + ARRAY_SUFFIXES)}"
            )
    except InputFileError:
        raise
    except (OSError, ValueError, IndexError) as exc:
        raise InputFileError(f"cannot read the cloud in {path}: {exc}") from exc
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputFileError(
            f"the cloud in {path} has shape {points.shape}: {_cloud_hint(points.shape)}"
        )
    if len(points) == 0:
        raise InputFileError(f"the cloud in {path} is empty")
    if not np.issubdtype(points.dtype, np.floating):
        raise InputFileError(f"the cloud in {path} has dtype {points.dtype}; expected float metres")
    return points.astype(np.float64)


def _read_open3d(path: Path) -> np.ndarray:
    try:
        import open3d as o3d
    except ImportError as exc:
        raise InputFileError(
            f"reading {path.suffix} files needs open3d, which fails to import: {exc}"
        ) from exc
    cloud = o3d.io.read_point_cloud(path)
    points = np.asarray(cloud.points)
    if len(points) == 0:
        raise InputFileError(f"{path} is unreadable or holds no points")
    return points


def load_depth(path: str | Path) -> np.ndarray:
    """A depth image (H, W) as stored: a 16-bit PNG / TIFF (integer units, e.g. millimetres)
    or an .npy (float metres or integers).

    Raises:
        InputFileError: missing, unreadable or not a single-channel image.
    """
    path = _existing(path, "depth image")
    suffix = path.suffix.lower()
    try:
        if suffix == ".npy":
            image = load_array_file(path)
        elif suffix in DEPTH_SUFFIXES:
            from PIL import Image

            with Image.open(path) as im:
                image = np.array(im)
        else:
            raise InputFileError(
                f"unknown depth image type {suffix!r} of {path}; supported: "
                f"{sorted(DEPTH_SUFFIXES + ARRAY_SUFFIXES)}"
            )
    except InputFileError:
        raise
    except Exception as exc:  # PIL raises several unrelated types for a bad file
        raise InputFileError(f"cannot read the depth image {path}: {exc}") from exc
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim != 2:
        raise InputFileError(
            f"the depth image {path} has shape {image.shape}: expected one channel (H, W) "
            "(a colour image is not a depth image)"
        )
    return image


def intrinsics_from_dict(values: dict[str, Any], where: str = "intrinsics") -> CameraIntrinsics:
    """CameraIntrinsics from ``{width, height, fx, fy, cx, cy}`` or ``{width, height, K}``
    (a 3 x 3 camera matrix); an ``intrinsics`` sub-mapping is looked into.

    Raises:
        InputFileError: missing keys or invalid values.
    """
    if isinstance(values.get("intrinsics"), dict):
        values = values["intrinsics"]
    values = dict(values)
    if "K" in values:
        K = np.asarray(values.pop("K"), dtype=np.float64)
        if K.shape != (3, 3):
            raise InputFileError(f"{where}: K must be 3 x 3, got shape {K.shape}")
        values.update(fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2])
    required = ("width", "height", "fx", "fy", "cx", "cy")
    missing = [k for k in required if values.get(k) is None]
    if missing:
        raise InputFileError(
            f"{where}: missing {missing}; give width, height, fx, fy, cx, cy in pixels "
            "(or width, height and a 3 x 3 K)"
        )
    try:
        return CameraIntrinsics(**{k: values[k] for k in required})
    except (CameraError, TypeError, ValueError) as exc:
        raise InputFileError(f"{where}: {exc}") from exc


def load_intrinsics(path: str | Path) -> CameraIntrinsics:
    """CameraIntrinsics from a JSON file (see :func:`intrinsics_from_dict`)."""
    path = _existing(path, "intrinsics")
    try:
        values = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputFileError(f"cannot read intrinsics {path} as JSON: {exc}") from exc
    if not isinstance(values, dict):
        raise InputFileError(f"intrinsics {path} must hold a JSON object")
    return intrinsics_from_dict(values, str(path))
