"""Export a :class:`forest.model.ForestTables` as ONE self-contained ONNX model.

Inputs: ``depth`` (h, w) float32 metres (0 = no measurement) and ``pixels``
(n, 2) int64 (row, col). Outputs: ``probabilities`` (n, 24) float32 (column
k is part k + 1) and ``label`` (n,) uint8 part ids 1..24.

The graph is the traversal itself, unrolled ``depth`` times; all trees move
together in one (n, T) tensor of node indices, so each level costs the same
15 operators whatever the number of trees. Per level::

    off   = Gather(OFFSETS, node)                   (n, T, 4)
    step  = Floor(off / d + 0.5)                    probe rule of forest.features
    probe = Clip(step + (pixel + 1), 0, S + 1)      padded coordinates
    flat  = Cast(MatMul(probe, STRIDES))            (n, T, 2): row * (S + 2) + col
    f     = MatMul(Gather(padded_depth, flat), [1, -1])
    node  = Gather(LEFT, node) + Cast(f > Gather(THRESHOLD, node))

Leaves point to themselves with threshold +inf, so extra levels are no-ops.
Only standard ``ai.onnx`` operators (opset :data:`OPSET`) are used.
"""

from __future__ import annotations

import json

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from depthskel.parts import N_PARTS, PART_NAMES
from depthskel.tolerances import BACKGROUND_DEPTH
from forest import features
from forest.model import ForestTables

FORMAT = "depthskel-forest/1"
"""Value of the ``format`` metadata key of every model this package writes."""

OPSET = 17
"""ai.onnx opset of the exported graph."""

PRODUCER = "depthskel.forest"





class _Graph:
    """Tiny helper that names nodes and initializers uniquely."""

    def __init__(self):
        self.nodes: list = []
        self.inits: list = []
        self.count = 0

    def const(self, name: str, array: np.ndarray) -> str:
        self.inits.append(numpy_helper.from_array(np.asarray(array), name))
        return name

    def op(self, op_type: str, inputs: list[str], n_out: int = 1, out: str | None = None, **attrs):
        self.count += 1
        outs = [out] if out else [f"{op_type.lower()}_{self.count}_{k}" for k in range(n_out)]
        self.nodes.append(helper.make_node(op_type, inputs, outs, name=f"{op_type}_{self.count}", **attrs))
        return outs[0] if n_out == 1 else outs


