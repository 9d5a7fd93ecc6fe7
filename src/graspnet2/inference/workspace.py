"""Where the network looks: the ground plane, what stands on it, and windows the size it trained on.

The network was trained on clouds of one square xy window (the 200 mm tote crop of the scene
generator, ``PreprocessConfig.window_m``), resampled to 8192 points. Fed a wider cloud it sees
the objects at a fraction of that density and the ground at scales it never met, and answers
with nothing. So a scene-frame cloud is first read as a workspace:

1. **the ground plane**: among the points within ``ground_search_m`` of z = 0 (the scene
   frame's ground), the densest height layer, refined by a least-squares plane through the
   points within ``plane_distance_m`` of it (twice); a cloud with no such layer (e.g. objects
   segmented from their table) keeps z = 0;
2. **what stands on it**: points ``object_min_height_m`` to ``object_max_height_m`` above the
   plane, grouped into clusters by an occupancy grid of their xy (points closer than
   ``cluster_gap_m`` join one cluster);
3. **windows**: a cloud whose xy extent fits one window (within ``fit_tolerance_m``) is one
   window, the whole cloud, exactly as in training. Otherwise each cluster gets a window of the
   training size centred on it, or, when it is wider than a window, a grid of windows that
   overlap by ``overlap`` of their side; windows without an object point of their cluster are
   dropped.

Each window is cropped from the cloud (ground included, as the tote crop included it), resampled
and predicted on alone; a point's prediction is taken from the window whose centre is nearest
to it (Chebyshev distance in xy), so each input point is answered by the window in which it is
most central. :class:`~graspnet2.inference.predictor.GraspPredictor` merges them and runs its
selection (collisions, NMS) once over all of them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from graspnet2.inference.errors import CloudError, InferenceConfigError
from graspnet2.validation import checked, frozen_config

#: At most this many ground candidates fit the plane (an even stride of them).
_PLANE_SAMPLE = 40_000
#: At most this many object points are clustered (an even stride of them).
_CLUSTER_SAMPLE = 40_000

__all__ = [
    "GroundPlane",
    "Window",
    "Workspace",
    "WorkspaceConfig",
    "find_workspace",
    "ground_plane_scene",
]


@frozen_config(InferenceConfigError, prefix="workspace.", types=True)
class WorkspaceConfig:
    """How a scene cloud is split into network windows (metres, degrees; module docstring).

    Attributes:
        window_m: side of the square xy windows the network is fed; None: the training window
            recorded with the model (``PreprocessConfig.window_m``, 0.2 m for the tote).
        fit_tolerance_m: a cloud whose xy extent is at most ``window_m`` plus this on both
            axes is one window, the whole cloud (sensor noise at a crop's edge does not split
            a training-like cloud).
        ground_search_m: the ground plane is searched among points with |z| below this (the
            scene frame puts the ground at z = 0; a box top higher up cannot win).
        plane_distance_m: inlier distance of the ground plane.
        min_ground_points: fewer inliers: no ground found, z = 0 is used.
        max_ground_tilt_deg: a fitted plane tilted more than this from the xy plane is
            rejected (z = 0 is used).
        object_min_height_m: points at least this high above the plane stand on it ...
        object_max_height_m: ... up to this height (not walls or shelves above the workspace).
        min_object_points: fewer such points: nothing stands above the plane; clusters smaller
            than this are noise and get no window of their own.
        cluster_cell_m: cell of the xy occupancy grid the clusters are found on.
        cluster_gap_m: object points closer than this in xy belong to one cluster.
        overlap: neighbouring windows of a cluster wider than one window overlap by this
            fraction of their side.
        max_windows: refuse a cloud that needs more windows than this (each is a forward pass).
    """

    window_m: float | None = checked(None, gt=0, unit="m")
    fit_tolerance_m: float = checked(0.01, ge=0, unit="m")
    ground_search_m: float = checked(0.03, gt=0, unit="m")
    plane_distance_m: float = checked(0.005, gt=0, unit="m")
    min_ground_points: int = checked(100, ge=1)
    max_ground_tilt_deg: float = checked(20.0, ge=0, lt=90)
    object_min_height_m: float = checked(0.01, ge=0, lt="object_max_height_m", unit="m")
    object_max_height_m: float = checked(0.5, gt=0, unit="m")
    min_object_points: int = checked(5, ge=1)
    cluster_cell_m: float = checked(0.005, gt=0, unit="m")
    cluster_gap_m: float = checked(0.03, gt=0, unit="m")
    overlap: float = checked(0.5, ge=0, lt=1)
    max_windows: int = checked(64, ge=1)


@dataclass(frozen=True)
class GroundPlane:
    """The ground in the scene frame: ``normal . x + offset = 0``, normal unit and upwards.

    Attributes:
        normal: (3,) unit normal, z > 0.
        offset: metres.
        num_inliers: points within the inlier distance (0 when none was found).
        found: whether a plane was fitted (False: z = 0 assumed).
    """

    normal: np.ndarray
    offset: float
    num_inliers: int
    found: bool

    def height(self, points: np.ndarray) -> np.ndarray:
        """(N,) signed height of (N, 3) points above the plane, metres."""
        n = self.normal
        return points[:, 0] * n[0] + points[:, 1] * n[1] + points[:, 2] * n[2] + self.offset


@dataclass(frozen=True)
class Window:
    """A square xy window of the scene (metres).

    Attributes:
        centre_xy: (2,) its centre.
        half_m: half its side.
    """

    centre_xy: np.ndarray
    half_m: float

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool: the points inside the window (xy only)."""
        c, h = self.centre_xy, self.half_m
        return (np.abs(points[:, 0] - c[0]) <= h) & (np.abs(points[:, 1] - c[1]) <= h)


