"""Forest tables: thresholds, renumbering, agreement with scikit-learn; pixel sampling."""

import numpy as np
import pytest

from forest import features, model, sampling


def test_float32_threshold_agrees_with_float64_comparison():
    rng = np.random.default_rng(0)
    t64 = rng.normal(0, 1, 2000)
    x = np.concatenate([t64.astype(np.float32), np.nextafter(t64.astype(np.float32), np.float32(np.inf)),
                        np.nextafter(t64.astype(np.float32), np.float32(-np.inf))])
    t32 = model.float32_at_most(np.tile(t64, 3))
    assert t32.dtype == np.float32
    assert np.array_equal(x.astype(np.float64) <= np.tile(t64, 3), x <= t32)


def fitted(leaf_dtype, seed=1):
    rng = np.random.default_rng(seed)
    off = features.draw_offsets(12, 50.0, 0.2, rng)
    X = rng.normal(0, 1, (3000, 12)).astype(np.float32)
    y = np.where(X[:, 0] + 0.3 * X[:, 1] > 0, 5, 9) + (X[:, 2] > 1)  # parts 5, 6, 9, 10
    f = model.PartForest(offsets=off, n_trees=3, max_depth=6, max_features=4, min_samples_leaf=3,
                         leaf_dtype=leaf_dtype, random_state=seed).fit(np.asfortranarray(X), y)
    return f, X


@pytest.mark.parametrize("learner", ["extra", "random"])
def test_tables_reproduce_sklearn_probabilities(learner):
    rng = np.random.default_rng(2)
    off = features.draw_offsets(8, 50.0, 0.2, rng)
    X = rng.normal(0, 1, (2000, 8)).astype(np.float32)
    y = 1 + (X[:, 0] > 0) * 2 + (X[:, 3] > 0.5)
    f = model.PartForest(offsets=off, learner=learner, n_trees=2, max_depth=5, max_features=3,
                         leaf_dtype="float32", random_state=0).fit(X, y)
    assert list(f.classes_) == [1, 2, 3, 4]
    ours = f.predict_proba(X)
    theirs = f.forest_.predict_proba(X)
    assert ours.shape == (2000, 4)  # one column per class, in the order of classes_
    assert np.abs(ours - theirs).max() < 1e-6
    parts = f.part_proba(X)  # the fixed 24-part layout the ONNX export reproduces
    assert parts.shape == (2000, 24)
    assert np.array_equal(parts[:, f.classes_ - 1], ours)
    missing = np.setdiff1d(np.arange(24), f.classes_ - 1)
    assert np.all(parts[:, missing] == 0)
    assert np.array_equal(f.predict(X), f.classes_[np.argmax(theirs, axis=1)])


def test_children_are_adjacent_and_leaves_point_to_themselves():
    f, _ = fitted("float16")
    t = f.tables_
    leaf = t.feature < 0
    assert np.array_equal(t.left[leaf], np.flatnonzero(leaf))
    assert np.all(np.isinf(t.threshold[leaf]))
    internal = np.flatnonzero(~leaf)
    assert np.all(t.left[internal] > internal)  # breadth first: children come later
    assert np.allclose(t.values.astype(np.float32).sum(axis=1), 1.0, atol=1e-2)
    assert t.values.dtype == np.float16


def test_float16_leaves_stay_close_to_sklearn():
    f, X = fitted("float16")
    assert np.abs(f.predict_proba(X) - f.forest_.predict_proba(X)).max() < 2e-3


def test_fit_rejects_bad_labels_and_shapes():
    off = np.zeros((3, 4), np.float32)
    with pytest.raises(ValueError, match="Unknown label type"):
        model.PartForest(offsets=off).fit(np.zeros((5, 3), np.float32), np.linspace(0, 1, 5))
    with pytest.raises(ValueError, match="X"):
        model.PartForest(offsets=off).fit(np.zeros((5, 4), np.float32), np.ones(5, int))
    with pytest.raises(ValueError, match="learner"):
        model.PartForest(offsets=off, learner="gbm").fit(np.zeros((5, 3), np.float32), np.ones(5, int))


def test_balanced_sampling_feeds_small_parts():
    labels = np.zeros((40, 40), np.uint8)
    labels[:, :25] = 5  # 1000 px of chest
    labels[:, 25:27] = 12  # 80 px of hand
    units = np.where(labels > 0, 2000, 0).astype(np.uint16)
    rng = np.random.default_rng()
    uniform = sampling.sample_pixels(labels, units, 200, 0.0, rng)
    balanced = sampling.sample_pixels(labels, units, 200, 1.0, rng)
    assert len(uniform) == len(balanced) == 200
    hands_u = (labels[uniform[:, 0], uniform[:, 1]] == 12).sum()  # expected 200 * 80 / 1080 = 15
    hands_b = (labels[balanced[:, 0], balanced[:, 1]] == 12).sum()  # about half of 200, at most 80
    assert hands_u < 35 and hands_b > 55
    assert len(np.unique(balanced[:, 0] * 40 + balanced[:, 1])) == 200  # without replacement
    assert np.all(labels[balanced[:, 0], balanced[:, 1]] > 0)
    few = sampling.sample_pixels(labels, units, 5000, 0.5, rng)
    assert len(few) == 1080
