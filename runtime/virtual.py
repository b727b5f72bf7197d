"""Stage 5: the virtual frontal depth image (section 3.5 of the paper).

Two renderers (``VirtualConfig.renderer``):

``surfaces`` (default): each camera saw a *surface*, not loose points. Its
person pixels (on the cloud's pixel grid) are joined into triangles where
neighbouring depths step by less than ``mesh_max_step_m``
(:func:`grid_triangles`); every camera's mesh is rasterized into the virtual
camera with its own z-buffer (:func:`rasterize_triangles`), triangles seen
from behind (their winding flips between the source camera and the virtual
one: the camera saw the person's back) are culled, and the cameras' depths
are merged per pixel (:func:`merge_layers`: the mean of the surfaces within
``merge_m`` of the nearest, so calibration error does not leave layers).
A near surface is continuous, so the far side of the body cannot show
through it.

``points`` (the first version): the frontalized cloud is projected into the virtual camera with a z-buffer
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

from depthskel.camera import Intrinsics, depth_noise_sigma, is_reflection, project, transform_points
from depthskel.errors import check_shape
from runtime.config import VirtualConfig

MIN_VIEW_DEPTH = 0.05
"""metres: points nearer the virtual camera than this (behind it or at its centre) are not drawn."""

CULL_SLACK = 0.3
"""Triangles whose projected corner angle has a sine below minus this are seen from behind and culled (about
17 degrees past edge-on): measured on the oblique suite recording, where the cameras see the front at grazing
angles, culling every clockwise triangle left the view a sieve (IoU with the ideal view 0.58)."""

COVERAGE_EPS = 1e-6
"""Barycentric slack of the inside test, so that pixels on a shared edge of two triangles are never missed."""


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
    return nearest_per_pixel(uv[:, 1] * shape[1] + uv[:, 0], z, shape)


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
    half = (
        np.rint(half_width_px_m / np.maximum(z, 1e-6)).astype(np.int64)
        if half_width_px_m > 0
        else np.zeros(len(z), np.int64)
    )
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
    import cv2

    check_shape("depth", depth, (None, None))
    big = np.where(depth > 0, depth, np.inf).astype(np.float32)
    # the window's minimum, borders replicated: OpenCV's erosion (scipy's minimum_filter, mode "nearest", gives
    # the same minima at several times the cost)
    nearest = cv2.erode(big, np.ones((window, window), np.uint8), borderType=cv2.BORDER_REPLICATE)
    out = depth.copy()
    out[(depth > 0) & (depth > nearest + margin)] = 0.0
    return out


def fill_holes(depth: np.ndarray, radius: float, inside_only: bool = False) -> np.ndarray:
    """Give each empty pixel the depth of the nearest filled pixel within ``radius`` (eq. 10).

    Parameters
    ----------
    depth : (h, w) float32, metres, 0 = empty
    radius : float, pixels
    inside_only : bool
        Fill only holes inside the silhouette (the pixels a morphological
        closing of radius ``radius`` adds), so that the outline does not grow.

    Returns
    -------
    (h, w) float32
    """
    check_shape("depth", depth, (None, None))
    empty = depth <= 0
    if radius <= 0 or not empty.any() or empty.all():
        return depth.copy()
    from runtime import _fill_kernel

    # nearest first over the radius's disc (ties: smaller row, then column offset), compiled
    offsets = _fill_kernel.disc_offsets(float(radius))
    out = _fill_kernel.fill_nearest(np.ascontiguousarray(depth, dtype=np.float32), offsets, int(np.floor(radius)))
    if inside_only:
        import cv2

        k = 2 * int(np.ceil(radius)) + 1
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
        closed = cv2.morphologyEx((~empty).astype(np.uint8), cv2.MORPH_CLOSE, kernel, borderValue=0) > 0
        out[~closed] = 0.0
    return out.astype(np.float32)


def upsample_twice(image: np.ndarray) -> np.ndarray:
    """Double the resolution of a depth image without growing its silhouette.

    Pixel (2i, 2j) of the result is pixel (i, j); a pixel between two
    source pixels (odd row or column) takes their mean where both are filled
    and stays empty otherwise (it lies on the silhouette's edge).

    Parameters
    ----------
    image : (h, w) float32, metres, 0 = empty

    Returns
    -------
    (2h, 2w) float32

    Examples
    --------
    >>> upsample_twice(np.array([[2.0, 4.0, 0.0]], np.float32)).tolist()
    [[2.0, 3.0, 4.0, 0.0, 0.0, 0.0], [2.0, 3.0, 4.0, 0.0, 0.0, 0.0]]
    """
    check_shape("image", image, (None, None))

    def along_rows(a: np.ndarray) -> np.ndarray:
        out = np.zeros((2 * a.shape[0],) + a.shape[1:], np.float32)
        out[0::2] = a
        lo, hi = a[:-1], a[1:]
        out[1:-1:2] = np.where((lo > 0) & (hi > 0), 0.5 * (lo + hi), 0.0)
        out[-1] = a[-1]  # the last row has no neighbour below: repeat it
        return out

    return along_rows(along_rows(image).T).T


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
    pts = pts[pts[:, 2] > MIN_VIEW_DEPTH]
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


# ------------------------------------------------------------------ surfaces
@dataclass
class SurfacePatch:
    """What one camera saw of one person, as a triangle mesh.

    Attributes
    ----------
    camera : str
    vertices : (k, 3) float64, metres, world frame
        The person's back-projected pixels (floor-corrected, ICP applied).
    triangles : (t, 3) int64
        Vertex indices; each triangle winds counter-clockwise in the source
        image's (col, row) coordinates, i.e. faces the source camera.
    footprint : (k,) float64, metres
        Width of the surface each vertex stands for (its grid cell: the
        pixel stride times depth over focal length in the source camera).
        The mesh alone ends half a cell inside the outline it samples; each
        vertex is also drawn as a square of this width so that outlines
        (an arm 4 grid cells wide) keep their width.
    """

    camera: str
    vertices: np.ndarray
    triangles: np.ndarray
    footprint: np.ndarray


def camera_patch(camera: str, points_cam: np.ndarray, pixels: np.ndarray, points_world: np.ndarray, fx: float,
                 stride: int, config: VirtualConfig, noise: tuple[float, float, float]) -> SurfacePatch:
    """One camera's person pixels as a :class:`SurfacePatch` (the meshing rule of the surfaces renderer).

    Neighbours join when their depths step by at most ``mesh_max_step_m``, plus ``mesh_max_slope`` grid
    spacings (a surface slanted away from the camera steps by its tangent times the spacing), plus
    ``mesh_noise_sigmas`` x sqrt(2) sigma(z) (two neighbours' noises differ by sqrt(2) sigma).

    Parameters
    ----------
    camera : str
    points_cam : (k, 3) float, metres, camera frame
    pixels : (k, 2) int64, (row, col) on the grid of step ``stride``
    points_world : (k, 3) float, metres, world frame (the same points)
    fx : float, pixels, the camera's focal length
    stride : int, pixels between grid neighbours
    config : VirtualConfig
    noise : (a, b, z0) of the sensor's depth noise sigma = a + b (z - z0)^2 (:func:`depthskel.camera.depth_noise_sigma`)
    """
    z = points_cam[:, 2]
    spacing = stride * z / fx
    step = config.mesh_max_step_m + config.mesh_max_slope * spacing + config.mesh_noise_sigmas * np.sqrt(2.0) * (
        depth_noise_sigma(z, *noise))
    return SurfacePatch(camera, np.asarray(points_world, dtype=np.float64), grid_triangles(pixels, z, stride, step),
                        spacing)


def grid_triangles(pixels: np.ndarray, z: np.ndarray, stride: int, max_step) -> np.ndarray:
    """Triangles joining neighbouring pixels of a regular pixel grid.

    Every 2x2 cell of grid neighbours gives two triangles, (r, c) (r, c+s)
    (r+s, c) and (r, c+s) (r+s, c+s) (r+s, c), kept when all three pixels are
    present and their depths span at most ``max_step`` (a larger step is a
    depth discontinuity: an arm in front of the torso, a silhouette edge).

    Parameters
    ----------
    pixels : (k, 2) int64, (row, col), all on one grid of step ``stride``
    z : (k,) float, metres, depth of each pixel
    stride : int, pixels between grid neighbours
    max_step : float or (k,) float, metres; per pixel, a triangle takes the largest of its three
        (the sensor's noise grows with depth: a Kinect v1 quantizes 4 m in 4.6 cm steps)

    Returns
    -------
    triangles : (t, 3) int64, indices into ``pixels``; both triangles of a
        cell wind the same way (counter-clockwise in (col, row))

    Examples
    --------
    >>> px = np.array([[0, 0], [0, 3], [3, 0], [3, 3]])
    >>> grid_triangles(px, np.array([2.0, 2.0, 2.0, 2.0]), 3, 0.05).tolist()
    [[0, 1, 2], [1, 3, 2]]
    >>> grid_triangles(px, np.array([2.0, 2.0, 2.0, 2.5]), 3, 0.05).tolist()
    [[0, 1, 2]]
    """
    check_shape("pixels", pixels, (None, 2))
    check_shape("z", z, (len(pixels),))
    if len(pixels) < 3:
        return np.zeros((0, 3), np.int64)
    g = (pixels - pixels.min(axis=0)) // stride
    index = np.full(tuple(g.max(axis=0) + 2), -1, np.int64)
    index[g[:, 0], g[:, 1]] = np.arange(len(pixels))
    a, b = index[:-1, :-1].ravel(), index[:-1, 1:].ravel()
    c, d = index[1:, :-1].ravel(), index[1:, 1:].ravel()
    tris = np.concatenate([np.stack([a, b, c], axis=1), np.stack([b, d, c], axis=1)])
    tris = tris[(tris >= 0).all(axis=1)]
    tz = z[tris]
    limit = np.asarray(max_step, dtype=np.float64)
    limit = limit[tris].max(axis=1) if limit.ndim else limit
    return tris[(tz.max(axis=1) - tz.min(axis=1)) <= limit]


def rasterize_triangles(uvz: np.ndarray, shape: tuple[int, int], max_px: int,
                        cull_back: bool = True) -> np.ndarray:
    """Nearest depth per pixel of projected triangles (a vectorised z-buffer).

    :func:`triangle_samples` then :func:`nearest_per_pixel`.

    Examples
    --------
    >>> tri = np.array([[[0.0, 0.0, 2.0], [4.0, 0.0, 2.0], [0.0, 4.0, 2.0]]])
    >>> d = rasterize_triangles(tri, (5, 5), 8)
    >>> int((d > 0).sum()), float(d[1, 1])
    (15, 2.0)
    >>> int((rasterize_triangles(tri[:, ::-1], (5, 5), 8) > 0).sum())  # clockwise: the back
    0
    """
    flat, z, _ = triangle_samples(uvz, shape, max_px, cull_back)
    return nearest_per_pixel(flat, z, shape)


def triangle_samples(uvz: np.ndarray, shape: tuple[int, int], max_px: int,
                     cull_back: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pixels projected triangles cover, with their depths.

    A pixel is covered when its centre (integer coordinates) lies inside the
    triangle; its depth is interpolated perspective-correctly (linearly in
    1/z). Triangles whose projected box is wider than ``max_px`` pixels are
    stretched across a depth edge and are skipped.

    Parameters
    ----------
    uvz : (t, 3, 3) float, per triangle and vertex (u = col, v = row, z metres)
    shape : (h, w) of the image
    max_px : int, pixels
    cull_back : bool
        Skip triangles that wind clockwise in (u, v): seen from behind.

    Returns
    -------
    flat : (n,) int64, row * w + col of each covered pixel
    z : (n,) float64, metres
    drawn : (t,) bool, the triangles that faced the camera (not culled), whatever their size
    """
    check_shape("uvz", uvz, (None, 3, 3))
    h, w = shape
    u, v, z = (np.ascontiguousarray(uvz[..., k]) for k in range(3))
    area = (u[:, 1] - u[:, 0]) * (v[:, 2] - v[:, 0]) - (u[:, 2] - u[:, 0]) * (v[:, 1] - v[:, 0])
    ok = (np.minimum(np.minimum(z[:, 0], z[:, 1]), z[:, 2]) > MIN_VIEW_DEPTH) & (np.abs(area) > 1e-12)
    if cull_back:
        # A surface seen edge-on by the virtual camera flips its winding with the depth noise from triangle to
        # triangle; only triangles clearly turned away (sine of their image angle below -CULL_SLACK) are culled.
        e1 = np.hypot(u[:, 1] - u[:, 0], v[:, 1] - v[:, 0])
        e2 = np.hypot(u[:, 2] - u[:, 0], v[:, 2] - v[:, 0])
        ok &= area > -CULL_SLACK * e1 * e2
    u_lo = np.ceil(np.minimum(np.minimum(u[:, 0], u[:, 1]), u[:, 2]))
    v_lo = np.ceil(np.minimum(np.minimum(v[:, 0], v[:, 1]), v[:, 2]))
    u_hi = np.floor(np.maximum(np.maximum(u[:, 0], u[:, 1]), u[:, 2]))
    v_hi = np.floor(np.maximum(np.maximum(v[:, 0], v[:, 1]), v[:, 2]))
    size = (np.maximum(u_hi - u_lo, v_hi - v_lo) + 1).astype(np.int64)
    facing = ok.copy()
    ok &= (size >= 1) & (size <= max_px)
    sel = np.nonzero(ok)[0]
    if len(sel) == 0:
        return np.zeros(0, np.int64), np.zeros(0), facing
    u, v, z, area, size = u[sel], v[sel], z[sel], area[sel], size[sel]
    u_lo, v_lo = u_lo[sel], v_lo[sel]
    # Barycentric weights and 1/z are linear in the pixel position: w = a du + b dv + c, with (du, dv) the
    # offset from the triangle's box corner, so each costs two multiply-adds per candidate pixel.
    inv = 1.0 / area
    a0, b0 = (v[:, 1] - v[:, 2]) * inv, (u[:, 2] - u[:, 1]) * inv
    a1, b1 = (v[:, 2] - v[:, 0]) * inv, (u[:, 0] - u[:, 2]) * inv
    c0 = (u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1]) * inv + a0 * u_lo + b0 * v_lo
    c1 = (u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2]) * inv + a1 * u_lo + b1 * v_lo
    iz0, iz1, iz2 = 1.0 / z[:, 0], 1.0 / z[:, 1], 1.0 / z[:, 2]
    ai = a0 * (iz0 - iz2) + a1 * (iz1 - iz2)
    bi = b0 * (iz0 - iz2) + b1 * (iz1 - iz2)
    ci = c0 * (iz0 - iz2) + c1 * (iz1 - iz2) + iz2
    flat_all, z_all = [], []
    for k in np.unique(size):
        g = np.nonzero(size == k)[0]
        du, dv = (x.ravel().astype(np.float64) for x in np.meshgrid(np.arange(k), np.arange(k)))
        w0 = a0[g, None] * du + b0[g, None] * dv + c0[g, None]
        w1 = a1[g, None] * du + b1[g, None] * dv + c1[g, None]
        inside = (w0 >= -COVERAGE_EPS) & (w1 >= -COVERAGE_EPS) & (w0 + w1 <= 1.0 + COVERAGE_EPS)
        pu = u_lo[g, None] + du
        pv = v_lo[g, None] + dv
        inside &= (pu >= 0) & (pu < w) & (pv >= 0) & (pv < h)
        tri, cand = np.nonzero(inside)
        gi = g[tri]
        iz = ai[gi] * du[cand] + bi[gi] * dv[cand] + ci[gi]
        flat_all.append((pv[tri, cand] * w + pu[tri, cand]).astype(np.int64))
        z_all.append(1.0 / iz)
    return np.concatenate(flat_all), np.concatenate(z_all), facing


def square_samples(uv: np.ndarray, z: np.ndarray, half: np.ndarray, shape: tuple[int, int],
                   max_px: int) -> tuple[np.ndarray, np.ndarray]:
    """The pixels squares around projected points cover (each point's footprint), with the point's depth.

    Parameters
    ----------
    uv : (n, 2) float, (col, row)
    z : (n,) float, metres
    half : (n,) float, pixels, half the side of each square
    shape : (h, w)
    max_px : int, squares wider than this are skipped

    Returns
    -------
    flat : (m,) int64, row * w + col; z : (m,) float64

    Examples
    --------
    >>> f, d = square_samples(np.array([[2.0, 1.0]]), np.array([3.0]), np.array([1.0]), (4, 5), 8)
    >>> sorted(f.tolist()), d.tolist()
    ([1, 2, 3, 6, 7, 8, 11, 12, 13], [3.0, 3.0, 3.0, 3.0, 3.0, 3.0, 3.0, 3.0, 3.0])
    """
    check_shape("uv", uv, (None, 2))
    h, w = shape
    c0, c1 = np.ceil(uv[:, 0] - half), np.floor(uv[:, 0] + half)
    r0, r1 = np.ceil(uv[:, 1] - half), np.floor(uv[:, 1] + half)
    size = (np.maximum(c1 - c0, r1 - r0) + 1).astype(np.int64)
    ok = (size >= 1) & (size <= max_px)
    flat_all, z_all = [np.zeros(0, np.int64)], [np.zeros(0)]
    for k in np.unique(size[ok]):
        g = np.nonzero(ok & (size == k))[0]
        du, dv = (x.ravel() for x in np.meshgrid(np.arange(k), np.arange(k)))
        pu, pv = c0[g, None] + du, r0[g, None] + dv
        inside = (pu <= c1[g, None]) & (pv <= r1[g, None]) & (pu >= 0) & (pu < w) & (pv >= 0) & (pv < h)
        pt, cand = np.nonzero(inside)
        flat_all.append((pv[pt, cand] * w + pu[pt, cand]).astype(np.int64))
        z_all.append(z[g][pt])
    return np.concatenate(flat_all), np.concatenate(z_all)


def nearest_per_pixel(flat: np.ndarray, z: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Nearest depth per pixel from flat pixel indices (``np.minimum.at``: unbuffered, order-free).

    Parameters
    ----------
    flat : (n,) int64, row * width + col, inside ``shape``
    z : (n,) float, metres
    shape : (h, w)

    Returns
    -------
    depth : (h, w) float32, metres, 0 where no sample fell

    Examples
    --------
    >>> nearest_per_pixel(np.array([0, 0, 3]), np.array([2.5, 2.0, 3.0]), (2, 2)).tolist()
    [[2.0, 0.0], [0.0, 3.0]]
    """
    out = np.full(shape[0] * shape[1], np.inf, np.float32)
    np.minimum.at(out, flat, np.asarray(z, dtype=np.float32))
    out[~np.isfinite(out)] = 0.0
    return out.reshape(shape)


def merge_layers(depths: list[np.ndarray], merge_m: float) -> np.ndarray:
    """One depth image from several cameras' renderings of the same view.

    Per pixel, the nearest surface wins, averaged with every other camera's
    surface within ``merge_m`` behind it: two cameras' slightly misaligned
    copies of one surface (calibration error) become one, while a surface
    that one camera sees far behind another's stays hidden.

    Parameters
    ----------
    depths : list of (h, w) float32, metres, 0 = empty
    merge_m : float, metres

    Returns
    -------
    (h, w) float32, metres, 0 where every input is empty

    Examples
    --------
    >>> a = np.array([[2.00, 0.0, 2.0]], np.float32)
    >>> b = np.array([[2.02, 3.0, 2.5]], np.float32)
    >>> merge_layers([a, b], 0.03).astype(float).round(3).tolist()
    [[2.01, 3.0, 2.0]]
    """
    if not depths:
        raise ValueError("merge_layers: no depth images given")
    stack = np.stack([np.where(d > 0, d, np.inf) for d in depths])
    nearest = stack.min(axis=0)
    near = stack <= nearest[None] + merge_m
    total = np.where(near, stack, 0.0).sum(axis=0)
    count = near.sum(axis=0)
    out = np.where(np.isfinite(nearest), total / np.maximum(count, 1), 0.0)
    return out.astype(np.float32)


def render_surfaces(patches: list[SurfacePatch], world_from_virtual: np.ndarray, intr: Intrinsics,
                    config: VirtualConfig) -> VirtualView:
    """Render the cameras' surface meshes of one person into the virtual camera.

    Each camera's triangles that face the virtual camera are rasterized, and
    each of its vertices on such a triangle (or on none: an isolated sample)
    is drawn as the square of its footprint; one z-buffer per camera, then
    :func:`merge_layers`. The meshes are rasterized at ``config.surface_scale``
    of the virtual image's resolution (pixel (2i, 2j) of the full image is
    pixel (i, j) at scale 0.5, so the pixels the forest classifies on its
    stride-2 grid get exactly the rasterized depth) and brought back to full
    size by :func:`upsample_twice` for the depth features' probes.

    Parameters
    ----------
    patches : list of SurfacePatch, one per camera that saw the person
    world_from_virtual : (4, 4) float64
    intr : Intrinsics, of the virtual camera
    config : VirtualConfig

    Returns
    -------
    VirtualView
    """
    depth = np.zeros((intr.height, intr.width), np.float32)
    empty = VirtualView(depth, intr, world_from_virtual, (0, 0, 0, 0))
    virtual_from_world = np.linalg.inv(world_from_virtual)
    # a mirrored view (frontalize's mirrored back view, determinant -1) reverses every triangle's winding
    mirrored = is_reflection(world_from_virtual)
    scale = config.surface_scale
    projected, lo, hi = [], np.full(2, np.inf), np.full(2, -np.inf)
    for patch in patches:
        pts = transform_points(virtual_from_world, patch.vertices)
        front = pts[:, 2] > MIN_VIEW_DEPTH
        if not front.any():
            continue
        uvz = np.zeros((len(pts), 3))
        uvz[:, 2] = pts[:, 2]
        uvz[front, :2] = project(pts[front], intr) * scale
        tris = patch.triangles[:, ::-1] if mirrored else patch.triangles
        keep = front[tris].all(axis=1)
        half = np.where(front, 0.5 * patch.footprint * intr.fx * scale / np.maximum(pts[:, 2], MIN_VIEW_DEPTH), 0.0)
        projected.append((uvz, tris[keep], front, half))
        used = uvz[front, :2]
        lo, hi = np.minimum(lo, used.min(axis=0)), np.maximum(hi, used.max(axis=0))
    if not projected:
        return empty
    m = config.margin_px
    # the person's box in full-resolution pixels, on even rows/columns so that both scales share its corner
    r0 = int(np.clip(np.floor(lo[1] / scale) - m, 0, intr.height)) // 2 * 2
    r1 = int(np.clip(np.ceil(hi[1] / scale) + m + 1, 0, intr.height))
    c0 = int(np.clip(np.floor(lo[0] / scale) - m, 0, intr.width)) // 2 * 2
    c1 = int(np.clip(np.ceil(hi[0] / scale) + m + 1, 0, intr.width))
    if r1 <= r0 or c1 <= c0:
        return empty
    small = (int(np.ceil((r1 - r0) * scale)), int(np.ceil((c1 - c0) * scale)))
    shift = np.array([c0 * scale, r0 * scale, 0.0])
    max_px = max(1, int(round(config.max_triangle_px * scale)))
    layers = []
    for uvz, tris, front, half in projected:
        local = uvz - shift
        flat_t, z_t, drawn = triangle_samples(local[tris], small, max_px, config.cull_back_faces)
        # a vertex is drawn when a triangle of it faces the camera, or when it has none at all
        on_drawn = np.zeros(len(uvz), bool)
        on_drawn[tris[drawn].ravel()] = True
        on_any = np.zeros(len(uvz), bool)
        on_any[tris.ravel()] = True
        show = front & (on_drawn | ~on_any)
        flat_s, z_s = square_samples(local[show, :2], local[show, 2], half[show], small, max_px)
        layers.append(nearest_per_pixel(np.concatenate([flat_t, flat_s]), np.concatenate([z_t, z_s]), small))
    crop = layers[0] if len(layers) == 1 else merge_layers(layers, config.merge_m)
    if config.surface_see_through:
        crop = remove_see_through(crop, config.occlusion_window_px, config.occlusion_margin)
    crop = fill_holes(crop, config.surface_hole_radius_px * scale, inside_only=True)
    if scale != 1.0:
        crop = upsample_twice(crop)[: r1 - r0, : c1 - c0]
    depth[r0:r1, c0:c1] = crop
    return VirtualView(depth, intr, world_from_virtual, (r0, r1, c0, c1))
