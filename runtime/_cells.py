"""The numba kernel of :func:`runtime.cloud.cell_components` (imported on first use: numba is imported with it).

Connected components of occupied 3-D cells, two cells joined when they are at
most ``reach`` apart along every axis, by union-find over the cells in key
order. The cells are sorted by a key whose z and y fields have ``reach`` of
free room on either side, so that for a fixed (dx, dy) the cells within reach
in z of a cell form one key range, and that range moves forward as the cell
does: one pointer per (dx, dy) sweeps the sorted keys once (no search, no
tree). Labels are numbered in the order of each component's first cell, as
scipy's ``connected_components`` numbers them on the same node order.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True, nogil=True)
def _root(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]  # path halving
        i = parent[i]
    return i


@nb.njit(cache=True, nogil=True)
def components_of_sorted_cells(keys, size_y, size_z, reach):
    """Component labels (n,) int64 of cells given by sorted unique keys ``(x * size_y + y) * size_z + z``.

    ``y`` and ``z`` must lie in ``[reach, size - reach)`` so that neighbours' keys do not wrap.
    """
    n = keys.shape[0]
    parent = np.arange(n)
    row = size_z
    plane = size_y * size_z
    # the forward half of the neighbourhood: dx > 0 (any dy), dx = 0 and dy > 0, dx = dy = 0 and dz > 0
    for dx in range(0, reach + 1):
        for dy in range(-reach, reach + 1):
            if dx == 0 and dy < 0:
                continue
            shift = dx * plane + dy * row
            low_dz = 1 if dx == 0 and dy == 0 else -reach
            p = 0
            for i in range(n):
                lo = keys[i] + shift + low_dz
                hi = keys[i] + shift + reach
                while p < n and keys[p] < lo:
                    p += 1
                q = p
                while q < n and keys[q] <= hi:
                    a, b = _root(parent, i), _root(parent, q)
                    if a != b:
                        if a < b:
                            parent[b] = a
                        else:
                            parent[a] = b
                    q += 1
    labels = np.empty(n, np.int64)
    label_of_root = np.full(n, -1, np.int64)
    count = 0
    for i in range(n):
        r = _root(parent, i)
        if label_of_root[r] < 0:
            label_of_root[r] = count
            count += 1
        labels[i] = label_of_root[r]
    return labels
