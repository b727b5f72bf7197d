"""The numba kernel of :mod:`depthskel.png`: the PNG row filters undone (imported on first use)."""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True, nogil=True)
def unfilter(rows, bpp, out):  # noqa: C901 (one loop per filter type, on purpose)
    """Undo each scanline's filter (None, Sub, Up, Average, Paeth: PNG specification 9.2) into ``out``.

    Parameters
    ----------
    rows : (h, 1 + n) uint8, each row its filter type then its n filtered bytes
    bpp : int, bytes per complete pixel (the distance of the "left" byte)
    out : (h, n) uint8, the reconstructed bytes

    Returns
    -------
    int: -1, or the first row whose filter type is not 0-4 (the rows from it on are left unset)
    """
    h, n = out.shape
    zero = np.zeros(n, np.uint8)
    for r in range(h):
        kind = rows[r, 0]
        src = rows[r, 1:]
        dst = out[r]
        up = out[r - 1] if r > 0 else zero
        # one loop per filter type: a branch per byte made the loop several times slower
        if kind == 0:
            for i in range(n):
                dst[i] = src[i]
        elif kind == 1:
            for i in range(min(bpp, n)):
                dst[i] = src[i]
            for i in range(bpp, n):
                dst[i] = (src[i] + dst[i - bpp]) & 0xFF
        elif kind == 2:
            for i in range(n):
                dst[i] = (src[i] + up[i]) & 0xFF
        elif kind == 3:
            for i in range(min(bpp, n)):
                dst[i] = (src[i] + (up[i] >> 1)) & 0xFF
            for i in range(bpp, n):
                dst[i] = (np.int32(src[i]) + ((np.int32(dst[i - bpp]) + np.int32(up[i])) >> 1)) & 0xFF
        elif kind == 4:
            for i in range(min(bpp, n)):  # no left or up-left byte: the predictor is the up byte
                dst[i] = (src[i] + up[i]) & 0xFF
            for i in range(bpp, n):
                a, b, c = np.int32(dst[i - bpp]), np.int32(up[i]), np.int32(up[i - bpp])
                pa, pb, pc = abs(b - c), abs(a - c), abs(a + b - 2 * c)  # |p - a|, |p - b|, |p - c| for p = a + b - c
                if pa <= pb and pa <= pc:
                    pred = a
                elif pb <= pc:
                    pred = b
                else:
                    pred = c
                dst[i] = (np.int32(src[i]) + pred) & 0xFF
        else:
            return r
    return -1
