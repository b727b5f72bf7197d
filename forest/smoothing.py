"""Part probabilities averaged over each pixel's neighbours on the same surface.

A tree's leaf is a guess from a few hundred depth comparisons; the pixels next
to one another on a body read nearly the same comparisons but land in
different leaves, so the forest's per-pixel labels are speckled (a shin pixel
inside the thigh). Averaging each classified pixel's 24 probabilities with
those of the classified pixels within a few centimetres of it, on the same
surface (depth within a tolerance, so that an arm held in front of the chest
does not borrow the chest's labels), removes the speckle: on the held-out
images of the shipped model, frontal pixel accuracy 0.716 -> 0.776, on the
left-out ones 0.686 -> 0.751 (forest/FOREST.md, "Twelfth round").

The neighbourhood is a disc of ``radius_m`` on the body, turned into pixels
at the pixels' median depth (one radius per image: a person's depth varies
far less than the radius tolerates), sampled on a grid of ``stride`` (the
runtime classifies every ``stride``-th pixel) and at most
:data:`MAX_STEPS_PER_RADIUS` steps per radius (a finer sample changes the
average by nothing measurable and costs its square).
"""

from __future__ import annotations

import numpy as np

from depthskel.errors import check_shape

RADIUS_M = 0.06
"""metres: the default radius on the body. Chosen on validation images of seeds not scored anywhere else
(400 of the held-out kind, seed 700000; 400 of the left-out kind, 800000), frontal pixel accuracy of the
shipped model: 0.03 / 0.045 / 0.06 / 0.08 / 0.10 m at a 0.1 m tolerance gave 0.788 / 0.793 / 0.794 / 0.790 /
0.780 and, left-out kind, 0.741 / 0.747 / 0.7505 / 0.751 / 0.747 (no smoothing: 0.724 / 0.680)."""

DEPTH_TOLERANCE_M = 0.10
"""metres: the default depth tolerance. On the same images, 0.05 / 0.10 / 0.15 m at a 0.06 m radius gave
0.793 / 0.794 / 0.791 and, left-out kind, 0.749 / 0.7505 / 0.747."""

MAX_STEPS_PER_RADIUS = 5
"""Offsets per radius along each axis, at most: with every pixel classified (evaluation) a 10-pixel radius is
sampled every 2 pixels, 81 offsets, not 317."""


def disc_offsets(radius_px: float, stride: int) -> np.ndarray:
    """(m, 2) int64 (row, col) offsets on a grid of ``stride`` (coarsened to at most
    :data:`MAX_STEPS_PER_RADIUS` per radius) within ``radius_px`` of (0, 0), (0, 0) included.

    >>> disc_offsets(4.5, 4).tolist()
    [[-4, 0], [0, -4], [0, 0], [0, 4], [4, 0]]
    >>> len(disc_offsets(0.5, 1))
    1
    """
    stride = max(int(stride), 1)
    step = stride * max(1, int(np.ceil(radius_px / (MAX_STEPS_PER_RADIUS * stride))))
    reach = int(radius_px // step) * step
    axis = np.arange(-reach, reach + 1, step)
    dy, dx = np.meshgrid(axis, axis, indexing="ij")
    inside = dy**2 + dx**2 <= radius_px**2
    return np.stack([dy[inside], dx[inside]], axis=1).astype(np.int64)


def smooth_probabilities(depth: np.ndarray, pixels: np.ndarray, probs: np.ndarray, fx: float,
                         radius_m: float, depth_tolerance_m: float, stride: int = 1) -> np.ndarray:
    """Each pixel's part probabilities averaged with its classified neighbours' on the same surface.

    Parameters
    ----------
    depth : (h, w) float32, metres, 0 = no measurement
        The classified image.
    pixels : (n, 2) int64, (row, col)
        The classified pixels (each once).
    probs : (n, 24) float32
        Their part probabilities.
    fx : float, pixels
        Focal length of the image (the disc's radius in pixels is ``radius_m * fx / median depth``).
    radius_m : float, metres
        Radius of the neighbourhood on the body; 0 returns ``probs`` unchanged.
    depth_tolerance_m : float, metres
        Neighbours whose depth differs from the pixel's by more than this are left out.
    stride : int
        The pixels lie on a grid of this step (offsets are multiples of it).

    Returns
    -------
    (n, 24) float32 : rows sum to 1 (the unweighted mean of the pixel's and its neighbours' rows).
    """
    check_shape("depth", depth, (None, None))
    check_shape("pixels", pixels, (None, 2))
    check_shape("probs", probs, (len(pixels), None))
    probs = np.asarray(probs, dtype=np.float32)
    if radius_m <= 0 or len(pixels) < 2:
        return probs
    rows, cols = pixels[:, 0].astype(np.int64), pixels[:, 1].astype(np.int64)
    z = depth[rows, cols].astype(np.float32)
    median_z = float(np.median(z[z > 0])) if np.any(z > 0) else 0.0
    if median_z <= 0:
        return probs
    stride = max(int(stride), 1)
    if np.any(rows % stride) or np.any(cols % stride):
        stride = 1  # not on the grid after all: every pixel its own cell
    offsets = disc_offsets(radius_m * fx / median_z, stride) // stride
    reach = int(np.abs(offsets).max())
    # the pixels' cells in a grid cropped to their bounding box and padded by the disc's reach
    cells = np.stack([rows // stride, cols // stride], axis=1)
    cells -= cells.min(axis=0)
    h, w = (cells.max(axis=0) + 1 + 2 * reach).tolist()
    cell_index = np.full((h, w), -1, np.int32)
    cell_index[cells[:, 0] + reach, cells[:, 1] + reach] = np.arange(len(pixels), dtype=np.int32)
    from forest._smoothing_kernel import neighbour_sums

    return neighbour_sums(cell_index, cells, z, np.ascontiguousarray(probs), offsets, reach,
                          np.float32(depth_tolerance_m))


def smoothed_labels(depth: np.ndarray, pixels: np.ndarray, probs: np.ndarray, fx: float, radius_m: float,
                    depth_tolerance_m: float, stride: int = 1) -> np.ndarray:
    """(n,) uint8, part ids 1..24: the most probable part of each pixel's :func:`smooth_probabilities`
    (arguments as there)."""
    averaged = smooth_probabilities(depth, pixels, probs, fx, radius_m, depth_tolerance_m, stride)
    return (np.argmax(averaged, axis=1) + 1).astype(np.uint8)
