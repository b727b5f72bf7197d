"""Stage 5: the virtual frontal depth image (section 3.5 of the paper).

The frontalized cloud is projected into the virtual camera with a z-buffer
(sort-based: the nearest point of each pixel wins), each point drawn as the
square its voxel covers (:func:`splat`). Points of the far side
of the body that show through gaps of the near side are removed (a pixel far
behind the nearest depth of its window is a see-through), then every empty
pixel takes the depth of the nearest projected pixel within
``hole_radius_px`` (equation 10). Pixels with no data stay 0, which the
forest reads as background. All of it runs on the person's bounding box.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from depthskel.camera import Intrinsics, project, transform_points
from depthskel.errors import check_shape
from runtime.config import VirtualConfig


@dataclass
class VirtualView:
    """A virtual depth image and the camera it was rendered from.

    Attributes
    ----------
    depth : (h, w) float32, metres, 0 = no data
    intrinsics : Intrinsics
    world_from_virtual : (4, 4) float64
    box : (4,) int
        (row0, row1, col0, col1) of the region holding the person.
    """

    depth: np.ndarray
    intrinsics: Intrinsics
    world_from_virtual: np.ndarray
    box: tuple[int, int, int, int]


def zbuffer(uv: np.ndarray, z: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Nearest depth per pixel of projected points.

    Parameters
    ----------
    uv : (n, 2) int64, (col, row) pixel of each point, inside ``shape``
    z : (n,) float, metres
    shape : (h, w)

    Returns
    -------
    depth : (h, w) float32, metres, 0 where no point fell
    """
    check_shape("uv", uv, (None, 2))
    out = np.zeros(shape[0] * shape[1], np.float32)
    if len(z):
        flat = uv[:, 1] * shape[1] + uv[:, 0]
        order = np.lexsort((z, flat))  # by pixel, nearest first
        first = np.ones(len(order), dtype=bool)
        first[1:] = flat[order][1:] != flat[order][:-1]
        out[flat[order][first]] = z[order][first]
    return out.reshape(shape)


def splat(uv: np.ndarray, z: np.ndarray, half_width_px_m: float, shape: tuple[int, int]):
    """Grow each projected point into the square its voxel covers in the image.

    A voxel of the fused cloud stands for a surface patch as wide as the
    voxel leaf; drawn as one pixel, the near surface is a sieve through which
    the far side of the body shows (at 3 m a 2 cm voxel covers 3-4 pixels
    of a 525-pixel focal length). Each point becomes the square of half side
    ``round(half_width_px_m / z)`` pixels centred on it, clipped to ``shape``,
    so that the z-buffer lets near surfaces hide far ones.

    Parameters
    ----------
    uv : (n, 2) int64, (col, row) inside ``shape``
    z : (n,) float, metres
    half_width_px_m : float, pixel-metres: focal length x half the voxel leaf (0: no growth)
    shape : (h, w)

    Returns
    -------
    uv : (k, 2) int64, z : (k,) float64
    """
    check_shape("uv", uv, (None, 2))
    half = np.rint(half_width_px_m / np.maximum(z, 1e-6)).astype(np.int64) if half_width_px_m > 0 else np.zeros(len(z), np.int64)
    top = int(half.max()) if len(half) else 0
    if top == 0:
        return uv, np.asarray(z, dtype=np.float64)
    grid = np.arange(-top, top + 1)
    dc, dr = (a.ravel() for a in np.meshgrid(grid, grid))
    within = (np.abs(dc)[None, :] <= half[:, None]) & (np.abs(dr)[None, :] <= half[:, None])
    rows, offs = np.nonzero(within)
    out = uv[rows] + np.stack([dc[offs], dr[offs]], axis=1)
    ok = (out[:, 0] >= 0) & (out[:, 0] < shape[1]) & (out[:, 1] >= 0) & (out[:, 1] < shape[0])
    return out[ok], np.asarray(z, dtype=np.float64)[rows[ok]]


def remove_see_through(depth: np.ndarray, window: int, margin: float) -> np.ndarray:
    """Empty the pixels far behind the nearest depth of their window.

    Parameters
    ----------
    depth : (h, w) float32, metres, 0 = empty
    window : int, pixels
    margin : float, metres

    Returns
    -------
    (h, w) float32, a copy with see-through pixels set to 0
    """
    check_shape("depth", depth, (None, None))
    big = np.where(depth > 0, depth, np.inf)
    nearest = ndimage.minimum_filter(big, size=window, mode="nearest")
    out = depth.copy()
    out[(depth > 0) & (depth > nearest + margin)] = 0.0
    return out


def fill_holes(depth: np.ndarray, radius: float) -> np.ndarray:
    """Give each empty pixel the depth of the nearest filled pixel within ``radius`` (eq. 10).

    Parameters
    ----------
    depth : (h, w) float32, metres, 0 = empty
    radius : float, pixels

    Returns
    -------
    (h, w) float32
    """
    check_shape("depth", depth, (None, None))
    empty = depth <= 0
    if radius <= 0 or not empty.any() or empty.all():
        return depth.copy()
    dist, (ri, ci) = ndimage.distance_transform_edt(empty, return_indices=True)
    out = depth[ri, ci]
    out[dist > radius] = 0.0
    return out.astype(np.float32)


def render_virtual(
    cloud: np.ndarray, world_from_virtual: np.ndarray, intr: Intrinsics, config: VirtualConfig
) -> VirtualView:
    """Render a world-frame cloud into the virtual camera.

    Parameters
    ----------
    cloud : (m, 3) float, metres, world frame
    world_from_virtual : (4, 4) float64
    intr : Intrinsics
        Of the virtual camera.
    config : VirtualConfig

    Returns
    -------
    VirtualView
    """
    check_shape("cloud", cloud, (None, 3))
    pts = transform_points(np.linalg.inv(world_from_virtual), cloud)
    pts = pts[pts[:, 2] > 0.05]
    depth = np.zeros((intr.height, intr.width), np.float32)
    if len(pts) == 0:
        return VirtualView(depth, intr, world_from_virtual, (0, 0, 0, 0))
    u, v = np.rint(project(pts, intr)).astype(np.int64).T
    inside = (u >= 0) & (u < intr.width) & (v >= 0) & (v < intr.height)
    u, v, z = u[inside], v[inside], pts[inside, 2]
    if len(z) == 0:
        return VirtualView(depth, intr, world_from_virtual, (0, 0, 0, 0))
    m = config.margin_px
    r0, r1 = max(0, v.min() - m), min(intr.height, v.max() + m + 1)
    c0, c1 = max(0, u.min() - m), min(intr.width, u.max() + m + 1)
    uv, z = splat(np.stack([u - c0, v - r0], axis=1), z, intr.fx * config.splat_m / 2.0, (r1 - r0, c1 - c0))
    crop = zbuffer(uv, z, (r1 - r0, c1 - c0))
    crop = remove_see_through(crop, config.occlusion_window_px, config.occlusion_margin)
    depth[r0:r1, c0:c1] = fill_holes(crop, config.hole_radius_px)
    return VirtualView(depth, intr, world_from_virtual, (int(r0), int(r1), int(c0), int(c1)))
