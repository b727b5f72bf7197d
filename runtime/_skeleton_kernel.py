"""The numba kernels of :func:`runtime.skeleton.fit_lengths` and :func:`runtime.skeleton.fuse_joint_estimates`
(imported on first use: numba is imported with them).

Each does the same arithmetic, in the same order, as the Python loop it replaced. The length projection, bone
after bone in :data:`runtime.skeleton.BONES` order, round after round: 10 rounds of 14 bones took 1.5 ms in numpy
calls on 3-vectors, and with every view fitted on its own (``fuse.fit_views``) that was 9-10 ms of a two-camera
frame. The combination of views, joint by joint: 1.4 ms for four views in a loop over the joints, and the views
are combined twice (``fuse.view_agreement_m``).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np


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


@nb.njit(cache=True, nogil=True)
def weighted_median_column(v, w, tie_rtol):
    """Weighted median of the values ``v`` (n >= 1,) with weights ``w`` (n,) > 0, the one implementation
    (:func:`runtime.skeleton.weighted_median` calls it column by column): the value at which the cumulative weight
    of the sorted values first reaches half the total, the midpoint with the next one where it reaches exactly half
    (within ``tie_rtol``)."""
    order = np.argsort(v, kind="mergesort")  # stable: equal values keep their order
    half = 0.0
    for i in range(w.shape[0]):
        half += w[i]
    half *= 0.5
    target = half - tie_rtol * half
    cum = np.empty(v.shape[0])
    total = 0.0
    for i in range(v.shape[0]):
        total += w[order[i]]
        cum[i] = total
    k = v.shape[0] - 1
    for i in range(v.shape[0]):
        if cum[i] >= target:
            k = i
            break
    if abs(cum[k] - half) <= tie_rtol * half and k + 1 < v.shape[0]:
        return 0.5 * (v[order[k]] + v[order[k + 1]])
    return v[order[k]]


@nb.njit(cache=True, nogil=True)
def fuse_estimates(joints, confidence, standing, outlier_m, min_confidence, tie_rtol, disputed):
    """:func:`runtime.skeleton.fuse_joint_estimates` of ``joints`` (k, 15, 3) float64, ``confidence`` (k, 15) and
    ``standing`` (k,): the fused joints (15, 3) and confidences (15,)."""
    k, n_joints = confidence.shape
    fused = np.full((n_joints, 3), np.nan)
    fused_conf = np.zeros(n_joints)
    idx = np.empty(k, np.int64)
    for j in range(n_joints):
        m = 0
        for r in range(k):
            c = confidence[r, j]
            if (math.isfinite(joints[r, j, 0]) and math.isfinite(joints[r, j, 1]) and math.isfinite(joints[r, j, 2])
                    and math.isfinite(c) and c > min_confidence):
                idx[m] = r
                m += 1
        if m == 0:
            continue
        p = np.empty((m, 3))
        c = np.empty(m)
        w = np.empty(m)
        for i in range(m):
            p[i] = joints[idx[i], j]
            c[i] = confidence[idx[i], j]
            w[i] = c[i] * standing[idx[i]]
        centre = np.empty(3)
        for d in range(3):
            centre[d] = weighted_median_column(p[:, d].copy(), w, tie_rtol)
        sw = 0.0
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        best_c = -np.inf
        for i in range(m):
            e0, e1, e2 = p[i, 0] - centre[0], p[i, 1] - centre[1], p[i, 2] - centre[2]
            if math.sqrt(e0 * e0 + e1 * e1 + e2 * e2) <= outlier_m:
                sw += w[i]
                s0 += w[i] * p[i, 0]
                s1 += w[i] * p[i, 1]
                s2 += w[i] * p[i, 2]
                best_c = max(best_c, c[i])
        if best_c == -np.inf:  # every estimate dropped: the first most weighted one, less sure
            best = 0
            for i in range(1, m):
                if w[i] > w[best]:
                    best = i
            fused[j] = p[best]
            fused_conf[j] = c[best] * disputed
            continue
        fused[j, 0], fused[j, 1], fused[j, 2] = s0 / sw, s1 / sw, s2 / sw
        fused_conf[j] = min(max(best_c, 0.0), 1.0)
    return fused, fused_conf
