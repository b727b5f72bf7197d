"""Depth-sensor noise models applied to rendered depth and label images.

Pure functions with an explicit random generator. :func:`apply_noise`
dispatches on ``cfg.model``:

``"kinect_v1"`` (structured light, PrimeSense)
    Axial noise sigma_z = a + b (z - z0)^2 (Nguyen, Izadi and Lovell 2012,
    a = 1.2 mm, b = 1.9 mm/m^2, z0 = 0.4 m) as the *total* spread, part of
    which is the quantisation of depth in disparity space (1/8 pixel steps of
    a 7.5 cm baseline, f = 580 px camera: the depth step grows as z^2, 7 cm
    at 5 m); ragged silhouettes (edge pixels take a neighbour's depth and
    label); the projector shadow (a band of missing pixels on the far side of
    every depth discontinuity, on the side away from the projector); missing
    pixels on surfaces seen at grazing angles; small random holes; range
    limits.
``"kinect_v2"`` (time of flight)
    Smaller axial noise growing linearly with depth (1.5 mm at 1 m); flying
    pixels at depth discontinuities (depths mixed between the two sides);
    pixels lost on silhouettes against empty space, grazing surfaces and dark
    patches (random holes); a narrow illumination shadow; range limits.
``"none"``
    Depth and labels unchanged.

Every pixel that ends with depth 0 gets label 0 (no measurement).

To stay fast on 640x480 images, all work happens on the bounding box of the
valid pixels plus a small margin: outside it every pixel is empty and stays so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from depthskel.camera import Intrinsics
from depthskel.config import option
from depthskel.errors import ConfigError, bad_value, check_shape
from depthskel.parts import BACKGROUND

MODELS = ("kinect_v1", "kinect_v2", "none")
"""Names of the noise models."""

EDGE_ANGLE_DEG = 87.0
"""degrees: a step between neighbouring pixels steeper than a surface tilted
this far from the viewing ray counts as a depth discontinuity (an occlusion
edge) rather than a continuous, slanted surface. The jump threshold is
z * tan(EDGE_ANGLE_DEG) / f per pixel, so it scales with depth and focal
length."""

SHADOW_TOLERANCE_PX = 0.25
"""pixels: a point is in the projector shadow when a pixel to its projector
side maps to a projector column at least this much smaller (the slack keeps
slanted but visible surfaces lit despite discrete sampling)."""

CROP_MARGIN_PX = 3
"""pixels: margin around the valid pixels' bounding box in which noise is
computed (edge jitter moves pixels by one; the normal estimate needs one)."""


# ---------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------


def _check_range(where: str, key: str, pair) -> None:
    if pair[0] > pair[1]:
        raise ConfigError(bad_value(where, key, list(pair), "[low, high] with low <= high"))


@dataclass
class KinectV1Noise:
    """Structured-light (Kinect v1 / Xtion) noise parameters."""

    sigma_a_m: float = option(
        0.0012, "axial noise constant term a of sigma_z = a + b (z - z0)^2, metres", lo=0.0, hi=0.05
    )
    sigma_b_m: float = option(0.0019, "axial noise quadratic term b, metres per metre^2", lo=0.0, hi=0.05)
    sigma_z0_m: float = option(0.4, "axial noise reference depth z0, metres", lo=0.0, hi=2.0)
    baseline_m: float = option(
        0.075, "projector to IR camera baseline, metres (shadow width and disparity)", lo=0.0, hi=0.3
    )
    disparity_focal_px: float = option(
        580.0, "IR camera focal length for disparity quantisation, pixels", lo=100.0, hi=3000.0
    )
    subpixel_steps: int = option(
        8, "disparity steps per pixel (1/8 px sub-pixel on Kinect v1); 0 = no quantisation", lo=0, hi=64
    )
    projector_side: str = option(
        "right", "side of the IR camera the projector is on, seen from behind the camera", choices=("right", "left")
    )
    edge_jitter_probability: float = option(
        0.5, "chance that a pixel on a depth edge takes a random neighbour's depth and label", lo=0.0, hi=1.0
    )
    grazing_cos_min: float = option(
        0.15, "pixels whose surface normal makes a cosine below this with the ray are lost", lo=0.0, hi=1.0
    )
    grazing_cos_soft: float = option(
        0.1, "above grazing_cos_min the loss chance falls linearly to 0 over this cosine width", lo=0.0, hi=1.0
    )
    blob_rate: float = option(3.0, "mean number of random holes per 10000 valid pixels", lo=0.0, hi=100.0)
    blob_radius_px: list[float] = option(
        [1.0, 3.0], "radius range of a random hole, pixels [low, high]", lo=0.5, hi=50.0, length=2
    )
    min_range_m: float = option(0.4, "nearest measurable depth, metres", lo=0.0, hi=3.0)
    max_range_m: float = option(6.0, "farthest measurable depth, metres (Kinect v1: 4.5 to 8)", lo=0.5, hi=20.0)


@dataclass
class KinectV2Noise:
    """Time-of-flight (Kinect v2) noise parameters."""

    sigma_a_m: float = option(0.0005, "axial noise constant term a of sigma_z = a + b z, metres", lo=0.0, hi=0.05)
    sigma_b: float = option(0.001, "axial noise linear term b, metres per metre of depth", lo=0.0, hi=0.05)
    flying_probability: float = option(
        0.5, "chance that a pixel on a depth discontinuity gets a depth mixed between its two sides", lo=0.0, hi=1.0
    )
    silhouette_drop_probability: float = option(
        0.3, "chance that a pixel on an outline against empty space is lost", lo=0.0, hi=1.0
    )
    illumination_baseline_m: float = option(
        0.02, "emitter to camera offset, metres (width of the narrow shadow)", lo=0.0, hi=0.3
    )
    grazing_cos_min: float = option(
        0.1, "pixels whose surface normal makes a cosine below this with the ray are lost", lo=0.0, hi=1.0
    )
    grazing_cos_soft: float = option(
        0.1, "above grazing_cos_min the loss chance falls linearly to 0 over this cosine width", lo=0.0, hi=1.0
    )
    blob_rate: float = option(
        2.0, "mean number of random holes (dark patches) per 10000 valid pixels", lo=0.0, hi=100.0
    )
    blob_radius_px: list[float] = option(
        [1.0, 4.0], "radius range of a random hole, pixels [low, high]", lo=0.5, hi=50.0, length=2
    )
    min_range_m: float = option(0.5, "nearest measurable depth, metres", lo=0.0, hi=3.0)
    max_range_m: float = option(6.0, "farthest measurable depth, metres (Kinect v2: 4.5 to 8)", lo=0.5, hi=20.0)


@dataclass
class NoiseConfig:
    """Which sensor noise to apply, and each model's parameters."""

    model: str = option("kinect_v1", "noise model", choices=MODELS)
    kinect_v1: KinectV1Noise = option(KinectV1Noise(), "structured-light noise parameters")
    kinect_v2: KinectV2Noise = option(KinectV2Noise(), "time-of-flight noise parameters")

    def validate(self, where: str) -> None:
        for name in ("kinect_v1", "kinect_v2"):
            sub = getattr(self, name)
            _check_range(where, f"noise.{name}.blob_radius_px", sub.blob_radius_px)
            if sub.min_range_m >= sub.max_range_m:
                raise ConfigError(
                    bad_value(
                        where,
                        f"noise.{name}.min_range_m",
                        sub.min_range_m,
                        f"less than max_range_m ({sub.max_range_m})",
                    )
                )


