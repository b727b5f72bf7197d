"""Pinhole depth camera: intrinsics, back-projection, projection, poses.

Camera frame is OpenCV's (x right, y down, z forward along the optical axis);
depth is the z coordinate. The world frame is right-handed with z up and the
floor at z = 0. The single conversion to the OpenGL camera convention that
pyrender uses is :func:`opengl_from_opencv`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from depthskel import tolerances
from depthskel.errors import check_shape


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of a depth camera.

    Attributes
    ----------
    width, height : int, pixels
    fx, fy : float, pixels
        Focal lengths.
    cx, cy : float, pixels
        Principal point; pixel centres are at integer coordinates.
    depth_scale : float, metres per unit
        Depth on disk is ``round(z / depth_scale)`` (0.001: millimetres).
    """

    width: int = 640
    height: int = 480
    fx: float = 525.0
    fy: float = 525.0
    cx: float = 319.5
    cy: float = 239.5
    depth_scale: float = 0.001

    @property
    def matrix(self) -> np.ndarray:
        """(3, 3) float64 camera matrix K."""
        return np.array(
            [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]]
        )

    def scaled(self, factor: float) -> Intrinsics:
        """The same camera at ``factor`` times the resolution."""
        return Intrinsics(
            width=int(round(self.width * factor)),
            height=int(round(self.height * factor)),
            fx=self.fx * factor,
            fy=self.fy * factor,
            cx=(self.cx + 0.5) * factor - 0.5,
            cy=(self.cy + 0.5) * factor - 0.5,
            depth_scale=self.depth_scale,
        )


KINECT_V1 = Intrinsics()
"""Kinect v1 / Asus Xtion depth camera at VGA, the default everywhere."""

KINECT_V2 = Intrinsics(
    width=512, height=424, fx=365.0, fy=365.0, cx=255.5, cy=211.5, depth_scale=0.001
)
"""Kinect v2 (time of flight) depth camera, typical factory intrinsics."""


