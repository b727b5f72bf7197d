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


def strongest_modes(positions: np.ndarray, weight: np.ndarray, group: np.ndarray, n_groups: int,
                    bandwidth: float) -> tuple[np.ndarray, np.ndarray]:
    """The strongest mode of each group's weighted 3D votes by Gaussian mean shift, all groups at once.

    The votes are pooled into :data:`FINE_CELL` cells; each group's seeds are
    its heaviest :data:`SEED_CELL` cells, shifted over the group's cells until
    none moves :data:`CONVERGED` in a step; the strongest wins. Compiled
    (:mod:`runtime._votes_kernel`).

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
    group = np.asarray(group, dtype=np.int64)
    if len(group) and (group.min() < 0 or group.max() >= n_groups):
        raise ValueError(f"group: expected values in [0, {n_groups}), got {group.min()}..{group.max()}")
    from runtime import _votes_kernel as kernel

    live = np.asarray(weight) > 0
    positions = np.ascontiguousarray(np.asarray(positions, dtype=np.float64)[live])
    weight, group = np.ascontiguousarray(np.asarray(weight, dtype=np.float64)[live]), group[live]
    total = np.bincount(group, weights=weight, minlength=n_groups)
    pooled = []
    for cell in (FINE_CELL, SEED_CELL):  # the votes into fine cells, those into seed cells
        keys = kernel.cell_keys(positions, group, cell)
        positions, weight, group = kernel.pool_sorted(positions, weight, keys, np.argsort(keys))
        pooled += [positions, weight, group]
    return kernel.shift_modes(total, *pooled, float(bandwidth), SEEDS, ITERATIONS, CONVERGED)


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