# ---------------------------------------------------------------------------
# Building blocks (pure functions over arrays)
# ---------------------------------------------------------------------------


def axial_sigma_kinect_v1(z: np.ndarray, a: float = 0.0012, b: float = 0.0019, z0: float = 0.4) -> np.ndarray:
    """Axial (depth) noise of a Kinect v1, Nguyen et al. 2012.

    Parameters
    ----------
    z : (...) float, metres
    a, b, z0 : float
        sigma_z = a + b (z - z0)^2 in metres.

    Returns
    -------
    sigma : (...) float64, metres
    """
    z = np.asarray(z, dtype=np.float64)
    return a + b * (z - z0) ** 2


def disparity_step(z: np.ndarray, focal_px: float, baseline_m: float, subpixel_steps: int) -> np.ndarray:
    """Depth step of disparity quantisation at depth z, z^2 / (f b steps).

    Parameters
    ----------
    z : (...) float, metres

    Returns
    -------
    step : (...) float64, metres
    """
    z = np.asarray(z, dtype=np.float64)
    return z * z / (focal_px * baseline_m * subpixel_steps)


def quantise_disparity(depth: np.ndarray, focal_px: float, baseline_m: float, subpixel_steps: int) -> np.ndarray:
    """Round depth to the nearest disparity step of a structured-light sensor.

    Parameters
    ----------
    depth : (h, w) float, metres, 0 = no measurement
    focal_px : float, pixels
    baseline_m : float, metres
    subpixel_steps : int
        Steps per pixel of disparity (8 on Kinect v1).

    Returns
    -------
    depth : (h, w) float32, metres
    """
    check_shape("depth", depth, (None, None))
    out = np.zeros(depth.shape, dtype=np.float32)
    valid = depth > 0
    k = focal_px * baseline_m * subpixel_steps  # disparity steps times depth
    steps = np.rint(k / depth[valid].astype(np.float64))
    steps = np.maximum(steps, 1.0)
    out[valid] = (k / steps).astype(np.float32)
    return out


