"""Depth-comparison features (Shotton et al. 2011) with an exact probe rule.

The feature of pixel ``x`` on depth image ``d`` with offsets ``u, v`` is::

    f(x) = d(x + u / d(x)) - d(x + v / d(x))

``u`` and ``v`` are in pixel-metres: dividing by the pixel's own depth makes
a feature the same physical displacement at any distance. A probe that lands
outside the image, or on a pixel without depth (0, or not finite), reads
:data:`depthskel.tolerances.BACKGROUND_DEPTH`; a classified pixel without
depth divides by ``BACKGROUND_DEPTH`` too.

Probe rule (float32, every step IEEE-rounded, so numpy here and the ONNX
graph of :mod:`forest.onnx_export` agree bit for bit)::

    padded_row = floor(u_row / d(x) + (row + 1.5))   # float32 Div, Add, Floor
    probe_row  = padded_row - 1

i.e. ``row + u_row / d`` rounded half up, and the same for columns. ``+ 1``
indexes a copy of the image padded by one background pixel on every side
and to a square ``S = max(h, w)`` (:func:`padded_background`); padded
coordinates are clipped to ``[0, S + 1]`` so every probe off the image
reads background.
"""

from __future__ import annotations

import numpy as np

from depthskel.errors import check_shape
from depthskel.tolerances import BACKGROUND_DEPTH

PROBE_RULE = (
    "probe_row = floor(float32(u_row) / float32(d) + float32(row + 1.5)) - 1, same for col; "
    "d = depth at the pixel, or BACKGROUND_DEPTH where it is not > 0; probes off the image "
    "or on depth not > 0 read BACKGROUND_DEPTH; f = probe_u - probe_v in float32"
)
"""The probe rounding rule as stored in the model metadata."""

SHOTTON_MAX_OFFSET = 129.0
"""pixel-metres: the largest probe offset of Shotton et al. (2011)."""

OFFSET_COLUMNS = ("u_row", "u_col", "v_row", "v_col")
"""Column order of an offsets array."""

FEATURE_CHUNK = 4_000_000
"""Feature values computed per numpy pass (bounds the temporaries to ~100 MB)."""


def draw_offsets(
    n: int, max_offset: float, unary_fraction: float, rng: np.random.Generator
) -> np.ndarray:
    """Draw the candidate pool of feature offsets.

    Each of ``u`` and ``v`` is drawn uniformly in the disc of radius
    ``max_offset`` (so no direction is favoured, unlike a square); for a
    fraction ``unary_fraction`` of the features ``v`` is 0, which turns the
    feature into ``d(x + u / d) - d(x)``, the depth step relative to the pixel
    itself (the most useful single probe for limb edges).

    Parameters
    ----------
    n : int
        Number of features.
    max_offset : float, pixel-metres
    unary_fraction : float in [0, 1]
    rng : numpy Generator

    Returns
    -------
    offsets : (n, 4) float32, pixel-metres
        Columns :data:`OFFSET_COLUMNS`; values rounded to 1/16 pixel-metre
        so they print and store exactly.
    """
    if n < 1:
        raise ValueError(f"n: expected >= 1 features, got {n}")

    def disc(k):
        radius = max_offset * np.sqrt(rng.random(k))
        angle = rng.random(k) * 2.0 * np.pi
        return np.stack([radius * np.sin(angle), radius * np.cos(angle)], axis=1)

    u = disc(n)
    v = disc(n)
    v[rng.random(n) < unary_fraction] = 0.0
    return (np.round(np.concatenate([u, v], axis=1) * 16.0) / 16.0).astype(np.float32)


