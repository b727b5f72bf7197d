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

FINE_CELL = 0.05
"""metres: votes are first pooled into cells this size (weighted centroid and summed weight), and the mean
shift runs on the cells. Against shifting on 3 cm cells, the joints of the furnished bench recording move by
0.4 mm (median; 0.2 % of them more than 5 cm) at three quarters of the cost; suite 68.4 mm either way."""

SEEDS = 4
"""Mean-shift seeds per joint: the heaviest cells (several modes: a left/right confusion, two candidate
knees); the strongest converged mode wins. Six moved 0.3 % of the bench recording's joints by more than
5 cm against four, at a tenth more cost, and gave the same suite error (68.4 mm)."""

ITERATIONS = 6
"""Most mean-shift steps (converged to well under a millimetre with the 6 cm kernel)."""

CONVERGED = 1e-3
"""metres: the mean shift stops once no seed moves farther than this in a step."""


def joint_votes(points: np.ndarray, offsets: np.ndarray, weights: np.ndarray, joints: np.ndarray,
                world_from_view: np.ndarray,
                wanted: list[int] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every pixel's votes, in the view's camera frame.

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
    positions : (m, 3) float64, metres, view frame; weight : (m,) float64; joint : (m,) int32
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
    in_view = transform_points(np.linalg.inv(np.asarray(world_from_view, dtype=np.float64)), points)
    return in_view[live // per_pixel] + offsets.reshape(-1, 3)[live], weight[live].astype(np.float64), joint[live]


_AXIS_BITS = 16
"""Bits of a cell key per axis (+-1.6 km at :data:`FINE_CELL`; the view frame is metres around the person); the
group (joint) takes the bits above the three axes."""


def _cell_keys(positions: np.ndarray, group: np.ndarray, cell: float) -> np.ndarray:
    """One int64 key per (group, cell), groups first: one 1-D unique pools every joint's votes at once and
    leaves the cells sorted by joint."""
    half = 1 << (_AXIS_BITS - 1)
    # truncation is the floor once shifted to positive (what stays negative is clipped to 0 either way)
    cells = np.clip((positions * (1.0 / cell) + half).astype(np.int64), 0, 2 * half - 1)
    return ((group.astype(np.int64) << (3 * _AXIS_BITS)) | (cells[:, 0] << (2 * _AXIS_BITS))
            | (cells[:, 1] << _AXIS_BITS) | cells[:, 2])


def _pool(positions: np.ndarray, weight: np.ndarray, group: np.ndarray,
          cell: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted centroids (c, 3), summed weights (c,) and groups (c,) of the occupied (group, cell) pairs,
    sorted by group."""
    keys, inverse = np.unique(_cell_keys(positions, group, cell), return_inverse=True)
    mass = np.bincount(inverse, weights=weight)
    centroids = np.stack([np.bincount(inverse, weights=weight * positions[:, a]) for a in range(3)], axis=1)
    return centroids / np.maximum(mass, 1e-300)[:, None], mass, keys >> (3 * _AXIS_BITS)


def _padded(group: np.ndarray, n_groups: int) -> tuple[np.ndarray, int]:
    """Column of each group-sorted item in a (n_groups, longest) padded array (its row is its group), and the
    longest."""
    counts = np.bincount(group, minlength=n_groups)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    return np.arange(len(group)) - starts[group], int(counts.max()) if len(counts) else 0


def _kernel(seeds: np.ndarray, cells_t: np.ndarray, sq_norms: np.ndarray, mass: np.ndarray,
            inv2: float) -> np.ndarray:
    """(g, S, M) Gaussian kernel weights of every cell of a group for each of its seeds (distances by one
    batched matrix product)."""
    k = seeds @ cells_t  # in place from here: no (g, S, M) temporaries (with the argsort below, 1.79 -> 1.75 ms a view)
    k *= -2.0
    k += (seeds**2).sum(axis=2)[:, :, None]
    k += sq_norms[:, None, :]
    np.maximum(k, 0.0, out=k)
    k *= inv2
    np.exp(k, out=k)
    k *= mass[:, None, :]
    return k


def strongest_modes(positions: np.ndarray, weight: np.ndarray, group: np.ndarray, n_groups: int,
                    bandwidth: float) -> tuple[np.ndarray, np.ndarray]:
    """The strongest mode of each group's weighted 3D votes by Gaussian mean shift, all groups at once.

    The votes are pooled into :data:`FINE_CELL` cells; each group's seeds are
    its heaviest :data:`SEED_CELL` cells; the groups shift together (padded
    arrays, one batched product a step) and each stops once its seeds have
    converged.

    Parameters
    ----------
    positions : (m, 3) float, metres
    weight : (m,) float, >= 0
    group : (m,) int, in [0, n_groups): the joint each vote is for
    n_groups : int
    bandwidth : float, metres (kernel standard deviation)

    Returns
    -------
    modes : (n_groups, 3) float64, metres (NaN for a group without votes)
    share : (n_groups,) float64 in [0, 1], kernel-weighted share of the group's weight at its mode
    """
    check_shape("positions", positions, (None, 3))
    check_shape("weight", weight, (len(positions),))
    check_shape("group", group, (len(positions),))
    modes, share = np.full((n_groups, 3), np.nan), np.zeros(n_groups)
    live = weight > 0
    if not live.any():
        return modes, share
    if not live.all():
        positions, weight, group = positions[live], weight[live], np.asarray(group)[live]
    total = np.bincount(group, weights=weight, minlength=n_groups)
    cells, mass, cell_group = _pool(positions, weight, group, FINE_CELL)
    seed_cells, seed_mass, seed_group = _pool(cells, mass, cell_group, SEED_CELL)
    # the groups that have votes, renumbered 0..g-1 for the padded arrays
    present = np.flatnonzero(total > 0)
    dense = np.full(n_groups, -1, np.int64)
    dense[present] = np.arange(len(present))
    row = dense[cell_group]
    col, longest = _padded(row, len(present))
    padded_cells = np.zeros((len(present), longest, 3), np.float32)
    padded_mass = np.zeros((len(present), longest), np.float32)
    padded_mass[row, col] = mass
    # each group's heaviest cells first: one stable argsort of the group plus a fraction that falls with the mass
    # (below 1; cheaper than a lexsort of the two)
    order = np.argsort(seed_group + (1.0 - seed_mass / (2.0 * seed_mass.max())), kind="stable")
    srow = dense[seed_group[order]]
    scol, _ = _padded(srow, len(present))
    keep = scol < SEEDS
    # float32 about each group's heaviest seed cell: a third of the cost, and no cancellation in the distances
    origin = seed_cells[order][scol == 0]
    padded_cells[row, col] = cells - origin[row]
    # seeds a group lacks stay at 0, its heaviest cell (a duplicate never wins over the original)
    seeds = np.zeros((len(present), SEEDS, 3), np.float32)
    seeds[srow[keep], scol[keep]] = seed_cells[order][keep] - origin[srow[keep]]
    inv2 = np.float32(-0.5 / bandwidth**2)
    sq_norms = (padded_cells**2).sum(axis=2)
    cells_t = padded_cells.transpose(0, 2, 1).copy()
    active = np.ones(len(present), bool)
    for _ in range(ITERATIONS):
        # every group is shifted (cheaper than gathering the unconverged ones), only those still moving move
        k = _kernel(seeds, cells_t, sq_norms, padded_mass, inv2)
        moved = (k @ padded_cells) / np.maximum(k.sum(axis=2), 1e-12)[:, :, None]
        step = np.abs(moved - seeds).max(axis=(1, 2))
        seeds[active] = moved[active]
        active &= step >= CONVERGED
        if not active.any():
            break
    strength = _kernel(seeds, cells_t, sq_norms, padded_mass, inv2).sum(axis=2)
    best = np.argmax(strength, axis=1)
    modes[present] = seeds[np.arange(len(present)), best] + origin
    share[present] = strength[np.arange(len(present)), best] / total[present]
    return modes, share


def strongest_mode(positions: np.ndarray, weight: np.ndarray, bandwidth: float) -> tuple[np.ndarray, float]:
    """The strongest mode of weighted 3D votes by Gaussian mean shift (:func:`strongest_modes` of one group).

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
    modes, share = strongest_modes(positions, np.asarray(weight, dtype=np.float64),
                                   np.zeros(len(positions), np.int64), 1, bandwidth)
    return modes[0], float(share[0])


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
    out, conf = strongest_modes(pos, w, j, N_JOINTS, bandwidth)
    found = np.isfinite(out).all(axis=1)
    out[found] = transform_points(np.asarray(world_from_view, dtype=np.float64), out[found])
    return out, conf
