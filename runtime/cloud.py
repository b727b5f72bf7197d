"""Stage 1: depth images to world-frame point clouds, voxel grids, the floor plane.

Back-projection is equation 1 of the paper (the pinhole model of
:func:`depthskel.camera.points_from_depth`) evaluated on a pixel stride, then
``world_from_camera``. The floor is z = 0 by the calibration; :func:`fit_floor`
refits it on the points near z = 0 and returns the small rigid correction
that puts the measured floor back on z = 0 when the calibration is off.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from depthskel.camera import Intrinsics, points_from_pixels, transform_points
from depthskel.errors import check_shape
from runtime.config import CloudConfig, FloorConfig

FLOOR_INLIER = 0.03
"""metres: distance from the plane of a floor-fit inlier in the second fit pass."""

_KEY_BITS = 21
"""Bits per axis of a packed voxel key: 2**21 voxels of 2 cm span 42 km."""
_KEY_OFFSET = 1 << (_KEY_BITS - 1)


@dataclass
class CameraCloud:
    """One camera's valid measurements of one frame.

    Attributes
    ----------
    camera : str
    points_world : (n, 3) float64, metres, world frame (floor-corrected)
    points_cam : (n, 3) float64, metres, camera frame
    pixels : (n, 2) int64, (row, col) in the full-resolution image
    origin : (3,) float64, metres, world frame
        Position of the camera (where occluders are nearer to).
    """

    camera: str
    points_world: np.ndarray
    points_cam: np.ndarray
    pixels: np.ndarray
    origin: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))

    def subset(self, keep: np.ndarray) -> CameraCloud:
        """The cloud of the points selected by ``keep`` ((n,) bool or indices)."""
        return CameraCloud(self.camera, self.points_world[keep], self.points_cam[keep], self.pixels[keep],
                           self.origin)


def points_from_depth_strided(
    depth: np.ndarray, intr: Intrinsics, stride: int = 1, min_depth: float = 0.0, max_depth: float = np.inf,
    mask: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Back-project every ``stride``-th pixel of a depth image (equation 1).

    Parameters
    ----------
    depth : (h, w) float, metres, 0 = no measurement
    intr : Intrinsics
    stride : int
        Row and column step.
    min_depth, max_depth : float, metres
        Measurements outside (min_depth, max_depth] are dropped.
    mask : (ceil(h / stride), ceil(w / stride)) bool, optional
        Only these pixels of the strided grid (e.g. a background model's foreground).

    Returns
    -------
    points : (n, 3) float64, metres, camera frame
    pixels : (n, 2) int64, (row, col) in the full-resolution image
    """
    check_shape("depth", depth, (intr.height, intr.width))
    sub = depth[::stride, ::stride]
    valid = np.isfinite(sub) & (sub > min_depth) & (sub <= max_depth)
    if mask is not None:
        check_shape("mask", mask, sub.shape)
        valid &= mask
    r, c = np.nonzero(valid)
    pixels = np.stack([r * stride, c * stride], axis=1).astype(np.int64)
    return points_from_pixels(depth, pixels, intr), pixels


def camera_stride(config: CloudConfig, intr: Intrinsics) -> int:
    """The pixel stride of one camera's cloud: ``pixel_stride`` scaled by the camera's focal length.

    ``pixel_stride`` holds at the focal length ``stride_focal_px``; a camera of
    another focal length takes the stride that samples a body at the same
    spacing in metres (0 turns the scaling off).

    Parameters
    ----------
    config : CloudConfig
    intr : Intrinsics

    Returns
    -------
    int, >= 1

    Examples
    --------
    >>> from depthskel.camera import KINECT_V1, KINECT_V2
    >>> camera_stride(CloudConfig(), KINECT_V1), camera_stride(CloudConfig(), KINECT_V2)
    (3, 2)
    >>> camera_stride(CloudConfig(), KINECT_V1.scaled(0.5)), camera_stride(CloudConfig(stride_focal_px=0.0), KINECT_V2)
    (2, 3)
    """
    if config.stride_focal_px <= 0:
        return int(config.pixel_stride)
    # half up, not Python's half to even: 1.5 (a 320x240 Kinect v1) is 2
    return max(1, int(np.floor(config.pixel_stride * intr.fx / config.stride_focal_px + 0.5)))


