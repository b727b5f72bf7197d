"""A compiled traversal of an exported forest: the ONNX model's own tables walked by numba.

The ONNX graph (:mod:`forest.onnx_export`) moves every pixel's walk one level
per operator, and each level of each operator is a pass over an (n x T)
tensor with the node tables read field by field: four to six cache misses
a node visit. This module reads the same initializers out of the same file,
packs each node into one 32-byte record (two nodes to a cache line) and
walks the trees in compiled code (:mod:`forest._walk`), a block of pixels
at a time, level by level, so that the loads of independent walks overlap
(a single walk waits for memory at every level). Same probe rule
(:data:`forest.features.PROBE_RULE`, each float32 step as the graph does
it), same leaves: labels and votes identical to onnxruntime's, probabilities
within float32 summation order (tests/test_forest_compiled.py). Measured in
forest/FOREST.md ("Compiled traversal").

Threads are the caller's: the kernel releases the GIL and the pixels are
split into ``threads`` contiguous chunks run side by side, so it is safe to
call from several threads at once (numba's own parallel loops are not, with
its default threading layer).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from depthskel.errors import DataError

MIN_PIXELS_PER_THREAD = 512
"""Below this many pixels a thread's share is not worth the hand-over: one thread does all."""

GRAPH_TABLES = ("node_offsets", "node_threshold", "node_left", "node_leaf", "leaf_values", "roots")
"""Initializers of a depthskel forest graph that the traversal reads."""

VOTE_TABLES = ("vote_offset_table", "vote_weight_table", "vote_joint_table")
MIRROR_VOTE_TABLES = tuple(f"mirror_{name}" for name in VOTE_TABLES)
"""Initializers of the offset joint votes (forest/votes.py), ordinary and for mirrored back views."""

NODE = np.dtype([("u_row", "<i2"), ("v_row", "<i2"), ("u_col", "<i2"), ("v_col", "<i2"),
                 ("threshold", "<f4"), ("left", "<i4")])
"""A node as the kernel reads it, 16 bytes (four to a cache line; a node's two children share one): probe
offsets in sixteenths of a pixel-metre (the trainer's rounding, forest/FOREST.md), the threshold, the left
child (the right one is next to it; a leaf points to itself)."""

OFFSET_UNITS = 16
"""Sixteenths of a pixel-metre per pixel-metre: the resolution of the offsets (forest.features)."""

HALF_FLOATS = np.arange(2**16, dtype=np.uint16).view(np.float16).astype(np.float32)
"""float32 of every float16 bit pattern: the kernel widens the float16 leaf distributions by lookup
(numba has no float16; widening them at load would double their memory traffic)."""


