"""The numba kernel of :func:`runtime.skeleton.fit_lengths` (imported on first use: numba is imported with it).

The same length projection as the Python loop it replaced, bone after bone in :data:`runtime.skeleton.BONES`
order, round after round: 10 rounds of 14 bones took 1.5 ms in numpy calls on 3-vectors, and with every view
fitted on its own (``fuse.fit_views``) that was 9-10 ms of a two-camera frame.
"""

from __future__ import annotations

import math

import numba as nb


@nb.njit(cache=True, nogil=True)
def project_lengths(x, give, first, second, lengths, rounds):
    """Move the rows of ``x`` (n, 3) float64, in place, so that each bone (``first[k]``, ``second[k]``) has
    ``lengths[k]`` (NaN: left as it is), the joint of larger ``give`` taking more of each correction."""
    for _ in range(rounds):
        for k in range(first.shape[0]):
            length = lengths[k]
            if not math.isfinite(length):
                continue
            a, b = first[k], second[k]
            d0 = x[b, 0] - x[a, 0]
            d1 = x[b, 1] - x[a, 1]
            d2 = x[b, 2] - x[a, 2]
            cur = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            if not math.isfinite(cur) or cur < 1e-9:
                continue
            f = (cur - length) / cur
            wa, wb = give[a], give[b]
            sa, sb = wa / (wa + wb), wb / (wa + wb)
            x[a, 0] += f * d0 * sa
            x[a, 1] += f * d1 * sa
            x[a, 2] += f * d2 * sa
            x[b, 0] -= f * d0 * sb
            x[b, 1] -= f * d1 * sb
            x[b, 2] -= f * d2 * sb
    return x