def edge_threshold(depth: np.ndarray, focal_px: float) -> np.ndarray:
    """Per-pixel depth jump that marks a discontinuity, metres (see EDGE_ANGLE_DEG)."""
    return depth * (math.tan(math.radians(EDGE_ANGLE_DEG)) / focal_px)


def _neighbour_views(a: np.ndarray, fill):
    """(up, down, left, right) neighbours of each pixel, padded with ``fill``."""
    p = np.pad(a, 1, mode="constant", constant_values=fill)
    return p[:-2, 1:-1], p[2:, 1:-1], p[1:-1, :-2], p[1:-1, 2:]


def discontinuity_mask(depth: np.ndarray, focal_px: float) -> np.ndarray:
    """Pixels on a depth edge: a 4-neighbour is empty-vs-valid or jumps in depth.

    Parameters
    ----------
    depth : (h, w) float, metres, 0 = no measurement
    focal_px : float, pixels

    Returns
    -------
    mask : (h, w) bool
        True on both sides of every edge (valid and empty pixels).
    """
    check_shape("depth", depth, (None, None))
    valid = depth > 0
    thr = edge_threshold(depth, focal_px)
    mask = np.zeros(depth.shape, dtype=bool)
    for nb, nb_thr in zip(_neighbour_views(depth, 0.0), _neighbour_views(thr, 0.0), strict=True):
        nb_valid = nb > 0
        step = np.abs(nb - depth) > np.maximum(thr, nb_thr)
        mask |= (valid != nb_valid) | (valid & nb_valid & step)
    return mask


def jitter_edges(depth: np.ndarray, labels: np.ndarray, mask: np.ndarray, probability: float, rng: np.random.Generator):
    """Move edge pixels by about one pixel: each takes a random neighbour's depth and label.

    Parameters
    ----------
    depth : (h, w) float32, metres
    labels : (h, w) uint8
    mask : (h, w) bool
        Candidate pixels (edges).
    probability : float
        Chance that a candidate pixel is replaced.
    rng : numpy.random.Generator

    Returns
    -------
    depth, labels : new arrays; depth and label always move together.
    """
    check_shape("labels", labels, depth.shape)
    check_shape("mask", mask, depth.shape)
    depth, labels = depth.copy(), labels.copy()
    rows, cols = np.nonzero(mask)
    pick = rng.random(rows.size) < probability
    rows, cols = rows[pick], cols[pick]
    offsets = rng.integers(-1, 2, size=(rows.size, 2))
    src_r = np.clip(rows + offsets[:, 0], 0, depth.shape[0] - 1)
    src_c = np.clip(cols + offsets[:, 1], 0, depth.shape[1] - 1)
    # Read from the untouched source so replacements do not cascade.
    new_d = depth[src_r, src_c]
    new_l = labels[src_r, src_c]
    depth[rows, cols] = new_d
    labels[rows, cols] = new_l
    return depth, labels


def projector_shadow(depth: np.ndarray, focal_px: float, baseline_m: float, side: str = "right") -> np.ndarray:
    """Pixels the camera sees but a laterally offset emitter does not light.

    The emitter sits ``baseline_m`` to the camera's right (+x) or left. A
    point at column u and depth z lies on the emitter's column
    u_p = u - f b / z (right side); a nearer surface further towards the
    emitter with a smaller u_p hides it. The band appears on the side of an
    occluding edge away from the emitter, as wide as f b (1/z_near - 1/z_far).

    Parameters
    ----------
    depth : (h, w) float, metres, 0 = no measurement
    focal_px : float, pixels (of this image)
    baseline_m : float, metres
    side : {"right", "left"}

    Returns
    -------
    shadow : (h, w) bool
    """
    check_shape("depth", depth, (None, None))
    if side not in ("right", "left"):
        raise ValueError(f"side: expected 'right' or 'left', got {side!r}")
    if baseline_m <= 0:
        return np.zeros(depth.shape, dtype=bool)
    d = depth if side == "right" else depth[:, ::-1]
    w = d.shape[1]
    with np.errstate(divide="ignore"):
        shift = np.where(d > 0, focal_px * baseline_m / np.where(d > 0, d, 1.0), 0.0)
    u_p = np.where(d > 0, np.arange(w, dtype=np.float64)[None, :] - shift, np.inf)
    # Smallest emitter column among pixels strictly to the emitter side.
    cummin = np.minimum.accumulate(u_p[:, ::-1], axis=1)[:, ::-1]
    right_min = np.full_like(u_p, np.inf)
    right_min[:, :-1] = cummin[:, 1:]
    shadow = (d > 0) & (right_min <= u_p - SHADOW_TOLERANCE_PX)
    return shadow if side == "right" else shadow[:, ::-1]


