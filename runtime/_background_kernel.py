"""The numba kernel of :func:`runtime.background.update_state` (imported on first use: numba is imported with it).

The rules of :mod:`runtime.background` pixel by pixel, in one pass over the
grid instead of some forty whole-array numpy steps (each cheap, but on the
160 x 214 grid their overhead was most of detection's background update).
The tolerances come in as arrays from ``runtime.background.depth_tolerance``
(the sensor's noise model lives there, and in ``depthskel.camera``, only);
depths and running means are float32, as numpy had them.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True, nogil=True)
def update_pixels(depth, tolerance, person, blocked, state_depth, known, evidence, far_streak, candidate,  # noqa: C901
                  candidate_evidence, person_penalty, far_confirm_frames, learn_frames, absorb_frames, mean_window,
                  first):
    """:func:`runtime.background.update_state` in place; ``tolerance`` is the depth's, ``blocked`` the pixels not
    read this frame (a tracked person not detected here)."""
    h, w = depth.shape
    zero32 = np.float32(0.0)
    for r in range(h):
        for c in range(w):
            z = depth[r, c]
            on_person = person[r, c]
            valid = np.isfinite(z) and z > 0
            if blocked[r, c]:
                valid = False
            free = valid and not on_person
            d = np.float32(z) if valid else zero32
            tol = tolerance[r, c]
            background = state_depth[r, c]
            unset = free and np.isnan(background)
            seen = free and not np.isnan(background)
            far = seen and d > background + tol
            near = seen and d < background - tol
            same = seen and not far and not near
            if on_person:
                evidence[r, c] = max(evidence[r, c] - person_penalty, 0)
                candidate_evidence[r, c] = max(candidate_evidence[r, c] - person_penalty, 0)
            if on_person or not valid:
                far_streak[r, c] = 0
            if unset:
                state_depth[r, c] = d
                evidence[r, c] = 1
            if same:
                weight = np.float32(1.0) / np.float32(min(evidence[r, c] + 1, mean_window))
                state_depth[r, c] = state_depth[r, c] + (d - state_depth[r, c]) * weight
                evidence[r, c] += 1
                far_streak[r, c] = 0
            if same or far:
                candidate_evidence[r, c] = 0
            if far:
                far_streak[r, c] += 1
                if far_streak[r, c] >= far_confirm_frames:  # what was in front has gone
                    state_depth[r, c] = d
                    evidence[r, c] = max(evidence[r, c], 1) if known[r, c] else 1
                    far_streak[r, c] = 0
            if near:
                far_streak[r, c] = 0
                cand = candidate[r, c]
                if abs(d - cand) <= tol:  # NaN: not the same candidate
                    weight = np.float32(1.0) / np.float32(min(candidate_evidence[r, c] + 1, mean_window))
                    candidate[r, c] = cand + (d - cand) * weight
                    candidate_evidence[r, c] += 1
                else:
                    candidate[r, c] = d
                    candidate_evidence[r, c] = 1
                if candidate_evidence[r, c] >= absorb_frames:  # a static surface in front: background now
                    state_depth[r, c] = candidate[r, c]
                    evidence[r, c] = max(evidence[r, c], learn_frames)
                    candidate[r, c] = np.nan
                    candidate_evidence[r, c] = 0
            if evidence[r, c] >= learn_frames or (first and free):
                known[r, c] = True


@nb.njit(cache=True, nogil=True)
def foreground_pixels(depth, tolerance, state_depth, background_tolerance, known, min_neighbours):  # noqa: C901
    """:func:`runtime.background.foreground_mask`: (h, w) bool; ``tolerance`` is the depth's,
    ``background_tolerance`` the learned background's."""
    h, w = depth.shape
    inf = np.float32(np.inf)
    first = np.zeros((h, w), np.bool_)
    for r in range(h):
        for c in range(w):
            z = depth[r, c]
            if not (np.isfinite(z) and z > 0):
                continue
            nearest, farthest = inf, -inf  # of the known backgrounds of the 3x3 window
            for rr in range(max(r - 1, 0), min(r + 2, h)):
                for cc in range(max(c - 1, 0), min(c + 2, w)):
                    if known[rr, cc]:
                        b = state_depth[rr, cc]
                        nearest = min(nearest, b)
                        farthest = max(farthest, b)
            compare = nearest
            if known[r, c]:
                own = state_depth[r, c]
                # the window's nearest only at depth edges: on a smooth slanted surface (the floor) the next
                # row is nearer, and taking it would drop the feet's lowest points into the floor
                if farthest - nearest <= background_tolerance[r, c]:
                    compare = own
            first[r, c] = z < compare - tolerance[r, c]
    if min_neighbours <= 0:
        return first
    out = np.zeros((h, w), np.bool_)
    for r in range(h):
        for c in range(w):
            if first[r, c]:
                count = 0  # the pixel itself included
                for rr in range(max(r - 1, 0), min(r + 2, h)):
                    for cc in range(max(c - 1, 0), min(c + 2, w)):
                        count += first[rr, cc]
                out[r, c] = count > min_neighbours
    return out


@nb.njit(cache=True, nogil=True)
def cylinder_hits(image, r0, r1, c0, c1, rays, origin, x, y, radius_sq, z_low, z_high, out):
    """:func:`runtime.background.tracked_masks` for one person's block: ``out`` |= the pixels of rows r0..r1,
    columns c0..c1 of ``image`` whose point lies in the upright cylinder at (x, y). Points in float32 as numpy had
    them (``origin``, ``rays``, ``image`` and the heights float32), distances to the axis in float64."""
    for r in range(r0, r1):
        for c in range(c0, c1):
            z = image[r, c]
            if not (np.isfinite(z) and z > 0):
                continue
            px = origin[0] + rays[r, c, 0] * z
            py = origin[1] + rays[r, c, 1] * z
            pz = origin[2] + rays[r, c, 2] * z
            dx, dy = np.float64(px) - x, np.float64(py) - y
            if dx * dx + dy * dy < radius_sq and pz > z_low and pz < z_high:
                out[r, c] = True