def camera_cloud(
    depth: np.ndarray, camera_name: str, intr: Intrinsics, world_from_camera: np.ndarray, config: CloudConfig,
    mask: np.ndarray | None = None,
) -> CameraCloud:
    """Depth image of one camera to its world-frame cloud.

    Parameters
    ----------
    depth : (h, w) float32, metres, 0 = no measurement
    camera_name : str
    intr : Intrinsics
    world_from_camera : (4, 4) float64
        The camera's (floor-corrected) pose.
    config : CloudConfig
    mask : (ceil(h / stride), ceil(w / stride)) bool, optional
        Only these pixels of the strided grid (stride: :func:`camera_stride`).
    """
    cam, pixels = points_from_depth_strided(depth, intr, camera_stride(config, intr), config.min_depth,
                                            config.max_depth, mask)
    return CameraCloud(camera_name, transform_points(world_from_camera, cam), cam, pixels,
                       np.asarray(world_from_camera, dtype=np.float64)[:3, 3].copy())


def voxel_keys(points: np.ndarray, leaf: float) -> np.ndarray:
    """Pack the integer voxel coordinates of points into one int64 each.

    Parameters
    ----------
    points : (n, 3) float, metres
    leaf : float, metres

    Returns
    -------
    keys : (n,) int64
    """
    check_shape("points", points, (None, 3))
    ijk = np.floor(points / leaf).astype(np.int64) + _KEY_OFFSET
    return (ijk[:, 0] << (2 * _KEY_BITS)) | (ijk[:, 1] << _KEY_BITS) | ijk[:, 2]


def cell_components(ijk: np.ndarray, reach: int = 1) -> np.ndarray:
    """Connected components of occupied grid cells.

    Two occupied cells are neighbours when they are at most ``reach`` cells
    apart along every axis (``reach = 1``: 26-connected in 3-D, 8-connected
    in 2-D). Computed on the occupied cells alone: no dense grid is built or
    grown, which makes ``reach > 1`` (bridging gaps) cheaper than labelling a
    dilated grid. In 2-D and 3-D by the sorted sweep of :mod:`runtime._cells`
    (numba), else (or without numba) by pairs from a k-d tree; the two give the
    same labels, numbered in the order of each component's first cell in
    lexicographic (i, j, k) order.

    Parameters
    ----------
    ijk : (n, d) int, integer cell coordinates (repeats allowed)
    reach : int >= 1

    Returns
    -------
    labels : (n,) int64, 0..k-1 component of each row
    """
    ijk = np.asarray(ijk)
    check_shape("ijk", ijk, (None, None))
    if len(ijk) == 0:
        return np.zeros(0, np.int64)
    ijk = ijk.astype(np.int64) - ijk.min(axis=0)
    sweep = _sweep_kernel() if ijk.shape[1] in (2, 3) else None
    if sweep is not None:
        # the sweep of runtime._cells (the same labels, a tenth of the time): z and y with reach of room
        ijk3 = np.zeros((len(ijk), 3), np.int64)
        ijk3[:, 3 - ijk.shape[1]:] = ijk
        ijk3[:, 1:] += reach
        size = ijk3.max(axis=0) + reach + 1
        keys, inverse = np.unique((ijk3[:, 0] * size[1] + ijk3[:, 1]) * size[2] + ijk3[:, 2], return_inverse=True)
        return sweep(keys, int(size[1]), int(size[2]), int(reach))[inverse.reshape(-1)]
    span = ijk.max(axis=0) + 1
    key = np.zeros(len(ijk), np.int64)
    for k in range(ijk.shape[1]):
        key = key * span[k] + ijk[:, k]
    keys, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    pairs = cKDTree(ijk[first]).query_pairs(r=reach + 0.5, p=np.inf, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs), bool), (pairs[:, 0], pairs[:, 1])), shape=(len(keys), len(keys)))
    _, labels = connected_components(graph, directed=False)
    return labels[inverse.reshape(-1)].astype(np.int64)


