"""The numba kernel of :func:`forest.smoothing.smooth_probabilities` (imported on first use: numba with it)."""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True, nogil=True)
def neighbour_sums(cell_index, cells, depth, probs, offsets, reach, tolerance):
    """(n, k) float32: each pixel's ``probs`` summed with those of the pixels at ``offsets`` (cells) from it
    whose ``depth`` is within ``tolerance`` of its own, then divided by the sum (rows of 1).

    ``cell_index`` (H, W) int32 holds each pixel's row in ``probs`` at its cell plus ``reach`` (-1: none),
    ``cells`` (n, 2) int64 the pixels' cells; ``offsets`` (m, 2) int64 include (0, 0).
    """
    n, k = probs.shape
    out = np.zeros((n, k), np.float32)
    for i in range(n):
        r, c, z = cells[i, 0] + reach, cells[i, 1] + reach, depth[i]
        for o in range(offsets.shape[0]):
            j = cell_index[r + offsets[o, 0], c + offsets[o, 1]]
            if j >= 0 and abs(depth[j] - z) <= tolerance:
                for p in range(k):
                    out[i, p] += probs[j, p]
        total = 0.0
        for p in range(k):
            total += out[i, p]
        if total > 0:
            for p in range(k):
                out[i, p] /= total
    return out