def build_model(tables: ForestTables, offsets: np.ndarray, metadata: dict[str, str]) -> onnx.ModelProto:
    """The ONNX model of a forest.

    Parameters
    ----------
    tables : ForestTables
    offsets : (F, 4) float32, pixel-metres
        The candidate pool the forest was trained on (stored in the metadata).
    metadata : dict of str -> str
        Extra metadata_props (training report figures, training view...);
        the format marker, label table, offsets and feature constants are
        added here.

    Returns
    -------
    onnx.ModelProto (checked with onnx.checker)
    """
    g = _Graph()
    n_trees = tables.n_trees
    # Field-major node tables: GatherElements costs per element (~4x less
    # than Gather of scalars), and every field arrives as a contiguous row, so
    # no slicing of a last axis is needed (see FOREST.md for the measurements).
    off_t = g.const("node_offsets", np.ascontiguousarray(tables.offsets[:, [0, 2, 1, 3]].T))  # (4, N)
    thr_t = g.const("node_threshold", tables.threshold.astype(np.float32).reshape(1, -1))  # (1, N)
    left_t = g.const("node_left", tables.left.astype(np.int32).reshape(1, -1))  # (1, N)
    four = g.const("shape_4", np.array([4, 1], dtype=np.int64))
    leaf_t = g.const("node_leaf", tables.leaf.astype(np.int32).reshape(1, -1))
    vals_t = g.const("leaf_values", tables.values)  # (L, 24)
    roots = g.const("roots", tables.roots.astype(np.int32).reshape(1, 1, n_trees))
    background = g.const("background_depth", np.array(BACKGROUND_DEPTH, dtype=np.float32))
    zero_f = g.const("zero_f", np.array(0.0, dtype=np.float32))
    one_i = g.const("one_i", np.array(1, dtype=np.int64))
    two_i = g.const("two_i", np.array(2, dtype=np.int64))
    diff = g.const("probe_difference", np.array([[1.0, -1.0]], dtype=np.float32))
    flat_shape = g.const("shape_flat", np.array([-1], dtype=np.int64))
    row_shape = g.const("shape_row", np.array([1, -1], dtype=np.int64))
    pair_shape = g.const("shape_pair", np.array([2, -1], dtype=np.int64))

    # --- once per image: padded, background-substituted depth ----------------
    shape = g.op("Shape", ["depth"])  # (2,) int64: h, w
    side = g.op("ReduceMax", [shape], keepdims=1)  # (1,) S = max(h, w)
    fg = g.op("Greater", ["depth", zero_f])  # NaN > 0 is false: NaN reads background
    sub = g.op("Where", [fg, "depth", background])
    after = g.op("Sub", [g.op("Add", [side, one_i]), shape])  # pad to (S + 2, S + 2)
    pads = g.op("Concat", [g.const("pads_before", np.array([1, 1], dtype=np.int64)), after], axis=0)
    padded = g.op("Pad", [sub, pads, background], mode="constant")
    flat_depth = g.op("Reshape", [padded, flat_shape])
    side2_f = g.op("Cast", [g.op("Add", [side, two_i])], to=TensorProto.FLOAT)  # (1,) S + 2
    strides = g.op("Concat", [g.op("Unsqueeze", [side2_f, g.const("axes_0", np.array([0]))]),
                              g.const("one_11", np.array([[1.0]], dtype=np.float32))], axis=1)  # (1, 2)
    hi = g.op("Cast", [g.op("Add", [side, one_i])], to=TensorProto.FLOAT)
    hi = g.op("Reshape", [hi, g.const("shape_scalar", np.array([], dtype=np.int64))])  # S + 1

    # --- once per pixel: normalising depth, padded base coordinates ----------
    # Work tensors are (fields, n * T), pixel-major then tree.
    width = g.op("Gather", [shape, g.const("index1", np.array([1], dtype=np.int64))])
    rows = g.op("Gather", ["pixels", g.const("col0", np.array(0, dtype=np.int64))], axis=1)  # (n,)
    cols = g.op("Gather", ["pixels", g.const("col1", np.array(1, dtype=np.int64))], axis=1)
    centre = g.op("Gather", [g.op("Reshape", ["depth", flat_shape]), g.op("Add", [g.op("Mul", [rows, width]), cols])])
    d = g.op("Where", [g.op("Greater", [centre, zero_f]), centre, background])  # (n,)
    nt_shape = g.op("Concat", [g.op("Shape", ["pixels"], end=1), g.const("n_trees_1", np.array([n_trees]))], axis=0)
    d = g.op("Unsqueeze", [d, g.const("axes_1", np.array([1]))])
    d = g.op("Reshape", [g.op("Expand", [d, nt_shape]), row_shape])
    # + 1 for the padding, + 0.5 for rounding half up (features.PROBE_RULE)
    pix_f = g.op("Add", [g.op("Cast", ["pixels"], to=TensorProto.FLOAT),
                         g.const("one_half", np.array(1.5, dtype=np.float32))])
    pix_t = g.op("Transpose", [pix_f], perm=[1, 0])  # (2, n)
    two_nt = g.op("Concat", [g.const("two_1", np.array([2])), nt_shape], axis=0)
    pix_t = g.op("Expand", [g.op("Unsqueeze", [pix_t, g.const("axes_2", np.array([2]))]), two_nt])  # (2, n, T)
    pix_t = g.op("Reshape", [pix_t, pair_shape])  # (2, nT): row, col
    base = g.op("Concat", [pix_t, pix_t], axis=0)  # (4, nT)
    base = g.op("Gather", [base, g.const("base_order", np.array([0, 2, 1, 3], dtype=np.int64))], axis=0)
    n_px = g.op("Gather", [g.op("Shape", ["pixels"]), g.const("index0", np.array([0], dtype=np.int64))])
    node = g.op("Expand", [roots, g.op("Concat", [g.const("one_1", np.array([1], dtype=np.int64)), n_px,
                                                 g.const("n_trees", np.array([1], dtype=np.int64))], axis=0)])
    node = g.op("Reshape", [node, row_shape])  # (1, nT) int32

    # --- the traversal, one level per step -----------------------------------
    for _ in range(tables.depth):
        off = g.op("GatherElements", [off_t, g.op("Expand", [node, four])], axis=1)  # (4, nT)
        thr = g.op("GatherElements", [thr_t, node], axis=1)  # (1, nT)
        probe = g.op("Floor", [g.op("Add", [g.op("Div", [off, d]), base])])
        probe = g.op("Clip", [probe, zero_f, hi])  # (4, nT) padded coordinates
        flat = g.op("MatMul", [strides, g.op("Reshape", [probe, pair_shape])])  # (1, 2nT)
        flat = g.op("Reshape", [g.op("Cast", [flat], to=TensorProto.INT32), flat_shape])
        values = g.op("GatherElements", [flat_depth, flat], axis=0)  # (2nT,)
        feat = g.op("MatMul", [diff, g.op("Reshape", [values, pair_shape])])  # (1, nT)
        right = g.op("Cast", [g.op("Greater", [feat, thr])], to=TensorProto.INT32)
        node = g.op("Add", [g.op("GatherElements", [left_t, node], axis=1), right])  # (1, nT)

    leaf = g.op("GatherElements", [leaf_t, node], axis=1)  # (1, nT)
    leaf = g.op("Reshape", [leaf, g.const("shape_nt", np.array([-1, n_trees], dtype=np.int64))])
    leaf_vals = g.op("Gather", [vals_t, leaf])  # (n, T, 24)
    if tables.values.dtype != np.float32:
        leaf_vals = g.op("Cast", [leaf_vals], to=TensorProto.FLOAT)
    # Mean over trees as one MatMul (ReduceMean over a middle axis is 5x slower).
    leaf_vals = g.op("Reshape", [leaf_vals, g.const("shape_n_t24", np.array([-1, n_trees * N_PARTS]))])
    mean = np.tile(np.eye(N_PARTS, dtype=np.float32), (n_trees, 1)) * np.float32(1.0 / n_trees)
    proba = g.op("MatMul", [leaf_vals, g.const("tree_mean", mean)], out="probabilities")
    label = g.op("Add", [g.op("ArgMax", [proba], axis=1, keepdims=0), one_i])
    g.nodes.append(helper.make_node("Cast", [label], ["label"], to=TensorProto.UINT8, name="out_label"))

    graph = helper.make_graph(
        g.nodes,
        "depthskel_part_forest",
        [
            helper.make_tensor_value_info("depth", TensorProto.FLOAT, ["h", "w"]),
            helper.make_tensor_value_info("pixels", TensorProto.INT64, ["n", 2]),
        ],
        [
            helper.make_tensor_value_info("probabilities", TensorProto.FLOAT, ["n", N_PARTS]),
            helper.make_tensor_value_info("label", TensorProto.UINT8, ["n"]),
        ],
        initializer=g.inits,
    )
    model = helper.make_model(
        graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name=PRODUCER
    )
    model.ir_version = 8
    meta = {
        "format": FORMAT,
        "labels": json.dumps({str(i): PART_NAMES[i] for i in range(1, N_PARTS + 1)}),
        "offsets": json.dumps(np.asarray(offsets, dtype=np.float32).tolist()),
        "offset_columns": json.dumps(list(features.OFFSET_COLUMNS)),
        "background_depth": repr(float(BACKGROUND_DEPTH)),
        "probe_rule": features.PROBE_RULE,
        "n_trees": str(n_trees),
        "depth": str(tables.depth),
        "n_nodes": str(tables.n_nodes),
        "n_leaves": str(tables.n_leaves),
        "leaf_dtype": str(tables.values.dtype),
    }
    meta.update(metadata)
    helper.set_model_props(model, meta)
    onnx.checker.check_model(model)
    return model
