"""The numba kernel of :mod:`forest.compiled` (imported on first use: numba is imported with it).

One function on purpose: numba's calls between compiled functions cost this
loop about half its speed (measured, forest/FOREST.md). Each line mirrors a
step of the ONNX graph of :mod:`forest.onnx_export`, float32 step by float32
step (:data:`forest.features.PROBE_RULE`).
"""

from __future__ import annotations

import numba as nb
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

BLOCK = 16
"""Pixels whose walks advance together, level by level (16 x 3 trees = 48 loads in flight)."""


# LLVM's name of its prefetch intrinsic for an address in address space 0
_PREFETCH = "llvm.prefetch.p0"  # opaque pointers (LLVM >= 15; numba >= 0.68 is built on LLVM 20+)


@intrinsic
def prefetch(typingctx, array, index):
    """Ask the CPU to bring ``array[index]`` into the cache (read, keep in all levels); returns nothing.

    A walk waits for memory at every level; the block's other walks run while the next node arrives only
    if its load is started early, and a prefetch retires at once, unlike a load.
    """
    if not isinstance(array, types.Array) or array.ndim != 1 or not isinstance(index, types.Integer):
        return None

    def codegen(context, builder, signature, args):
        array_type = signature.args[0]
        view = context.make_array(array_type)(context, builder, args[0])
        pointer = cgutils.get_item_pointer(context, builder, array_type, view, [args[1]], wraparound=False)
        byte_pointer = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fn = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [byte_pointer, i32, i32, i32]), _PREFETCH)
        # read (0), keep in every cache level (3), data cache (1)
        builder.call(fn, [builder.bitcast(pointer, byte_pointer), i32(0), i32(3), i32(1)])
        return context.get_dummy_value()

    return types.void(array, index), codegen


@nb.njit(cache=True, nogil=True)
def walk(depth, pixels, start, stop, nodes, leaf_of, roots, levels, background, leaves):  # noqa: C901
    """The leaf of every tree (into ``leaves``, (n, T) int32) of pixels start .. stop.

    ``nodes`` is :data:`forest.compiled.NODE`, ``leaf_of`` the leaf index of each node.
    """
    h, w = depth.shape
    hi = np.float32(max(h, w) + 1)  # the graph clips padded coordinates to [0, S + 1]
    zero = np.float32(0.0)
    sixteenth = np.float32(1.0 / 16.0)  # offsets are stored in sixteenths of a pixel-metre (exact)
    half = np.float32(1.5)  # + 1 for the graph's padding, + 0.5 for rounding half up
    n_trees = roots.shape[0]
    width = BLOCK * n_trees
    node = np.empty(width, np.int64)
    d = np.empty(width, np.float32)
    base_row = np.empty(width, np.float32)
    base_col = np.empty(width, np.float32)
    for i0 in range(start, stop, BLOCK):
        m = min(BLOCK, stop - i0)
        for j in range(m):
            r, c = pixels[i0 + j, 0], pixels[i0 + j, 1]
            dj = depth[r, c]
            if not dj > zero:  # NaN too
                dj = background
            for t in range(n_trees):
                k = j * n_trees + t
                node[k], d[k] = roots[t], dj
                base_row[k], base_col[k] = np.float32(r) + half, np.float32(c) + half
        for _ in range(levels):
            for k in range(m * n_trees):
                nd = node[k]
                rec = nodes[nd]
                if rec.left == nd:  # a leaf points to itself
                    continue
                dk = d[k]
                ur = int(min(max(np.floor(np.float32(rec.u_row) * sixteenth / dk + base_row[k]), zero), hi)) - 1
                vr = int(min(max(np.floor(np.float32(rec.v_row) * sixteenth / dk + base_row[k]), zero), hi)) - 1
                uc = int(min(max(np.floor(np.float32(rec.u_col) * sixteenth / dk + base_col[k]), zero), hi)) - 1
                vc = int(min(max(np.floor(np.float32(rec.v_col) * sixteenth / dk + base_col[k]), zero), hi)) - 1
                a = background
                if 0 <= ur < h and 0 <= uc < w:
                    a = depth[ur, uc]
                    if not a > zero:
                        a = background
                b = background
                if 0 <= vr < h and 0 <= vc < w:
                    b = depth[vr, vc]
                    if not b > zero:
                        b = background
                nxt = rec.left + (1 if (a - b) > rec.threshold else 0)
                node[k] = nxt
                prefetch(nodes, nxt)
        for j in range(m):
            for t in range(n_trees):
                leaves[i0 + j, t] = leaf_of[node[j * n_trees + t]]


@nb.njit(cache=True, nogil=True)
def mean_of_half_leaves(leaves, start, stop, bits, half_floats, inv_trees, probs):
    """Mean over trees of float16 leaf distributions (their bits, widened by the table ``half_floats``),
    added into ``probs`` for pixels start .. stop (the graph's MatMul with 1/T)."""
    for i in range(start, stop):
        for t in range(leaves.shape[1]):
            leaf = leaves[i, t]
            for q in range(bits.shape[1]):
                probs[i, q] += half_floats[bits[leaf, q]] * inv_trees


@nb.njit(cache=True, nogil=True)
def mean_of_leaves(leaves, start, stop, values, inv_trees, probs):
    """:func:`mean_of_half_leaves` for float32 leaf distributions."""
    for i in range(start, stop):
        for t in range(leaves.shape[1]):
            leaf = leaves[i, t]
            for q in range(values.shape[1]):
                probs[i, q] += values[leaf, q] * inv_trees


@nb.njit(cache=True, nogil=True)
def gather_votes(leaves, start, stop, offset_bits, weight_bits, joint_table, half_floats, offsets, weights, joints):
    """The leaves' votes (the graph's Gathers and Casts of the vote tables) for pixels start .. stop, into
    ``offsets`` (n, T, K, 3) float32, ``weights`` (n, T, K) float32 and ``joints`` (n, T, K) int32; the
    float16 tables as their bits, widened by the table ``half_floats``."""
    for i in range(start, stop):
        for t in range(leaves.shape[1]):
            leaf = leaves[i, t]
            for k in range(offset_bits.shape[1]):
                weights[i, t, k] = half_floats[weight_bits[leaf, k]]
                joints[i, t, k] = joint_table[leaf, k]
                for a in range(3):
                    offsets[i, t, k, a] = half_floats[offset_bits[leaf, k, a]]
