"""The 15 skeleton joints of ``skeletons/1``: the one table every stage uses."""

from __future__ import annotations

import numpy as np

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