def padded_background(depth: np.ndarray) -> np.ndarray:
    """The depth image as every probe reads it.

    Parameters
    ----------
    depth : (h, w) float32, metres
        0 (or not finite) = no measurement.

    Returns
    -------
    padded : (S + 2, S + 2) float32, metres, S = max(h, w)
        ``padded[r + 1, c + 1] = depth[r, c]`` where that is > 0, else
        BACKGROUND_DEPTH; the border and the squaring margin are
        BACKGROUND_DEPTH too.

    A 1 x 2 image (2 m, no depth) becomes 4 x 4, background (10 m) but for the 2 m pixel:

    >>> padded_background(np.array([[2.0, 0.0]], np.float32))
    array([[10., 10., 10., 10.],
           [10.,  2., 10., 10.],
           [10., 10., 10., 10.],
           [10., 10., 10., 10.]], dtype=float32)
    """
    depth = np.asarray(depth, dtype=np.float32)
    if depth.ndim != 2:
        raise ValueError(f"depth: expected shape (h, w), got {depth.shape}")
    h, w = depth.shape
    side = max(h, w) + 2
    out = np.full((side, side), BACKGROUND_DEPTH, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        out[1 : h + 1, 1 : w + 1] = np.where(depth > 0, depth, np.float32(BACKGROUND_DEPTH))
    return out


def pixel_depth(depth: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """Depth used to normalise the offsets of each pixel.

    Parameters
    ----------
    depth : (h, w) float32, metres
    pixels : (n, 2) int64, (row, col) inside the image

    Returns
    -------
    (n,) float32, metres: the pixel's depth, BACKGROUND_DEPTH where it is not > 0.

    >>> pixel_depth(np.array([[2.5, 0.0, np.nan]], np.float32), np.array([[0, 0], [0, 1], [0, 2]]))
    array([ 2.5, 10. , 10. ], dtype=float32)
    """
    check_pixels(pixels, np.shape(depth))
    d = np.asarray(depth, dtype=np.float32)[pixels[:, 0], pixels[:, 1]]
    with np.errstate(invalid="ignore"):
        return np.where(d > 0, d, np.float32(BACKGROUND_DEPTH)).astype(np.float32)


def check_pixels(pixels: np.ndarray, shape: tuple[int, int]) -> None:
    """Raise ValueError unless ``pixels`` is (n, 2) integer (row, col) inside ``shape``."""
    check_shape("pixels", pixels, (None, 2))
    if not np.issubdtype(np.asarray(pixels).dtype, np.integer):
        raise ValueError(f"pixels: expected integer (row, col), got {np.asarray(pixels).dtype}")
    if len(pixels) and (
        pixels[:, 0].min() < 0
        or pixels[:, 1].min() < 0
        or pixels[:, 0].max() >= shape[0]
        or pixels[:, 1].max() >= shape[1]
    ):
        raise ValueError(f"pixels: every (row, col) must lie inside the {shape[1]}x{shape[0]} image")


def probe_values(
    padded: np.ndarray, pixels: np.ndarray, d: np.ndarray, offsets: np.ndarray
) -> np.ndarray:
    """Depth read by the probes of one offset pair per pixel and column.

    Parameters
    ----------
    padded : (S + 2, S + 2) float32, from :func:`padded_background`
    pixels : (n, 2) int64, (row, col)
    d : (n,) float32, metres, from :func:`pixel_depth`
    offsets : (n, k, 4) float32, pixel-metres
        The offsets evaluated at each pixel (k of them).

    Returns
    -------
    (n, k) float32 : the feature ``d(x + u/d) - d(x + v/d)`` per pixel and offset.
    """
    side = padded.shape[0]
    base = (pixels.astype(np.float32) + np.float32(1.5))[:, None, :]  # padded, half up
    base = np.concatenate([base, base], axis=2)  # (n, 1, 4): row, col, row, col
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        probe = np.floor(offsets / d[:, None, None] + base)
        probe = np.clip(probe, np.float32(0.0), np.float32(side - 1))
    probe = probe.astype(np.int64)
    flat = padded.reshape(-1)
    a = flat[probe[..., 0] * side + probe[..., 1]]
    b = flat[probe[..., 2] * side + probe[..., 3]]
    return a - b


def depth_features(depth: np.ndarray, pixels: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Every feature of a pool at the given pixels.

    Parameters
    ----------
    depth : (h, w) float32, metres
        0 = no measurement.
    pixels : (n, 2) int64, (row, col) inside the image
    offsets : (F, 4) float32, pixel-metres
        Columns :data:`OFFSET_COLUMNS`.

    Returns
    -------
    features : (n, F) float32, metres
    """
    offsets = np.asarray(offsets, dtype=np.float32)
    check_shape("offsets", offsets, (None, 4))
    pixels = np.asarray(pixels)
    d = pixel_depth(depth, pixels)
    padded = padded_background(depth)
    n, n_feat = len(pixels), len(offsets)
    out = np.empty((n, n_feat), dtype=np.float32)
    step = max(1, FEATURE_CHUNK // max(n_feat, 1))
    for start in range(0, n, step):
        sl = slice(start, start + step)
        k = len(pixels[sl])
        out[sl] = probe_values(padded, pixels[sl], d[sl], np.broadcast_to(offsets, (k, n_feat, 4)))
    return out