def _sweep_kernel():
    """:func:`runtime._cells.components_of_sorted_cells`, or None without numba (the k-d tree path then)."""
    try:
        from runtime._cells import components_of_sorted_cells
    except ImportError:
        return None
    return components_of_sorted_cells


def voxel_downsample(points: np.ndarray, leaf: float) -> tuple[np.ndarray, np.ndarray]:
    """Voxel grid filter: one point (the mean) per occupied voxel.

    Parameters
    ----------
    points : (n, 3) float, metres
    leaf : float, metres
        Voxel edge.

    Returns
    -------
    centroids : (m, 3) float64, metres
        Mean of the points of each occupied voxel.
    inverse : (n,) int64
        Voxel index of each input point.
    """
    check_shape("points", points, (None, 3))
    if len(points) == 0:
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    _, inverse, counts = np.unique(voxel_keys(points, leaf), return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    sums = np.stack([np.bincount(inverse, weights=points[:, k], minlength=len(counts)) for k in range(3)], axis=1)
    return sums / counts[:, None], inverse


def fit_floor(points_world: np.ndarray, config: FloorConfig) -> np.ndarray | None:
    """Refit the floor on points near z = 0 and return the correction, if needed.

    Two least-squares passes of ``z = a x + b y + c``: on every point within
    ``config.band`` of z = 0, then on the inliers within :data:`FLOOR_INLIER`
    of the first plane (people's feet and low clutter drop out).

    Parameters
    ----------
    points_world : (n, 3) float, metres, world frame by the calibration
    config : FloorConfig

    Returns
    -------
    world_from_measured : (4, 4) float64 or None
        Rigid correction that maps the fitted plane onto z = 0 (apply it to
        the camera's points, or left-multiply the camera's pose with it).
        None when there are too few floor points or the fit is implausible
        (tilt or offset beyond the config's limits).
    """
    check_shape("points_world", points_world, (None, 3))
    pts = points_world[np.abs(points_world[:, 2]) < config.band]
    if len(pts) < config.min_points:
        return None
    for _ in range(2):
        design = np.column_stack([pts[:, 0], pts[:, 1], np.ones(len(pts))])
        (a, b, c), *_ = np.linalg.lstsq(design, pts[:, 2], rcond=None)
        resid = pts[:, 2] - design @ np.array([a, b, c])
        inliers = np.abs(resid) < FLOOR_INLIER
        if inliers.sum() < config.min_points:
            return None
        pts = pts[inliers]
    normal = np.array([-a, -b, 1.0])
    normal /= np.linalg.norm(normal)
    tilt = np.degrees(np.arccos(np.clip(normal[2], -1.0, 1.0)))
    centre = pts.mean(axis=0)
    offset = float(normal @ centre)  # signed height of the plane at its points' centre
    if tilt > config.max_tilt_deg or abs(offset) > config.max_offset:
        return None
    return _rotation_onto_z(normal, centre)


def _rotation_onto_z(normal: np.ndarray, point_on_plane: np.ndarray) -> np.ndarray:
    """Rigid transform taking the plane (normal, point) to z = 0, rotating about the point."""
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(normal, z)
    s, c = np.linalg.norm(axis), float(normal @ z)
    rot = np.eye(3)
    if s > 1e-12:
        k = axis / s
        kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        rot = np.eye(3) + s * kx + (1 - c) * (kx @ kx)  # Rodrigues
    out = np.eye(4)
    out[:3, :3] = rot
    moved = rot @ point_on_plane
    out[:3, 3] = np.array([point_on_plane[0] - moved[0], point_on_plane[1] - moved[1], -moved[2]])
    return out

