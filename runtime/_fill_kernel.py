"""The numba kernel of :func:`runtime.virtual.fill_holes` (imported on first use: numba is imported with it).

Each empty pixel takes the depth of the nearest filled pixel within the
radius, found by trying the offsets of the radius's disc nearest first
(equal distances: the smaller row offset, then the smaller column offset,
first). A pixel whose square around the disc holds no filled pixel at all,
counted from a summed-area table, is passed over without a search: in a
virtual view most empty pixels lie outside the silhouette, and the disc's
offsets per pixel made a plain search slower than scipy's distance
transform. Against the distance transform the depths differ only where
two filled pixels are equally near (the transform breaks such ties its own
way).
"""

from __future__ import annotations

import functools

import numba as nb
import numpy as np


@functools.lru_cache(maxsize=8)
def disc_offsets(radius: float) -> np.ndarray:
    """(k, 2) int64 (row, col) offsets with row^2 + col^2 <= radius^2, nearest first, ties by row then col
    (read-only: one array per radius, made once)."""
    r = int(np.floor(radius))
    dr, dc = (a.ravel() for a in np.mgrid[-r:r + 1, -r:r + 1])
    inside = dr * dr + dc * dc <= radius * radius
    dr, dc = dr[inside], dc[inside]
    order = np.lexsort((dc, dr, dr * dr + dc * dc))
    out = np.ascontiguousarray(np.stack([dr[order], dc[order]], axis=1).astype(np.int64))
    out.flags.writeable = False
    return out


@nb.njit(cache=True, nogil=True)
def fill_nearest(depth, offsets, reach):
    """``depth`` (h, w) float32 with each empty (<= 0) pixel given its nearest filled pixel's depth over
    ``offsets`` (:func:`disc_offsets`), ``reach`` the largest absolute offset; a new array."""
    h, w = depth.shape
    # summed-area table of the filled pixels: (h + 1, w + 1)
    area = np.zeros((h + 1, w + 1), np.int32)
    for r in range(h):
        run = 0
        for c in range(w):
            if not depth[r, c] <= 0:  # filled, as fill_holes reads it (NaN too)
                run += 1
            area[r + 1, c + 1] = area[r, c + 1] + run
    out = depth.copy()
    for r in range(h):
        r0, r1 = max(r - reach, 0), min(r + reach + 1, h)
        for c in range(w):
            if not depth[r, c] <= 0:
                continue
            c0, c1 = max(c - reach, 0), min(c + reach + 1, w)
            if area[r1, c1] - area[r0, c1] - area[r1, c0] + area[r0, c0] == 0:
                continue
            for k in range(len(offsets)):
                rr, cc = r + offsets[k, 0], c + offsets[k, 1]
                if 0 <= rr < h and 0 <= cc < w and not depth[rr, cc] <= 0:
                    out[r, c] = depth[rr, cc]
                    break
    return out
