"""The 24-part forest: a scikit-learn forest over a pool of depth features,
flattened into node tables that numpy and the ONNX graph traverse alike.

:class:`PartForest` follows the scikit-learn estimator contract. ``fit``
trains ``ExtraTreesClassifier`` or ``RandomForestClassifier`` on features
computed with the pool ``offsets`` and turns the trees into
:class:`ForestTables`: one flat table of every node of every tree, numbered
so that a node's two children are adjacent (``right = left + 1``) and
leaves point to themselves. One traversal step is then
``node = left[node] + (feature > threshold)``, the same in numpy
(:meth:`PartForest.predict_proba`) and ONNX (:mod:`forest.onnx_export`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.ensemble import ExtraTreesClassifier, RandomForestClassifier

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
    values : (L, 24) float16 or float32
        Part distribution of each leaf (column k is part k + 1), sums to 1.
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


def tables_from_trees(
    trees, classes: np.ndarray, offsets: np.ndarray, leaf_dtype: str = "float16"
) -> ForestTables:
    """Flatten fitted scikit-learn trees into :class:`ForestTables`.

    Parameters
    ----------
    trees : list of fitted DecisionTreeClassifier
    classes : (c,) int, part ids 1..24 the forest was trained on
    offsets : (F, 4) float32, pixel-metres, the feature pool
    leaf_dtype : {"float16", "float32"}
    """
    offsets = np.asarray(offsets, dtype=np.float32)
    classes = np.asarray(classes).astype(np.int64)
    cols = classes - 1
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
        off[~is_leaf] = offsets[feat[~is_leaf]]
        thr = np.full(n, np.inf, dtype=np.float32)
        thr[~is_leaf] = float32_at_most(t.threshold[inv[~is_leaf]])
        left = np.arange(n, dtype=np.int64) + base
        left[~is_leaf] = new_id[t.children_left[inv[~is_leaf]]] + base
        leaf = np.zeros(n, dtype=np.int64)
        k = int(is_leaf.sum())
        leaf[is_leaf] = n_leaves + np.arange(k)
        vals = np.zeros((k, N_PARTS), dtype=np.float64)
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

    Parameters
    ----------
    offsets : (F, 4) float32, pixel-metres
        Feature pool; column j of the training matrix is the feature of offsets[j].
    learner : {"extra", "random"}
        ExtraTrees (random thresholds) or RandomForest (best thresholds).
    n_trees : int
    max_depth : int
    max_features : int or float
        Candidate features per split (count, or fraction of the pool).
    min_samples_leaf : int
    bootstrap : bool
    leaf_dtype : {"float16", "float32"}
        Storage of leaf distributions; predictions use the stored values.
    n_jobs : int
        joblib workers (-1: all cores; the active joblib backend decides where).
    random_state : int or None
    verbose : int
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

    def _make_forest(self):
        if self.learner not in LEARNERS:
            raise ValueError(f"learner: expected one of {LEARNERS}, got {self.learner!r}")
        if self.leaf_dtype not in LEAF_DTYPES:
            raise ValueError(f"leaf_dtype: expected one of {LEAF_DTYPES}, got {self.leaf_dtype!r}")
        cls = ExtraTreesClassifier if self.learner == "extra" else RandomForestClassifier
        return cls(
            n_estimators=self.n_trees,
            max_depth=self.max_depth,
            max_features=self.max_features,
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
            Features of the pool ``offsets`` (Fortran order avoids a copy).
        y : (n,) int, part ids 1..24
        """
        if self.offsets is None:
            raise ValueError("offsets: PartForest needs the feature pool it was computed with")
        offsets = np.asarray(self.offsets, dtype=np.float32)
        check_shape("offsets", offsets, (None, 4))
        X = np.asarray(X)
        check_shape("X", X, (None, len(offsets)))
        if X.dtype != np.float32:
            X = X.astype(np.float32)
        y = np.asarray(y)
        check_shape("y", y, (len(X),))
        if len(X) == 0:
            raise ValueError("X: no training samples")
        if y.min() < 1 or y.max() > N_PARTS:
            raise ValueError(f"y: part ids must lie in 1..{N_PARTS}, got {y.min()}..{y.max()}")
        forest = self._make_forest()
        forest.fit(X, y)
        self.forest_ = forest
        self.classes_ = forest.classes_
        self.offsets_ = offsets
        self.tables_ = tables_from_trees(forest.estimators_, forest.classes_, offsets, self.leaf_dtype)
        self.n_features_in_ = X.shape[1]
        return self

    def predict_proba(self, X) -> np.ndarray:
        """(n, 24) float32 mean leaf distribution; column k is part k + 1.

        Uses the stored (possibly float16) leaf values: this is the reference
        the ONNX export must match.

        Parameters
        ----------
        X : (n, F) float32, pool features
        """
        X = np.asarray(X, dtype=np.float32)
        check_shape("X", X, (None, self.n_features_in_))
        t = self.tables_
        n = len(X)
        node = np.broadcast_to(t.roots.astype(np.int64), (n, t.n_trees)).copy()
        rows = np.arange(n)[:, None]
        for _ in range(t.depth):
            f = X[rows, np.maximum(t.feature[node], 0)]
            node = t.left[node].astype(np.int64) + (f > t.threshold[node])
        return t.values[t.leaf[node]].astype(np.float32).mean(axis=1, dtype=np.float32)

    def predict(self, X) -> np.ndarray:
        """(n,) uint8 part ids 1..24 of the most probable part."""
        return (np.argmax(self.predict_proba(X), axis=1) + 1).astype(np.uint8)

    def proba_from_depth(self, depth: np.ndarray, pixels: np.ndarray) -> np.ndarray:
        """(n, 24) float32 probabilities computed straight from a depth image.

        Evaluates only the features on each pixel's path (what the ONNX graph
        does) rather than the whole pool.

        Parameters
        ----------
        depth : (h, w) float32, metres
        pixels : (n, 2) int64, (row, col)
        """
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
