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

from depthskel.camera import transform_points
from depthskel.errors import check_shape
from depthskel.joints import N_JOINTS

SEED_CELL = 0.10
"""metres: grid cell of the vote histogram whose heaviest cells seed the mean shift."""

FINE_CELL = 0.03
"""metres: votes are first pooled into cells this size (weighted centroid and summed weight), and the mean
shift runs on the cells: a third of the 6 cm kernel, the modes move by 0.1 mm (median; 3 mm at most) on the
furnished bench recording against shifting every vote, at a quarter of the cost (benchmarks/bench_votes.py)."""

SEEDS = 6
"""Mean-shift seeds per joint: the heaviest cells (several modes: a left/right confusion, two candidate
knees); the strongest converged mode wins."""

ITERATIONS = 6
"""Most mean-shift steps (converged to well under a millimetre with the 6 cm kernel)."""

CONVERGED = 1e-3
"""metres: the mean shift stops once no seed moves farther than this in a step."""


def joint_votes(points: np.ndarray, offsets: np.ndarray, weights: np.ndarray, joints: np.ndarray,
                world_from_view: np.ndarray,
                wanted: list[int] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every pixel's votes, in the view's camera frame, sorted by joint.

    The mean shift runs in the view's frame (distances are the world's: the
    pose is rigid, or a reflection), so only the pixels' points are
    transformed, not every vote, and only the modes go back to the world.

    Parameters
    ----------
    points : (n, 3) float, metres, world frame: the classified pixels' surface points
    offsets : (n, T, K, 3) float32, metres, camera frame of the view
    weights : (n, T, K) float32
    joints : (n, T, K) int32, joint index, -1 for no vote
    world_from_view : (4, 4) float64, pose of the view's camera (a reflection for a mirrored view)
    wanted : list of int, optional
        Joint indices whose votes are kept (default all).

    Returns
    -------
    positions : (m, 3) float64, metres, view frame; weight : (m,) float64; joint : (m,) int16, non-decreasing
    """
    check_shape("points", points, (None, 3))
    n = len(points)
    check_shape("offsets", offsets, (n, None, None, 3))
    check_shape("weights", weights, offsets.shape[:3])
    check_shape("joints", joints, offsets.shape[:3])
    per_pixel = int(np.prod(offsets.shape[1:3]))
    joint, weight = joints.reshape(-1), weights.reshape(-1)
    use = np.zeros(N_JOINTS + 1, bool)  # entry 0 is "no vote" (-1)
    use[1 + (np.arange(N_JOINTS) if wanted is None else np.asarray(wanted, dtype=np.int64))] = True
    live = np.flatnonzero(use[joint + 1] & (weight > 0))
    # int16 keys: numpy's stable sort is a radix sort for them
    keys = joint[live].astype(np.int16)
    order = np.argsort(keys, kind="stable")
    live = live[order]
    in_view = transform_points(np.linalg.inv(np.asarray(world_from_view, dtype=np.float64)), points)
    return in_view[live // per_pixel] + offsets.reshape(-1, 3)[live], weight[live].astype(np.float64), keys[order]


def _cell_keys(positions: np.ndarray, cell: float) -> np.ndarray:
    """One int64 key per cell (21 bits an axis: +-100 km at 10 cm), so cells are a 1-D unique, not a row unique."""
    cells = np.floor(positions / cell).astype(np.int64) + (1 << 20)
    return (cells[:, 0] << 42) | (cells[:, 1] << 21) | cells[:, 2]


def _pool(positions: np.ndarray, weight: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Weighted centroids (c, 3) and summed weights (c,) of the occupied cells of size ``cell``."""
    _, inverse = np.unique(_cell_keys(positions, cell), return_inverse=True)
    mass = np.bincount(inverse, weights=weight)
    centroids = np.stack([np.bincount(inverse, weights=weight * positions[:, a]) for a in range(3)], axis=1)
    return centroids / np.maximum(mass, 1e-300)[:, None], mass


def _kernel(seeds: np.ndarray, positions: np.ndarray, sq_norms: np.ndarray, weight: np.ndarray,
            inv2: float) -> np.ndarray:
    """(S, m) Gaussian kernel weights of every position for every seed (distances by one matrix product)."""
    d2 = (seeds**2).sum(axis=1)[:, None] + sq_norms[None, :] - 2.0 * (seeds @ positions.T)
    return weight[None, :] * np.exp(np.maximum(d2, 0.0) * inv2)


def strongest_mode(positions: np.ndarray, weight: np.ndarray, bandwidth: float) -> tuple[np.ndarray, float]:
    """The strongest mode of weighted 3D votes by Gaussian mean shift.

    The votes are pooled into :data:`FINE_CELL` cells first; the seeds are
    the heaviest :data:`SEED_CELL` cells.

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
    ([0.003, 0.003, 1.0], 0.75)
    """
    check_shape("positions", positions, (None, 3))
    total = float(weight.sum()) if len(weight) else 0.0
    if len(positions) == 0 or total <= 0:
        return np.full(3, np.nan), 0.0
    cells, mass = _pool(positions, weight, FINE_CELL)
    seed_cells, seed_mass = _pool(cells, mass, SEED_CELL)
    seeds = seed_cells[np.argsort(-seed_mass)[:SEEDS]]
    inv2 = -0.5 / bandwidth**2
    sq_norms = (cells**2).sum(axis=1)
    for _ in range(ITERATIONS):
        k = _kernel(seeds, cells, sq_norms, mass, inv2)
        moved = (k @ cells) / np.maximum(k.sum(axis=1), 1e-12)[:, None]
        step = float(np.abs(moved - seeds).max())
        seeds = moved
        if step < CONVERGED:
            break
    strength = _kernel(seeds, cells, sq_norms, mass, inv2).sum(axis=1)
    best = int(np.argmax(strength))
    return seeds[best], float(strength[best] / total)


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
    pos, w, j = joint_votes(points, offsets, weights, joints, world_from_view, wanted)
    out = np.full((N_JOINTS, 3), np.nan)
    conf = np.zeros(N_JOINTS)
    bounds = np.searchsorted(j, np.arange(N_JOINTS + 1))
    for k in range(N_JOINTS):
        a, b = bounds[k], bounds[k + 1]
        if b > a:
            out[k], conf[k] = strongest_mode(pos[a:b], w[a:b], bandwidth)
    found = np.isfinite(out).all(axis=1)
    out[found] = transform_points(np.asarray(world_from_view, dtype=np.float64), out[found])
    return out, conf
