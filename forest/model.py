"""The 24-part forest: a scikit-learn forest over a pool of depth features,
flattened into node tables that numpy and the ONNX graph traverse alike.

:class:`PartForest` follows the scikit-learn estimator contract. ``fit``
trains ``ExtraTreesClassifier`` or ``RandomForestClassifier`` on features
computed with the pool ``offsets`` and turns the trees into
:class:`ForestTables`: one flat table of every node of every tree, numbered
so that a node's two children are adjacent (``right = left + 1``) and
leaves point to themselves. One traversal step is then
``node = left[node] + (feature > threshold)``, the same in numpy
(:meth:`PartForest.part_proba`) and ONNX (:mod:`forest.onnx_export`).

Two column layouts (:func:`table_columns`): when every label is a part id
1..24 the leaf tables have the fixed 24-part layout of the exported model
(column k is part k + 1, zero for parts never seen); any other labels
(scikit-learn's generic checks use 0..2 or strings) get one column per
class. ``predict_proba`` always returns the columns of ``classes_``, in that
order, as scikit-learn requires; ``part_proba`` is the 24-column output the
ONNX graph reproduces.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.ensemble import ExtraTreesClassifier, RandomForestClassifier
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import check_is_fitted, validate_data

from depthskel.errors import check_shape
from depthskel.parts import N_PARTS
from forest import features

LEARNERS = ("extra", "random")
"""``extra``: ExtraTreesClassifier (random thresholds); ``random``: RandomForestClassifier."""

LEAF_DTYPES = ("float16", "float32")
"""Storage of the leaf part distributions (float16 halves the model size)."""


@dataclass
class ForestTables:
    """Flat node tables of a whole forest (the exported model's content).

    Attributes
    ----------
    offsets : (N, 4) float32, pixel-metres
        u_row, u_col, v_row, v_col of each node's feature; 0 at leaves.
    threshold : (N,) float32, metres
        Go right when the feature is ``> threshold``; +inf at leaves.
    left : (N,) int32
        Global index of the left child; the right child is ``left + 1``;
        a leaf's own index.
    leaf : (N,) int32
        Row of ``values`` of a leaf node; 0 for internal nodes.
    values : (L, 24) or (L, c) float16 or float32
        Class distribution of each leaf, sums to 1: the 24-part layout
        (column k is part k + 1) or one column per class (:func:`table_columns`).
    roots : (T,) int32
        Global index of each tree's root.
    feature : (N,) int32
        Pool feature index of each node; -1 at leaves (for inspection).
    depth : int
        Number of traversal steps that takes every pixel to a leaf.
    """

    offsets: np.ndarray
    threshold: np.ndarray
    left: np.ndarray
    leaf: np.ndarray
    values: np.ndarray
    roots: np.ndarray
    feature: np.ndarray
    depth: int

    @property
    def n_nodes(self) -> int:
        return len(self.left)

    @property
    def n_leaves(self) -> int:
        return len(self.values)

    @property
    def n_trees(self) -> int:
        return len(self.roots)


def float32_at_most(threshold: np.ndarray) -> np.ndarray:
    """The largest float32 <= each float64 threshold.

    scikit-learn compares float32 features with float64 thresholds; for any
    float32 ``x``, ``x <= t64`` holds exactly when ``x <= float32_at_most(t64)``.

    0.1 has no exact float32: the nearest float32 is above 0.1, so the next one
    down is taken; 0.5 is exact and stays.

    >>> float(np.float32(0.1)) > 0.1  # the nearest float32 to 0.1
    True
    >>> t = float32_at_most(np.array([0.1, 0.5]))
    >>> t.dtype, float(t[0]) < 0.1, float(t[1])
    (dtype('float32'), True, 0.5)

    Parameters
    ----------
    threshold : (n,) float64

    Returns
    -------
    (n,) float32
    """
    t64 = np.asarray(threshold, dtype=np.float64)
    t32 = t64.astype(np.float32)
    above = t32.astype(np.float64) > t64
    t32[above] = np.nextafter(t32[above], np.float32(-np.inf))
    return t32


def is_part_ids(classes) -> bool:
    """Whether every class label is a body-part id 1..24.

    >>> is_part_ids([1, 5, 24]), is_part_ids([0, 1, 2]), is_part_ids(["head"])
    (True, False, False)
    >>> is_part_ids([2.0, 3.0]), is_part_ids([2.5])
    (True, False)
    """
    c = np.asarray(classes)
    if c.size == 0 or c.dtype.kind not in "iuf":
        return False
    return bool(np.all(c == np.round(c)) and c.min() >= 1 and c.max() <= N_PARTS)


def table_columns(classes) -> tuple[np.ndarray, int]:
    """Leaf-table column of each class, and the table width.

    Part ids use the fixed 24-part layout of the exported model (part k in
    column k - 1); other labels one column each, in the order of ``classes``.

    Parameters
    ----------
    classes : (c,) sorted class labels (scikit-learn's ``classes_``)

    Returns
    -------
    columns : (c,) int64
    width : int, 24 or c

    >>> table_columns(np.array([2, 5, 9]))
    (array([1, 4, 8]), 24)
    >>> table_columns(np.array(["a", "b"]))
    (array([0, 1]), 2)
    """
    classes = np.asarray(classes)
    if is_part_ids(classes):
        return classes.astype(np.int64) - 1, N_PARTS
    return np.arange(len(classes), dtype=np.int64), len(classes)


def tables_from_trees(
    trees, classes: np.ndarray, offsets: np.ndarray | None, leaf_dtype: str = "float16"
) -> ForestTables:
    """Flatten fitted scikit-learn trees into :class:`ForestTables`.

    Parameters
    ----------
    trees : list of fitted DecisionTreeClassifier
    classes : (c,) class labels the forest was trained on (part ids 1..24 for
        the 24-part layout, see :func:`table_columns`)
    offsets : (F, 4) float32, pixel-metres, the feature pool; None when the
        features did not come from a pool (node offsets are then 0)
    leaf_dtype : {"float16", "float32"}
    """
    if offsets is not None:
        offsets = np.asarray(offsets, dtype=np.float32)
    cols, width = table_columns(classes)
    all_off, all_thr, all_left, all_leaf, all_feat, all_vals, roots = [], [], [], [], [], [], []
    base = 0
    n_leaves = 0
    depth = 0
    for est in trees:
        t = est.tree_
        n = t.node_count
        # Renumber with the two children of a node adjacent (right = left + 1),
        # child pairs allocated depth first so a subtree's nodes stay close in
        # memory: pixels that share a path then share cache lines.
        new_id = np.full(n, -1, dtype=np.int64)
        new_id[0] = 0
        stack = [0]
        next_id = 1
        while stack:
            node = stack.pop()
            if t.children_left[node] != -1:
                new_id[t.children_left[node]] = next_id
                new_id[t.children_right[node]] = next_id + 1
                next_id += 2
                stack.append(t.children_right[node])
                stack.append(t.children_left[node])
        order = np.argsort(new_id)
        inv = np.empty(n, dtype=np.int64)
        inv[new_id[order]] = order  # inv[new] = old
        is_leaf = t.children_left[inv] == -1
        feat = np.where(is_leaf, -1, t.feature[inv]).astype(np.int32)
        off = np.zeros((n, 4), dtype=np.float32)
        if offsets is not None:
            off[~is_leaf] = offsets[feat[~is_leaf]]
        thr = np.full(n, np.inf, dtype=np.float32)
        thr[~is_leaf] = float32_at_most(t.threshold[inv[~is_leaf]])
        left = np.arange(n, dtype=np.int64) + base
        left[~is_leaf] = new_id[t.children_left[inv[~is_leaf]]] + base
        leaf = np.zeros(n, dtype=np.int64)
        k = int(is_leaf.sum())
        leaf[is_leaf] = n_leaves + np.arange(k)
        vals = np.zeros((k, width), dtype=np.float64)
        raw = t.value[inv[is_leaf], 0, :].astype(np.float64)
        vals[:, cols] = raw / np.maximum(raw.sum(axis=1, keepdims=True), np.finfo(np.float64).tiny)
        all_off.append(off)
        all_thr.append(thr)
        all_left.append(left)
        all_leaf.append(leaf)
        all_feat.append(feat)
        all_vals.append(vals)
        roots.append(base)
        base += n
        n_leaves += k
        depth = max(depth, int(t.max_depth))
    values = np.concatenate(all_vals)
    values = (values / values.sum(axis=1, keepdims=True)).astype(leaf_dtype)
    return ForestTables(
        offsets=np.concatenate(all_off),
        threshold=np.concatenate(all_thr),
        left=np.concatenate(all_left).astype(np.int32),
        leaf=np.concatenate(all_leaf).astype(np.int32),
        values=values,
        roots=np.asarray(roots, dtype=np.int32),
        feature=np.concatenate(all_feat),
        depth=depth,
    )


class PartForest(ClassifierMixin, BaseEstimator):
    """Random forest of 24 body parts on depth-comparison features.

    A scikit-learn classifier (``check_estimator`` passes but for the
    exceptions listed, with their reasons, in tests/test_forest_sklearn.py):
    ``predict`` before ``fit`` raises ``NotFittedError``; ``X`` must be a
    dense, finite 2-d array (NaN, inf and sparse matrices are refused with
    scikit-learn's messages); ``predict_proba`` has one column per entry of
    ``classes_``; all randomness comes from ``random_state``.

    Parameters
    ----------
    offsets : (F, 4) float32, pixel-metres, or None
        Feature pool; column j of the training matrix is the feature of
        offsets[j]. None: the columns of X are features of any kind (the
        forest then cannot run on depth images or be exported).
    learner : {"extra", "random"}
        ExtraTrees (random thresholds) or RandomForest (best thresholds).
    n_trees : int
    max_depth : int
    max_features : int, float or str
        Candidate features per split (count, capped at the number of
        features; fraction of the pool; or scikit-learn's "sqrt"/"log2").
    min_samples_leaf : int
    bootstrap : bool
    leaf_dtype : {"float16", "float32"}
        Storage of leaf distributions; predictions use the stored values.
    n_jobs : int
        joblib workers (-1: all cores; the active joblib backend decides where).
    random_state : int, numpy RandomState or None
        Seeds the trees (feature and threshold draws, bootstrap): the same
        seed and data give the same tables.
    verbose : int

    Attributes
    ----------
    classes_ : (c,) labels seen in ``fit``, sorted (part ids 1..24 in training)
    n_features_in_ : int
    part_layout_ : bool
        True when every label is a part id: ``tables_`` then has the fixed
        24-part layout the ONNX export and :meth:`part_proba` use.
    tables_ : ForestTables
    offsets_ : (F, 4) float32 or None
    forest_ : the fitted scikit-learn forest
    """

    def __init__(
        self,
        offsets=None,
        learner="extra",
        n_trees=3,
        max_depth=20,
        max_features=100,
        min_samples_leaf=20,
        bootstrap=False,
        leaf_dtype="float16",
        n_jobs=-1,
        random_state=None,
        verbose=0,
    ):
        self.offsets = offsets
        self.learner = learner
        self.n_trees = n_trees
        self.max_depth = max_depth
        self.max_features = max_features
        self.min_samples_leaf = min_samples_leaf
        self.bootstrap = bootstrap
        self.leaf_dtype = leaf_dtype
        self.n_jobs = n_jobs
        self.random_state = random_state
        self.verbose = verbose

    def _make_forest(self, n_features: int):
        if self.learner not in LEARNERS:
            raise ValueError(f"learner: expected one of {LEARNERS}, got {self.learner!r}")
        if self.leaf_dtype not in LEAF_DTYPES:
            raise ValueError(f"leaf_dtype: expected one of {LEAF_DTYPES}, got {self.leaf_dtype!r}")
        max_features = self.max_features
        if isinstance(max_features, numbers.Integral) and not isinstance(max_features, bool):
            max_features = min(int(max_features), n_features)  # a count larger than the pool means all of it
        cls = ExtraTreesClassifier if self.learner == "extra" else RandomForestClassifier
        return cls(
            n_estimators=self.n_trees,
            max_depth=self.max_depth,
            max_features=max_features,
            min_samples_leaf=self.min_samples_leaf,
            bootstrap=self.bootstrap,
            n_jobs=self.n_jobs,
            random_state=self.random_state,
            verbose=self.verbose,
        )

    def fit(self, X, y):
        """Train on pool features.

        Parameters
        ----------
        X : (n, F) float32, metres
            Features of the pool ``offsets`` (Fortran order avoids a copy);
            finite, dense.
        y : (n,) int, part ids 1..24 (any class labels without a pool layout)

        Returns
        -------
        self
        """
        offsets = None
        if self.offsets is not None:
            offsets = np.asarray(self.offsets, dtype=np.float32)
            check_shape("offsets", offsets, (None, 4))
        X, y = validate_data(self, X, y, dtype=np.float32, accept_sparse=False, ensure_all_finite=True)
        check_classification_targets(y)
        if offsets is not None and X.shape[1] != len(offsets):
            raise ValueError(
                f"X: expected one column per pool offset ({len(offsets)}), got {X.shape[1]} columns"
            )
        forest = self._make_forest(X.shape[1])
        forest.fit(X, y)
        self.forest_ = forest
        self.classes_ = forest.classes_
        self.offsets_ = offsets
        self.part_layout_ = is_part_ids(forest.classes_)
        self.columns_, _ = table_columns(forest.classes_)
        self.tables_ = tables_from_trees(forest.estimators_, forest.classes_, offsets, self.leaf_dtype)
        return self

    def _leaf_mean(self, X) -> np.ndarray:
        check_is_fitted(self)
        X = validate_data(self, X, dtype=np.float32, accept_sparse=False, ensure_all_finite=True, reset=False)
        t = self.tables_
        n = len(X)
        node = np.broadcast_to(t.roots.astype(np.int64), (n, t.n_trees)).copy()
        rows = np.arange(n)[:, None]
        for _ in range(t.depth):
            f = X[rows, np.maximum(t.feature[node], 0)]
            node = t.left[node].astype(np.int64) + (f > t.threshold[node])
        return t.values[t.leaf[node]].astype(np.float32).mean(axis=1, dtype=np.float32)

    def part_proba(self, X) -> np.ndarray:
        """(n, 24) float32 mean leaf distribution; column k is part k + 1.

        The fixed 24-part output (zero for parts never seen in training) that
        the ONNX export must match; uses the stored (possibly float16) leaf
        values. Only for forests trained on part ids.

        Parameters
        ----------
        X : (n, F) float32, pool features
        """
        check_is_fitted(self)
        if not self.part_layout_:
            raise ValueError(f"part_proba: the forest was trained on labels {self.classes_!r}, not part ids 1..24")
        return self._leaf_mean(X)

    def predict_proba(self, X) -> np.ndarray:
        """(n, c) float32 class probabilities, columns in the order of ``classes_``.

        For the shipped model (trained on all 24 parts) this is the same
        array as :meth:`part_proba`.

        Parameters
        ----------
        X : (n, F) float32, pool features
        """
        p = self._leaf_mean(X)
        if p.shape[1] == len(self.columns_) and np.array_equal(self.columns_, np.arange(p.shape[1])):
            return p
        return p[:, self.columns_]

    def predict(self, X) -> np.ndarray:
        """(n,) the most probable class: uint8 part ids 1..24 for a part forest."""
        best = np.argmax(self.predict_proba(X), axis=1)  # checks the fit first
        labels = self.classes_[best]
        return labels.astype(np.uint8) if self.part_layout_ else labels

    def proba_from_depth(self, depth: np.ndarray, pixels: np.ndarray) -> np.ndarray:
        """(n, 24) float32 probabilities computed straight from a depth image.

        Evaluates only the features on each pixel's path (what the ONNX graph
        does) rather than the whole pool.

        Parameters
        ----------
        depth : (h, w) float32, metres
        pixels : (n, 2) int64, (row, col)
        """
        check_is_fitted(self)
        if self.offsets_ is None or not self.part_layout_:
            raise ValueError("proba_from_depth: needs a forest fitted with a feature pool on part ids 1..24")
        return tables_proba(self.tables_, depth, pixels)


def tables_proba(tables: ForestTables, depth: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """numpy twin of the ONNX graph: (n, 24) float32 probabilities.

    Parameters
    ----------
    tables : ForestTables
    depth : (h, w) float32, metres
    pixels : (n, 2) int64, (row, col)
    """
    pixels = np.asarray(pixels)
    d = features.pixel_depth(depth, pixels)
    padded = features.padded_background(depth)
    t = tables
    n = len(pixels)
    node = np.broadcast_to(t.roots.astype(np.int64), (n, t.n_trees)).copy()
    for _ in range(t.depth):
        f = features.probe_values(padded, pixels, d, t.offsets[node])
        node = t.left[node].astype(np.int64) + (f > t.threshold[node])
    return t.values[t.leaf[node]].astype(np.float32).mean(axis=1, dtype=np.float32)
