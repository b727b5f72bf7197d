"""Optimal one-to-one matching with a gate, shared by fusion, tracking and scoring.

:func:`scipy.optimize.linear_sum_assignment` minimises the summed cost of a
complete assignment; rejecting its pairs beyond the gate afterwards is not the
same as matching within the gate. With one far-off detection in the problem it
may pair two near ones with far partners (their sum being smaller than the
one far pair) and lose both: on the freshly rendered close_pair recording a
static object seen by one camera made the cameras' detections of both people
stay unfused in at least 5 of its 60 frames. Pairs beyond the gate are therefore
given a cost above any sum of allowed ones before the assignment is solved.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from depthskel.errors import check_shape


def gated_assignment(cost: np.ndarray, gate: float) -> list[tuple[int, int]]:
    """The most pairs within ``gate``, and of those the cheapest, as (row, column) index pairs.

    Parameters
    ----------
    cost : (n, m) float, e.g. metres; NaN never matches
    gate : float, same unit: pairs costing more never match

    Returns
    -------
    list of (int, int), rows ascending
    """
    check_shape("cost", cost, (None, None))
    cost = np.asarray(cost, dtype=np.float64)
    if cost.size == 0:
        return []
    allowed = np.isfinite(cost) & (cost <= gate)
    big = max(float(gate), 0.0) * (cost.shape[0] + cost.shape[1] + 1) + 1.0
    rows, cols = linear_sum_assignment(np.where(allowed, cost, big))
    return [(int(r), int(c)) for r, c in zip(rows, cols, strict=True) if allowed[r, c]]
