"""Joints from the forest's offset votes (Girshick et al. ICCV 2011; Shotton et al. PAMI 2013).

Each classified pixel of the virtual view casts, per tree, up to K votes
(:mod:`forest.votes`): its surface point plus an offset learnt in the
camera frame of the training views, which is the virtual camera's frame
here, rotated into the world. Each joint is the strongest mode of its
weighted votes, found by weighted mean shift with a Gaussian kernel from a
few seeds (the centres of the heaviest cells of a coarse grid of the
votes). Hidden joints are voted for by the pixels that are seen: a knee
behind a skirt by the thigh and the shin, the far ankle by the near leg's
neighbours and the hips.
"""

from __future__ import annotations

import numpy as np

from depthskel.errors import check_shape
from depthskel.joints import N_JOINTS

SEED_CELL = 0.10
"""metres: grid cell of the vote histogram whose heaviest cells seed the mean shift."""

SEEDS = 6
"""Mean-shift seeds per joint: the heaviest cells (several modes: a left/right confusion, two candidate
knees); the strongest converged mode wins."""

ITERATIONS = 8
"""Mean-shift steps (converged to well under a millimetre with the 6 cm kernel)."""

MAX_VOTES = 4000
"""Votes per joint kept for the mean shift, the heaviest (bounds the cost: seeds x votes x steps)."""


def joint_votes(points: np.ndarray, offsets: np.ndarray, weights: np.ndarray, joints: np.ndarray,
                world_from_view: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every pixel's votes as world positions.

    Parameters
    ----------
    points : (n, 3) float, metres, world frame: the classified pixels' surface points
    offsets : (n, T, K, 3) float32, metres, camera frame of the view
    weights : (n, T, K) float32
    joints : (n, T, K) int32, joint index, -1 for no vote
    world_from_view : (4, 4) float64, pose of the view's camera

    Returns
    -------
    positions : (m, 3) float64, metres, world; weight : (m,) float64; joint : (m,) int64
    """
    check_shape("points", points, (None, 3))
    n = len(points)
    check_shape("offsets", offsets, (n, None, None, 3))
    check_shape("weights", weights, offsets.shape[:3])
    check_shape("joints", joints, offsets.shape[:3])
    rot = np.asarray(world_from_view, dtype=np.float64)[:3, :3]
    live = (joints >= 0) & (weights > 0)
    pixel = np.nonzero(live)[0]
    world = points[pixel] + offsets[live].astype(np.float64) @ rot.T
    return world, weights[live].astype(np.float64), joints[live].astype(np.int64)


def strongest_mode(positions: np.ndarray, weight: np.ndarray, bandwidth: float) -> tuple[np.ndarray, float]:
    """The strongest mode of weighted 3D votes by Gaussian mean shift.

    Parameters
    ----------
    positions : (m, 3) float, metres
    weight : (m,) float, >= 0
    bandwidth : float, metres (kernel standard deviation)

    Returns
    -------
    mode : (3,) float64, metres (NaN when there are no votes)
    share : float in [0, 1], kernel-weighted share of the votes' weight at the mode

    Examples
    --------
    >>> votes = np.array([[0.0, 0, 1], [0.01, 0, 1], [0.0, 0.01, 1], [1.0, 0, 1]])
    >>> mode, share = strongest_mode(votes, np.ones(4), 0.05)
    >>> np.round(mode, 3).tolist(), round(share, 2)
    ([0.003, 0.003, 1.0], 0.74)
    """
    check_shape("positions", positions, (None, 3))
    if len(positions) == 0 or weight.sum() <= 0:
        return np.full(3, np.nan), 0.0
    if len(positions) > MAX_VOTES:
        keep = np.argpartition(-weight, MAX_VOTES)[:MAX_VOTES]
        positions, weight = positions[keep], weight[keep]
    # one int64 key per 10 cm cell (21 bits an axis: +-100 km), so the cells are a 1-D unique, not a row unique
    cells = np.floor(positions / SEED_CELL).astype(np.int64) + (1 << 20)
    keys = (cells[:, 0] << 42) | (cells[:, 1] << 21) | cells[:, 2]
    _, inverse = np.unique(keys, return_inverse=True)
    mass = np.bincount(inverse, weights=weight)
    top = np.argsort(-mass)[:SEEDS]
    seeds = np.stack([np.bincount(inverse, weights=weight * positions[:, a])[top] / mass[top] for a in range(3)],
                     axis=1)
    inv2 = -0.5 / bandwidth**2
    for _ in range(ITERATIONS):
        d2 = ((seeds[:, None, :] - positions[None, :, :]) ** 2).sum(axis=2)  # (S, m)
        k = weight[None, :] * np.exp(d2 * inv2)
        seeds = (k @ positions) / np.maximum(k.sum(axis=1), 1e-12)[:, None]
    d2 = ((seeds[:, None, :] - positions[None, :, :]) ** 2).sum(axis=2)
    strength = (weight[None, :] * np.exp(d2 * inv2)).sum(axis=1)
    best = int(np.argmax(strength))
    return seeds[best], float(strength[best] / weight.sum())


def joints_from_votes(points: np.ndarray, offsets: np.ndarray, weights: np.ndarray, joints: np.ndarray,
                      world_from_view: np.ndarray, bandwidth: float,
                      wanted: list[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The 15 joints as the strongest modes of the pixels' votes.

    Parameters
    ----------
    points, offsets, weights, joints, world_from_view : as :func:`joint_votes`
    bandwidth : float, metres
    wanted : list of int, optional
        Joint indices to find (default all); the others stay NaN (the mean shift is the cost).

    Returns
    -------
    positions : (15, 3) float64, metres, world; NaN for a joint without votes
    confidence : (15,) float64 in [0, 1]: the mode's share of the joint's vote weight
    """
    if wanted is not None:
        keep = np.isin(joints, np.asarray(wanted))
        joints = np.where(keep, joints, -1)
    pos, w, j = joint_votes(points, offsets, weights, joints, world_from_view)
    out = np.full((N_JOINTS, 3), np.nan)
    conf = np.zeros(N_JOINTS)
    order = np.argsort(j, kind="stable")
    pos, w, j = pos[order], w[order], j[order]
    bounds = np.searchsorted(j, np.arange(N_JOINTS + 1))
    for k in range(N_JOINTS):
        a, b = bounds[k], bounds[k + 1]
        if b > a:
            out[k], conf[k] = strongest_mode(pos[a:b], w[a:b], bandwidth)
    return out, conf