def incidence_cosine(depth: np.ndarray, intr: Intrinsics, origin: tuple[int, int] = (0, 0)) -> np.ndarray:
    """Cosine between the surface normal and the viewing ray, from depth gradients.

    For P(u, v) = z r with r = ((u - cx)/fx, (v - cy)/fy, 1), the normal is
    n = (-a, -b, a r_x + b r_y + z) with a = fx dz/du, b = fy dz/dv, and
    n . r = z, so cos = z / (|n| |r|). Gradients are central differences over
    neighbours on the same continuous surface (one-sided at edges).

    Parameters
    ----------
    depth : (h, w) float, metres, 0 = no measurement
        May be a crop of the image; ``origin`` gives its top-left pixel.
    intr : Intrinsics
    origin : (row, col)

    Returns
    -------
    cos : (h, w) float32
        In [0, 1]; 0 on surfaces steeper than EDGE_ANGLE_DEG (a depth jump
        on both sides in the same direction); 1 where unknown (empty or
        isolated pixels).
    """
    check_shape("depth", depth, (None, None))
    # float32 throughout: cosines need ~3 digits and this is the hot path.
    z = depth.astype(np.float32, copy=False)
    valid = z > 0
    thr = z * np.float32(math.tan(math.radians(EDGE_ANGLE_DEG)) / intr.fx)
    up, down, left, right = _neighbour_views(z, 0.0)

    def grad(prev, nxt):
        d_p = z - prev
        d_n = nxt - z
        ok_p = valid & (prev > 0) & (np.abs(d_p) <= thr)
        ok_n = valid & (nxt > 0) & (np.abs(d_n) <= thr)
        count = ok_p.astype(np.float32) + ok_n
        # Central difference where both neighbours are on the same surface,
        # one-sided where only one is, 0 where neither.
        g = (d_p * ok_p + d_n * ok_n) / np.maximum(count, 1.0)
        # Steeper than an edge on both sides, in the same direction: a
        # surface seen almost edge-on, not an occlusion edge (which has a
        # jump on one side only).
        steep = valid & (prev > 0) & (nxt > 0) & (count == 0) & (d_p * d_n > 0)
        return g, count > 0, steep

    zu, ok_u, steep_u = grad(left, right)
    zv, ok_v, steep_v = grad(up, down)
    h, w = z.shape
    rx = (((np.arange(w) + origin[1]) - intr.cx) / intr.fx).astype(np.float32)[None, :]
    ry = (((np.arange(h) + origin[0]) - intr.cy) / intr.fy).astype(np.float32)[:, None]
    a = zu * np.float32(intr.fx)
    b = zv * np.float32(intr.fy)
    nz = a * rx + b * ry + z
    norm_nr = np.sqrt((a * a + b * b + nz * nz) * (rx * rx + ry * ry + 1.0))
    known = valid & (ok_u | ok_v) & (norm_nr > 0)
    cos = np.ones(z.shape, dtype=np.float32)
    cos[known] = z[known] / norm_nr[known]
    cos[steep_u | steep_v] = 0.0
    return np.clip(cos, 0.0, 1.0).astype(np.float32)


def grazing_dropout(cos: np.ndarray, cos_min: float, cos_soft: float, rng: np.random.Generator) -> np.ndarray:
    """Pixels lost at grazing incidence.

    Lost for sure below ``cos_min``; above it the chance falls linearly to 0
    at ``cos_min + cos_soft``.

    Returns
    -------
    lost : (h, w) bool
    """
    if cos_soft > 0:
        p = np.clip((cos_min + cos_soft - cos) / cos_soft, 0.0, 1.0)
        return rng.random(cos.shape) < p
    return cos < cos_min