def points_from_depth(depth: np.ndarray, intr: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Back-project a depth image to camera-frame points (equation 1 of the paper).

    Parameters
    ----------
    depth : (h, w) float, metres
        z of each pixel; 0 (or non-finite) means no measurement.
    intr : Intrinsics

    Returns
    -------
    points : (n, 3) float64, metres, camera frame
        One point per valid pixel, row-major order.
    pixels : (n, 2) int64
        (row, col) of each point.
    """
    check_shape("depth", depth, (intr.height, intr.width))
    rows, cols = np.nonzero(np.isfinite(depth) & (depth > 0))
    pixels = np.stack([rows, cols], axis=1).astype(np.int64)
    return points_from_pixels(depth, pixels, intr), pixels


def points_from_pixels(depth: np.ndarray, pixels: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """Back-project chosen pixels of a depth image (equation 1 of the paper).

    This is the one place the pinhole back-projection is written.

    Parameters
    ----------
    depth : (h, w) float, metres
    pixels : (n, 2) int, (row, col) inside the image
    intr : Intrinsics

    Returns
    -------
    points : (n, 3) float64, metres, camera frame
    """
    check_shape("pixels", pixels, (None, 2))
    rows, cols = pixels[:, 0], pixels[:, 1]
    z = depth[rows, cols].astype(np.float64)
    x = (cols - intr.cx) * z / intr.fx
    y = (rows - intr.cy) * z / intr.fy
    return np.stack([x, y, z], axis=1)


def project(points: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """Project camera-frame points to pixel coordinates.

    Parameters
    ----------
    points : (n, 3) float, metres, camera frame
    intr : Intrinsics

    Returns
    -------
    uv : (n, 2) float64
        (u, v) = (column, row); NaN for points at or behind the camera.
    """
    points = np.asarray(points, dtype=np.float64)
    check_shape("points", points, (None, 3))
    z = points[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = intr.fx * points[:, 0] / z + intr.cx
        v = intr.fy * points[:, 1] / z + intr.cy
    bad = z <= tolerances.MIN_DEPTH
    u[bad] = np.nan
    v[bad] = np.nan
    return np.stack([u, v], axis=1)


def transform_points(to_from: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 rigid transform to points.

    Parameters
    ----------
    to_from : (4, 4) float
        ``<to>_from_<from>`` transform.
    points : (n, 3) float, metres, ``<from>`` frame

    Returns
    -------
    (n, 3) float64, metres, ``<to>`` frame
    """
    check_shape("to_from", to_from, (4, 4))
    points = np.asarray(points, dtype=np.float64)
    check_shape("points", points, (None, 3))
    return points @ to_from[:3, :3].T + to_from[:3, 3]


def invert_rigid(to_from: np.ndarray) -> np.ndarray:
    """Inverse of a 4x4 rigid transform (``from_to`` from ``to_from``)."""
    check_shape("to_from", to_from, (4, 4))
    rot = to_from[:3, :3]
    out = np.eye(4)
    out[:3, :3] = rot.T
    out[:3, 3] = -rot.T @ to_from[:3, 3]
    return out


def is_reflection(pose: np.ndarray) -> bool:
    """Whether a 4x4 pose reverses handedness (determinant of its rotation part < 0).

    The runtime's mirrored back views (``runtime.frontalize``) have such poses: renderers, the
    classifier and the analysis tools tell them by this.

    Examples
    --------
    >>> is_reflection(np.eye(4)), is_reflection(np.diag([-1.0, 1.0, 1.0, 1.0]))
    (False, True)
    """
    pose = np.asarray(pose, dtype=np.float64)
    check_shape("pose", pose, (4, 4))
    return bool(np.linalg.det(pose[:3, :3]) < 0)


def rigidity_error(transform: np.ndarray) -> float:
    """How far a 4x4 matrix is from a proper rigid transform.

    Returns the largest of |R^T R - I|, |det R - 1| and |last row - (0,0,0,1)|.
    """
    transform = np.asarray(transform, dtype=np.float64)
    check_shape("transform", transform, (4, 4))
    rot = transform[:3, :3]
    return float(
        max(
            np.abs(rot.T @ rot - np.eye(3)).max(),
            abs(np.linalg.det(rot) - 1.0),
            np.abs(transform[3] - np.array([0.0, 0.0, 0.0, 1.0])).max(),
        )
    )


def world_from_camera_look_at(
    position: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)
) -> np.ndarray:
    """Pose of an OpenCV camera at ``position`` looking at ``target``.

    Parameters
    ----------
    position, target : (3,) float, metres, world frame
    up : (3,) float
        World direction that appears up in the image (default +z).

    Returns
    -------
    world_from_camera : (4, 4) float64
    """
    position = np.asarray(position, dtype=np.float64)
    forward = np.asarray(target, dtype=np.float64) - position
    norm = np.linalg.norm(forward)
    if norm < tolerances.MIN_DEPTH:
        raise ValueError("target: must differ from position")
    forward /= norm
    right = np.cross(forward, np.asarray(up, dtype=np.float64))
    if np.linalg.norm(right) < 1e-9:  # looking straight up or down
        right = np.cross(forward, np.array([0.0, 1.0, 0.0]))
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    out = np.eye(4)
    out[:3, 0] = right
    out[:3, 1] = down
    out[:3, 2] = forward
    out[:3, 3] = position
    return out


def opengl_from_opencv(world_from_camera_cv: np.ndarray) -> np.ndarray:
    """Turn an OpenCV camera pose into the OpenGL (pyrender) camera pose.

    OpenGL cameras look down -z with y up; OpenCV cameras look down +z with
    y down. The two differ by a rotation of pi about the camera's x axis.
    This is the only place in the project where that flip is written.

    Parameters
    ----------
    world_from_camera_cv : (4, 4) float

    Returns
    -------
    world_from_camera_gl : (4, 4) float64
    """
    check_shape("world_from_camera_cv", world_from_camera_cv, (4, 4))
    flip = np.diag([1.0, -1.0, -1.0, 1.0])
    return np.asarray(world_from_camera_cv, dtype=np.float64) @ flip


def depth_noise_sigma(z: np.ndarray, a: float = 0.0012, b: float = 0.0019, z0: float = 0.4) -> np.ndarray:
    """Axial depth noise of a structured-light camera, sigma = a + b (z - z0)^2 (metres).

    The defaults are the Kinect v1 figures of Nguyen, Izadi and Lovell (3DIMPACT 2012): 2.6 cm at 4 m.

    Parameters
    ----------
    z : (...) float, metres
    a, b, z0 : float, metres, metres per metre^2, metres

    Returns
    -------
    (...) float64, metres

    Examples
    --------
    >>> round(float(depth_noise_sigma(4.0)), 4)
    0.0258
    """
    z = np.asarray(z, dtype=np.float64)
    return a + b * (z - z0) ** 2