@dataclass(frozen=True, eq=False)
class Workspace:
    """A scene cloud read as ground, objects and network windows.

    Attributes:
        plane: the ground plane.
        num_object_points: points standing on it.
        num_clusters: clusters of them that got windows.
        windows: the windows, in a fixed order; empty when nothing stands on the plane.
        whole_cloud: the cloud fits one window and is that window, uncropped.
        window_m: the side of the windows.
    """

    plane: GroundPlane
    num_object_points: int
    num_clusters: int
    windows: tuple[Window, ...]
    whole_cloud: bool
    window_m: float

    @property
    def empty(self) -> bool:
        """Nothing stands above the ground plane."""
        return not self.windows

    def window_points(self, points: np.ndarray, k: int) -> np.ndarray:
        """(M,) indices of the cloud's points in window ``k`` (all of them for a whole cloud)."""
        if self.whole_cloud:
            return np.arange(len(points))
        return np.flatnonzero(self.windows[k].contains(points))

    def owner(self, points: np.ndarray) -> np.ndarray:
        """(N,) index of the window whose centre is nearest to each point (Chebyshev, xy)."""
        if len(self.windows) == 1:
            return np.zeros(len(points), dtype=np.int64)
        centres = np.stack([w.centre_xy for w in self.windows])
        gap = np.abs(points[:, None, :2] - centres[None]).max(axis=2)
        return np.argmin(gap, axis=1)

    def describe(self) -> str:
        """One line for logs and result notes."""
        ground = (
            f"ground plane fitted to {self.plane.num_inliers} points"
            if self.plane.found
            else "no ground layer near z = 0 (z = 0 used)"
        )
        return (
            f"{ground}; {self.num_object_points} points stand on it in {self.num_clusters} "
            f"cluster(s); {len(self.windows)} window(s) of {self.window_m:.3g} m"
            + (" (the whole cloud)" if self.whole_cloud else "")
        )