def random_holes(
    valid: np.ndarray, rate: float, radius_px: tuple[float, float], rng: np.random.Generator
) -> np.ndarray:
    """Small round holes at random valid pixels.

    Parameters
    ----------
    valid : (h, w) bool
    rate : float
        Mean number of holes per 10000 valid pixels (Poisson).
    radius_px : (low, high) float, pixels
    rng : numpy.random.Generator

    Returns
    -------
    holes : (h, w) bool
    """
    check_shape("valid", valid, (None, None))
    holes = np.zeros(valid.shape, dtype=np.uint8)
    rows, cols = np.nonzero(valid)
    n = rng.poisson(rate * rows.size / 1e4) if rows.size else 0
    if n:
        pick = rng.integers(0, rows.size, size=n)
        radii = rng.uniform(radius_px[0], radius_px[1], size=n)
        for r, c, rad in zip(rows[pick], cols[pick], radii, strict=True):
            # cv2 draws with 1/16 px precision through the shift argument.
            cv2.circle(
                holes, (int(c) * 16, int(r) * 16), int(round(rad * 16)), 1, thickness=-1, lineType=cv2.LINE_8, shift=4
            )
    return holes.astype(bool)


def flying_pixels(depth: np.ndarray, labels: np.ndarray, focal_px: float, probability: float, rng: np.random.Generator):
    """Time-of-flight mixed pixels at depth discontinuities.

    A pixel next to a neighbour across a depth jump gets, with
    ``probability``, a depth alpha of the way to that neighbour's
    (alpha uniform in (0, 1)) and the label of whichever side it ends nearer to.

    Parameters
    ----------
    depth : (h, w) float32, metres
    labels : (h, w) uint8
    focal_px : float, pixels
    probability : float
    rng : numpy.random.Generator

    Returns
    -------
    depth, labels : new arrays
    """
    check_shape("labels", labels, depth.shape)
    depth, labels = depth.copy(), labels.copy()
    valid = depth > 0
    thr = edge_threshold(depth, focal_px)
    # The neighbour across the largest jump, among the 4-neighbours.
    best = np.zeros(depth.shape, dtype=np.float32)
    best_jump = np.zeros(depth.shape, dtype=np.float32)
    best_label = np.zeros(labels.shape, dtype=np.uint8)
    for nb, nb_l in zip(_neighbour_views(depth, 0.0), _neighbour_views(labels, 0), strict=True):
        jump = np.where(valid & (nb > 0), np.abs(nb - depth), 0.0)
        take = (jump > thr) & (jump > best_jump)
        best = np.where(take, nb, best)
        best_jump = np.where(take, jump, best_jump)
        best_label = np.where(take, nb_l, best_label)
    rows, cols = np.nonzero(best_jump > 0)
    pick = rng.random(rows.size) < probability
    rows, cols = rows[pick], cols[pick]
    alpha = rng.random(rows.size).astype(np.float32)
    z0 = depth[rows, cols]
    depth[rows, cols] = z0 + alpha * (best[rows, cols] - z0)
    labels[rows, cols] = np.where(alpha > 0.5, best_label[rows, cols], labels[rows, cols])
    return depth, labels


# ---------------------------------------------------------------------------
# Models
# ---------------------------------------------------------------------------


def _kinect_v1(depth, labels, intr, cfg: KinectV1Noise, rng, origin):
    valid0 = depth > 0
    shadow = projector_shadow(depth, intr.fx, cfg.baseline_m, cfg.projector_side)
    lost = shadow | grazing_dropout(
        incidence_cosine(depth, intr, origin), cfg.grazing_cos_min, cfg.grazing_cos_soft, rng
    )
    edges = discontinuity_mask(depth, intr.fx)
    depth, labels = jitter_edges(depth, labels, edges, cfg.edge_jitter_probability, rng)
    valid = depth > 0
    z = depth[valid].astype(np.float64)
    sigma = axial_sigma_kinect_v1(z, cfg.sigma_a_m, cfg.sigma_b_m, cfg.sigma_z0_m)
    if cfg.subpixel_steps > 0 and cfg.baseline_m > 0:
        # The Nguyen et al. spread was measured on quantised output: add only
        # the part that quantisation (variance step^2 / 12) does not supply.
        step = disparity_step(z, cfg.disparity_focal_px, cfg.baseline_m, cfg.subpixel_steps)
        sigma = np.sqrt(np.maximum(sigma * sigma - step * step / 12.0, 0.0))
    noisy = np.zeros_like(depth)
    noisy[valid] = (z + sigma * rng.standard_normal(z.size)).astype(np.float32)
    noisy[valid] = np.maximum(noisy[valid], np.float32(1e-3))
    if cfg.subpixel_steps > 0 and cfg.baseline_m > 0:
        noisy = quantise_disparity(noisy, cfg.disparity_focal_px, cfg.baseline_m, cfg.subpixel_steps)
    lost |= random_holes(valid0, cfg.blob_rate, cfg.blob_radius_px, rng)
    lost |= (noisy < cfg.min_range_m) | (noisy > cfg.max_range_m)
    noisy[lost] = 0.0
    return noisy, labels


