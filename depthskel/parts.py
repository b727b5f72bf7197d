"""The 24 body parts of the label images: the one table every stage uses.

Ids and names follow ``shared/spec/CONVENTIONS.md``. A label image is uint8:
0 is "not a person", 255 is "ignore", 1..24 are parts on the person's own
left and right.
"""

from __future__ import annotations

import numpy as np

BACKGROUND = 0
"""Label of pixels that are not a person (background, floor, no measurement)."""

IGNORE = 255
"""Label of pixels whose part is unknown; skipped by training and scoring."""

N_PARTS = 24
"""Number of body parts, ids 1..24."""

PART_NAMES: tuple[str, ...] = (
    "background",
    "head",
    "neck",
    "shoulder_left",
    "shoulder_right",
    "chest_left",
    "chest_right",
    "hip_left",
    "hip_right",
    "upperarm_left",
    "elbow_left",
    "forearm_left",
    "hand_left",
    "upperarm_right",
    "elbow_right",
    "forearm_right",
    "hand_right",
    "thigh_left",
    "knee_left",
    "shin_left",
    "foot_left",
    "thigh_right",
    "knee_right",
    "shin_right",
    "foot_right",
)
"""Name of each label id; index 0 is the background."""

PART_IDS: dict[str, int] = {name: i for i, name in enumerate(PART_NAMES)}
"""Label id of each part name (``PART_IDS["head"] == 1``)."""


def _mirror_name(name: str) -> str:
    if name.endswith("_left"):
        return name[: -len("_left")] + "_right"
    if name.endswith("_right"):
        return name[: -len("_right")] + "_left"
    return name


MIRROR: np.ndarray = np.arange(256, dtype=np.uint8)
"""Lookup table, (256,) uint8: the label of the same part on the other side.

``MIRROR[labels]`` swaps left and right in a label image; background, ignore
and the midline parts (head, neck) map to themselves.
"""
for _i, _name in enumerate(PART_NAMES):
    MIRROR[_i] = PART_IDS[_mirror_name(_name)]

PALETTE: np.ndarray = np.array(
    [
        (0, 0, 0),  # 0 background
        (230, 25, 75),  # 1 head
        (245, 130, 48),  # 2 neck
        (255, 225, 25),  # 3 shoulder_left
        (210, 245, 60),  # 4 shoulder_right
        (60, 180, 75),  # 5 chest_left
        (70, 240, 240),  # 6 chest_right
        (0, 130, 200),  # 7 hip_left
        (145, 30, 180),  # 8 hip_right
        (240, 50, 230),  # 9 upperarm_left
        (250, 190, 212),  # 10 elbow_left
        (0, 128, 128),  # 11 forearm_left
        (220, 190, 255),  # 12 hand_left
        (170, 110, 40),  # 13 upperarm_right
        (255, 250, 200),  # 14 elbow_right
        (128, 0, 0),  # 15 forearm_right
        (170, 255, 195),  # 16 hand_right
        (128, 128, 0),  # 17 thigh_left
        (255, 215, 180),  # 18 knee_left
        (0, 0, 128),  # 19 shin_left
        (128, 128, 128),  # 20 foot_left
        (255, 128, 128),  # 21 thigh_right
        (128, 255, 128),  # 22 knee_right
        (128, 128, 255),  # 23 shin_right
        (255, 255, 255),  # 24 foot_right
    ],
    dtype=np.uint8,
)
"""Fixed display colour of each label id, (25, 3) uint8 RGB.

Chosen for contrast between neighbouring parts; label 255 (ignore) is drawn
in mid grey by :func:`colorize`.
"""

IGNORE_COLOUR = np.array((96, 96, 96), dtype=np.uint8)


def colorize(labels: np.ndarray) -> np.ndarray:
    """Paint a label image with :data:`PALETTE`.

    Parameters
    ----------
    labels : (h, w) uint8
        Label ids 0..24, or 255 for ignore.

    Returns
    -------
    rgb : (h, w, 3) uint8
    """
    labels = np.asarray(labels)
    if labels.ndim != 2:
        raise ValueError(f"labels: expected shape (h, w), got {labels.shape}")
    table = np.zeros((256, 3), dtype=np.uint8)
    table[: len(PALETTE)] = PALETTE
    table[IGNORE] = IGNORE_COLOUR
    return table[labels.astype(np.uint8)]
