"""The 15 skeleton joints of ``skeletons/1``: the one table every stage uses."""

from __future__ import annotations

import numpy as np

from depthskel.errors import check_shape

JOINT_NAMES: tuple[str, ...] = (
    "head",
    "neck",
    "torso",
    "shoulder_left",
    "shoulder_right",
    "elbow_left",
    "elbow_right",
    "wrist_left",
    "wrist_right",
    "hip_left",
    "hip_right",
    "knee_left",
    "knee_right",
    "ankle_left",
    "ankle_right",
)
"""Joint names in the spec's order (index 0..14)."""

N_JOINTS = len(JOINT_NAMES)

JOINT_IDS: dict[str, int] = {name: i for i, name in enumerate(JOINT_NAMES)}
"""Index of each joint name."""

JOINT_PARENT: tuple[int, ...] = (1, 2, -1, 1, 1, 3, 4, 5, 6, 2, 2, 9, 10, 11, 12)
"""Parent of each joint in the tree rooted at the torso (-1 for the root).

Used for drawing and for the limb-length checks of joint extraction.
"""

BONES: tuple[tuple[int, int], ...] = tuple(
    (parent, child) for child, parent in enumerate(JOINT_PARENT) if parent >= 0
)
"""(parent, child) index pairs, one per bone, for drawing skeletons."""


def _mirror_index(name: str) -> int:
    if name.endswith("_left"):
        return JOINT_IDS[name[: -len("_left")] + "_right"]
    if name.endswith("_right"):
        return JOINT_IDS[name[: -len("_right")] + "_left"]
    return JOINT_IDS[name]


MIRROR: np.ndarray = np.array([_mirror_index(n) for n in JOINT_NAMES], dtype=np.int64)
"""(15,) int64: index of the same joint on the other side of the body."""

TABLE1_GROUPS: dict[str, tuple[int, ...]] = {
    "head": (JOINT_IDS["head"],),
    "neck": (JOINT_IDS["neck"],),
    "shoulder": (JOINT_IDS["shoulder_left"], JOINT_IDS["shoulder_right"]),
    "elbow": (JOINT_IDS["elbow_left"], JOINT_IDS["elbow_right"]),
    "wrist": (JOINT_IDS["wrist_left"], JOINT_IDS["wrist_right"]),
    "hip": (JOINT_IDS["hip_left"], JOINT_IDS["hip_right"]),
    "knee": (JOINT_IDS["knee_left"], JOINT_IDS["knee_right"]),
    "ankle": (JOINT_IDS["ankle_left"], JOINT_IDS["ankle_right"]),
    "torso": (JOINT_IDS["torso"],),
}
"""Columns of the paper's Table 1 and the joints each one averages."""


MIN_LINE_M = 0.02
"""metres: a shoulder (or hip) line shorter than this on the floor plane gives no front."""


def facing_direction(joints: np.ndarray) -> np.ndarray:
    """Horizontal unit vector the body's front faces, from its shoulder line.

    The person's own left is to the left of their front, so with z up the front
    is ``(left - right) x z`` (for a body facing +x, left is +y). The hip line is
    used when a shoulder is missing or the shoulder line is vertical.

    Parameters
    ----------
    joints : (15, 3) float64, metres, world frame (z up)

    Returns
    -------
    (2,) float64, unit vector on the floor plane; NaN if neither line is usable

    Examples
    --------
    >>> j = np.full((N_JOINTS, 3), np.nan)
    >>> j[JOINT_IDS["shoulder_left"]], j[JOINT_IDS["shoulder_right"]] = [0.0, 0.2, 1.4], [0.0, -0.2, 1.4]
    >>> facing_direction(j).tolist()
    [1.0, -0.0]
    """
    check_shape("joints", joints, (N_JOINTS, 3))
    for left, right in (("shoulder_left", "shoulder_right"), ("hip_left", "hip_right")):
        line = joints[JOINT_IDS[left], :2] - joints[JOINT_IDS[right], :2]
        norm = np.linalg.norm(line)
        if np.all(np.isfinite(line)) and norm > MIN_LINE_M:
            # (lx, ly, 0) x (0, 0, 1) = (ly, -lx, 0)
            return np.array([line[1], -line[0]]) / norm
    return np.full(2, np.nan)