def _kinect_v2(depth, labels, intr, cfg: KinectV2Noise, rng, origin):
    valid0 = depth > 0
    shadow = projector_shadow(depth, intr.fx, cfg.illumination_baseline_m, "right")
    lost = shadow | grazing_dropout(
        incidence_cosine(depth, intr, origin), cfg.grazing_cos_min, cfg.grazing_cos_soft, rng
    )
    # Outline pixels against empty space return little light: valid pixels
    # with an empty 4-neighbour.
    empty_nb = np.zeros(depth.shape, dtype=bool)
    for nb in _neighbour_views(depth, 0.0):
        empty_nb |= nb <= 0
    outline = valid0 & empty_nb
    lost |= outline & (rng.random(depth.shape) < cfg.silhouette_drop_probability)
    depth, labels = flying_pixels(depth, labels, intr.fx, cfg.flying_probability, rng)
    valid = depth > 0
    z = depth[valid].astype(np.float64)
    sigma = cfg.sigma_a_m + cfg.sigma_b * z
    noisy = np.zeros_like(depth)
    noisy[valid] = np.maximum(z + sigma * rng.standard_normal(z.size), 1e-3).astype(np.float32)
    lost |= random_holes(valid0, cfg.blob_rate, cfg.blob_radius_px, rng)
    lost |= (noisy < cfg.min_range_m) | (noisy > cfg.max_range_m)
    noisy[lost] = 0.0
    return noisy, labels


def apply_noise(
    depth: np.ndarray, labels: np.ndarray, intrinsics: Intrinsics, cfg: NoiseConfig, rng: np.random.Generator
):
    """Turn a clean rendered depth/label pair into a sensor-like one.

    Parameters
    ----------
    depth : (h, w) float32, metres, 0 = nothing rendered
    labels : (h, w) uint8, part ids, 0 = not a person
    intrinsics : Intrinsics
        Of this image (edge thresholds, shadow width and normals use it).
    cfg : NoiseConfig
    rng : numpy.random.Generator

    Returns
    -------
    depth : (h, w) float32, metres, 0 = no measurement
    labels : (h, w) uint8; 0 wherever depth is 0
    """
    check_shape("depth", depth, (intrinsics.height, intrinsics.width))
    check_shape("labels", labels, depth.shape)
    depth = np.asarray(depth, dtype=np.float32)
    labels = np.asarray(labels, dtype=np.uint8)
    if cfg.model == "none":
        out_l = labels.copy()
        out_l[depth <= 0] = BACKGROUND
        return depth.copy(), out_l
    if cfg.model not in MODELS:
        raise ValueError(f"cfg.model: expected one of {', '.join(MODELS)}, got {cfg.model!r}")
    out_d = np.zeros_like(depth)
    out_l = np.zeros_like(labels)
    rows = np.flatnonzero((depth > 0).any(axis=1))
    if rows.size == 0:
        return out_d, out_l
    cols = np.flatnonzero((depth > 0).any(axis=0))
    r0 = max(rows[0] - CROP_MARGIN_PX, 0)
    r1 = min(rows[-1] + CROP_MARGIN_PX + 1, depth.shape[0])
    c0 = max(cols[0] - CROP_MARGIN_PX, 0)
    c1 = min(cols[-1] + CROP_MARGIN_PX + 1, depth.shape[1])
    crop_d, crop_l = depth[r0:r1, c0:c1], labels[r0:r1, c0:c1]
    model = _kinect_v1 if cfg.model == "kinect_v1" else _kinect_v2
    sub = cfg.kinect_v1 if cfg.model == "kinect_v1" else cfg.kinect_v2
    nd, nl = model(crop_d, crop_l, intrinsics, sub, rng, (r0, c0))
    nl = nl.copy()
    nl[nd <= 0] = BACKGROUND
    out_d[r0:r1, c0:c1] = nd
    out_l[r0:r1, c0:c1] = nl
    return out_d, out_l