def ground_plane_scene(points: np.ndarray, config: WorkspaceConfig) -> GroundPlane:
    """The ground plane of a scene-frame cloud (module docstring, step 1)."""
    flat = GroundPlane(np.array([0.0, 0.0, 1.0]), 0.0, 0, False)
    # a plane is well fixed by tens of thousands of points: an even stride of a large cloud
    # (the ground is most of it) gives as good a fit in a fraction of the time
    sample = points[:: max(1, len(points) // (2 * _PLANE_SAMPLE))]
    near = sample[np.abs(sample[:, 2]) < config.ground_search_m]
    if len(near) < config.min_ground_points:
        return flat
    # the densest layer of heights: a histogram of plane_distance_m bins over the search slab
    bins = max(1, int(round(2 * config.ground_search_m / config.plane_distance_m)))
    counts, edges = np.histogram(
        near[:, 2], bins=bins, range=(-config.ground_search_m, config.ground_search_m)
    )
    k = int(np.argmax(counts))
    level = 0.5 * (edges[k] + edges[k + 1])
    normal, offset = np.array([0.0, 0.0, 1.0]), -level
    inliers = near
    for _ in range(2):  # least squares on the inliers of the current plane, twice
        dist = near[:, 0] * normal[0] + near[:, 1] * normal[1] + near[:, 2] * normal[2] + offset
        inliers = near[np.abs(dist) < config.plane_distance_m]
        if len(inliers) < config.min_ground_points:
            return flat
        normal, offset = _fit_plane(inliers)
    tilt = math.degrees(math.acos(min(1.0, abs(float(normal[2])))))
    if tilt > config.max_ground_tilt_deg:
        return flat
    return GroundPlane(normal, float(offset), int(len(inliers)), True)


def _fit_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane (unit normal with z >= 0, offset) through (M, 3) points."""
    centre = points.mean(axis=0)
    centred = points - centre
    # the 3 x 3 scatter matrix column by column (a BLAS matmul of tall arrays is slow when
    # its threads compete on a small machine, see inference/depth_input.py)
    cols = [centred[:, i] for i in range(3)]
    scatter = np.array([[float(a @ b) for b in cols] for a in cols])
    normal = np.linalg.eigh(scatter)[1][:, 0]
    if normal[2] < 0:
        normal = -normal
    return normal, -float(normal @ centre)


def find_workspace(points: np.ndarray, window_m: float, config: WorkspaceConfig) -> Workspace:
    """Read a validated (N, 3) scene-frame cloud as ground, objects and windows.

    Args:
        points: (N, 3) float64, metres, scene frame.
        window_m: side of the windows (the training window unless configured).
        config: the workspace settings.

    Raises:
        CloudError: the objects need more than ``config.max_windows`` windows.
    """
    plane = ground_plane_scene(points, config)
    height = plane.height(points)
    standing = (height >= config.object_min_height_m) & (height <= config.object_max_height_m)
    num_objects = int(standing.sum())
    # upside down: more below the scene origin's ground (z = 0) than above it (the fitted
    # plane is no reference there: the densest layer near z = 0 may be an object's top)
    below = int((points[:, 2] <= -config.object_min_height_m).sum())
    above = int((points[:, 2] >= config.object_min_height_m).sum())
    if below >= config.min_object_points and below > above:
        raise CloudError(
            f"{below} points lie more than {config.object_min_height_m} m below z = 0 and "
            f"{above} above it: the cloud looks upside down (its z axis points into the "
            "ground). The scene frame has z up, away from the ground: flip z "
            "(points * [1, 1, -1]) or build the cloud with cloud_from_depth"
        )
    if num_objects < config.min_object_points:
        return Workspace(plane, num_objects, 0, (), False, window_m)
    x, y = points[:, 0], points[:, 1]
    lo = np.array([x.min(), y.min()])
    hi = np.array([x.max(), y.max()])
    extent = hi - lo
    if np.all(extent <= window_m + config.fit_tolerance_m):
        whole = Window(0.5 * (lo + hi), 0.5 * float(extent.max()))
        return Workspace(plane, num_objects, 1, (whole,), True, window_m)
    objects_xy = points[standing, :2]
    # clusters and their bounds from an even stride of a large cloud: windows need only where
    # the objects are (a cluster smaller than the stride may be missed; its points still get
    # predictions from any window that covers them)
    objects_xy = objects_xy[:: max(1, len(objects_xy) // _CLUSTER_SAMPLE)]
    clusters = _clusters(objects_xy, config)
    windows: list[Window] = []
    for members in clusters:
        windows.extend(_cover(objects_xy[members], window_m, config.overlap))
    if len(windows) > config.max_windows:
        raise CloudError(
            f"the objects of this cloud need {len(windows)} windows of {window_m} m (more than "
            f"workspace.max_windows = {config.max_windows}): crop the cloud to the workspace, or "
            "raise max_windows"
        )
    return Workspace(plane, num_objects, len(clusters), tuple(windows), False, window_m)


def _clusters(objects_xy: np.ndarray, config: WorkspaceConfig) -> list[np.ndarray]:
    """Indices of each cluster of object points (grid connectivity), largest first; clusters
    under ``min_object_points`` are dropped unless none is larger.
    """
    cell = config.cluster_cell_m
    lo = objects_xy.min(axis=0)
    ij = np.floor((objects_xy - lo) / cell).astype(np.int64)
    grid = np.zeros(tuple(ij.max(axis=0) + 1), dtype=bool)
    grid[ij[:, 0], ij[:, 1]] = True
    reach = max(1, int(math.ceil(config.cluster_gap_m / cell / 2)))
    joined = ndimage.binary_dilation(grid, iterations=reach)
    labels, count = ndimage.label(joined)
    of_point = labels[ij[:, 0], ij[:, 1]]
    sizes = np.bincount(of_point, minlength=count + 1)
    order = [int(k) for k in np.argsort(-sizes[1:], kind="stable") + 1]
    kept = [k for k in order if sizes[k] >= config.min_object_points] or order[:1]
    return [np.flatnonzero(of_point == k) for k in kept]


def _cover(cluster_xy: np.ndarray, window_m: float, overlap: float) -> list[Window]:
    """Windows of side ``window_m`` covering a cluster's xy bounds (module docstring, step 3)."""
    lo, hi = cluster_xy.min(axis=0), cluster_xy.max(axis=0)
    stride = window_m * (1.0 - overlap)
    axes = []
    for a in range(2):
        extent = float(hi[a] - lo[a])
        if extent <= window_m:
            axes.append(np.array([0.5 * (lo[a] + hi[a])]))
        else:
            count = int(math.ceil((extent - window_m) / stride)) + 1
            axes.append(np.linspace(lo[a] + window_m / 2, hi[a] - window_m / 2, count))
    windows = []
    for cx in axes[0]:
        for cy in axes[1]:
            window = Window(np.array([cx, cy]), window_m / 2)
            if window.contains(cluster_xy).any():
                windows.append(window)
    return windows