def available() -> bool:
    """Whether numba can be imported (the compiled traversal needs it)."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


@dataclass
class ForestKernelTables:
    """The forest graph's tables as the kernel reads them.

    Attributes
    ----------
    nodes : (N,) :data:`NODE`
    leaf_of : (N,) int32, leaf index of each node (read at the end of a walk)
    roots : (T,) int64, first node of each tree
    values : (L, 24) float16 or float32, leaf part distributions
    inv_trees : float32, 1 / T
    levels : int, the graph's number of levels
    background : float32, metres, depth read off the image or where there is none
    votes, mirror_votes : tuple of (L, K, 3) uint16, (L, K) uint16, (L, K) int8, or None
        The vote tables, float16 ones as their bits.
    """

    nodes: np.ndarray
    leaf_of: np.ndarray
    roots: np.ndarray
    values: np.ndarray
    inv_trees: np.float32
    levels: int
    background: np.float32
    votes: tuple | None
    mirror_votes: tuple | None


def kernel_tables(model, levels: int) -> ForestKernelTables:
    """The tables of a depthskel forest ONNX model (an ``onnx.ModelProto``), packed for the kernel.

    Raises
    ------
    DataError
        A table the traversal needs is missing, or the tables disagree in size.
    """
    from onnx import numpy_helper

    from depthskel.tolerances import BACKGROUND_DEPTH

    init = {i.name: i for i in model.graph.initializer}
    missing = [name for name in GRAPH_TABLES if name not in init]
    if missing:
        raise DataError(f"model: no initializer {', '.join(missing)}; expected a depthskel forest graph "
                        f"(forest/onnx_export.py) for the compiled traversal")
    arr = {name: numpy_helper.to_array(init[name]) for name in GRAPH_TABLES}
    offsets = arr["node_offsets"]  # (4, N): u_row, v_row, u_col, v_col
    n_nodes = offsets.shape[1] if offsets.ndim == 2 else -1
    for name in ("node_threshold", "node_left", "node_leaf"):
        if arr[name].size != n_nodes:
            raise DataError(f"model: initializer {name} has {arr[name].size} entries; expected one per node "
                            f"({n_nodes}, from node_offsets {offsets.shape})")
    units = offsets.astype(np.float64) * OFFSET_UNITS
    if not np.array_equal(units, np.round(units)) or np.abs(units).max(initial=0) > np.iinfo(np.int16).max:
        raise DataError("model: node offsets are not whole sixteenths of a pixel-metre within +-2047 pixel-metres; "
                        "the compiled traversal stores them so (forest.features rounds them so)")
    values = arr["leaf_values"]
    if values.dtype not in (np.float16, np.float32) or values.ndim != 2:
        raise DataError(f"model: leaf_values are {values.dtype} {values.shape}; expected (leaves, 24) float16 "
                        f"or float32")
    left = arr["node_left"].ravel()
    nodes = np.zeros(n_nodes, NODE)
    for k, field in enumerate(("u_row", "v_row", "u_col", "v_col")):
        nodes[field] = units[k]
    nodes["threshold"] = arr["node_threshold"].ravel()
    nodes["left"] = left
    roots = arr["roots"].ravel().astype(np.int64)

    def votes(names):
        if not all(n in init for n in names):
            return None
        offsets, weights, joints = (numpy_helper.to_array(init[n]) for n in names)
        if offsets.dtype != np.float16 or weights.dtype != np.float16 or joints.dtype != np.int8:
            raise DataError(f"model: vote tables {', '.join(names)} are {offsets.dtype}, {weights.dtype}, "
                            f"{joints.dtype}; expected float16, float16, int8 (forest/votes.py)")
        return offsets.view(np.uint16), weights.view(np.uint16), joints  # float16 as bits: numba has no float16

    return ForestKernelTables(nodes, arr["node_leaf"].ravel().astype(np.int32), roots,
                              np.ascontiguousarray(values),
                              np.float32(1.0 / len(roots)), int(levels), np.float32(BACKGROUND_DEPTH),
                              votes(VOTE_TABLES), votes(MIRROR_VOTE_TABLES))


def _kernel():
    """The numba kernels (:mod:`forest._walk`), compiled on first use and cached on disk by numba."""
    from forest import _walk

    return _walk


class CompiledForest:
    """The traversal of a forest model's tables in compiled code (see the module docstring).

    Parameters
    ----------
    path : path of a depthskel forest ``.onnx`` model
    threads : int, >= 1
        Threads that walk a call's pixels side by side.

    Raises
    ------
    DataError
        numba is missing, or the model is not a depthskel forest graph.
    """

    def __init__(self, path: str | os.PathLike, levels: int, threads: int = 1):
        import onnx

        if not available():
            raise DataError("classify backend 'compiled': numba is not installed (pip install numba), "
                            "or use the backend 'onnxruntime'")
        self.path = Path(path)
        try:
            model = onnx.load(str(self.path))
        except Exception as exc:  # onnx raises DecodeError and others for non-ONNX bytes
            raise DataError(f"{self.path}: not an ONNX model ({type(exc).__name__})") from None
        try:
            self.tables = kernel_tables(model, levels)
        except DataError as exc:
            raise DataError(f"{self.path}: {exc}") from None
        self.threads = max(1, int(threads))
        self._pool = ThreadPoolExecutor(self.threads, thread_name_prefix="forest") if self.threads > 1 else None
        self._kernels = _kernel()
        # numba loads the kernels from its cache on their first call: here, not in a caller's first frame
        self.leaves(np.full((4, 4), 2.0, np.float32), np.array([[1, 1]], np.int64), self.tables.votes)

    def leaves(self, depth: np.ndarray, pixels: np.ndarray, votes: tuple | None = None) -> tuple:
        """Leaf of every tree, mean part distribution and, with ``votes``, the vote tables' rows of pixels.

        Parameters
        ----------
        depth : (h, w) float32, metres, 0 or NaN = no measurement; C-contiguous
        pixels : (n, 2) int64, (row, col) inside the image; C-contiguous
        votes : :attr:`ForestKernelTables.votes` or ``mirror_votes``, optional

        Returns
        -------
        leaves : (n, T) int32
        probs : (n, 24) float32
        offsets, weights, joints : (n, T, K, 3) float32, (n, T, K) float32, (n, T, K) int32 (with ``votes``)
        """
        tb, kern = self.tables, self._kernels
        n, n_trees = len(pixels), len(tb.roots)
        leaves = np.empty((n, n_trees), np.int32)
        probs = np.zeros((n, tb.values.shape[1]), np.float32)
        out = [leaves, probs]
        if votes is not None:
            k = votes[0].shape[1]
            out += [np.empty((n, n_trees, k, 3), np.float32), np.empty((n, n_trees, k), np.float32),
                    np.empty((n, n_trees, k), np.int32)]
        parts = self.threads if self._pool is not None and n >= 2 * MIN_PIXELS_PER_THREAD else 1
        cuts = [n * k // parts for k in range(parts + 1)]

        def run(k):
            start, stop = cuts[k], cuts[k + 1]
            kern.walk(depth, pixels, start, stop, tb.nodes, tb.leaf_of, tb.roots, tb.levels, tb.background, leaves)
            if tb.values.dtype == np.float16:  # numba has no float16: its bits, widened by lookup
                kern.mean_of_half_leaves(leaves, start, stop, tb.values.view(np.uint16), HALF_FLOATS,
                                         tb.inv_trees, probs)
            else:
                kern.mean_of_leaves(leaves, start, stop, tb.values, tb.inv_trees, probs)
            if votes is not None:
                kern.gather_votes(leaves, start, stop, *votes, HALF_FLOATS, *out[2:])

        if parts == 1:
            run(0)
        else:
            list(self._pool.map(run, range(parts)))
        return tuple(out)

    def run(self, depth: np.ndarray, pixels: np.ndarray, votes: bool = False, mirrored: bool = False) -> list:
        """What the graph's outputs would be: [probabilities, label(, vote offsets, weights, joints)]."""
        tables = None
        if votes:
            tables = self.tables.mirror_votes if mirrored else self.tables.votes
            if tables is None:
                raise DataError(f"{self.path}: model has no {'mirrored ' if mirrored else ''}vote tables")
        leaves, probs, *rest = self.leaves(depth, pixels, tables)
        return [probs, (np.argmax(probs, axis=1) + 1).astype(np.uint8), *rest]
