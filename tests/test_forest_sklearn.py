"""PartForest keeps the scikit-learn estimator contract.

``parametrize_with_checks`` runs every scikit-learn estimator check on two
configurations. The exceptions are by design and listed with their reason;
``xfail_strict`` makes a listed check that starts passing fail the suite,
so the list cannot go stale.
"""

import numpy as np
import pytest
import scipy.sparse
from sklearn.exceptions import NotFittedError
from sklearn.utils.estimator_checks import parametrize_with_checks

from forest import features, model

# Small trees on one core: the checks fit a few hundred times.
SMALL = dict(n_trees=3, max_depth=8, max_features=4, min_samples_leaf=1, n_jobs=1, random_state=0)

BY_DESIGN = {
    "float16": {
        "check_classifiers_train": (
            "leaf distributions stored as float16 (the shipped model's size halves): a row of "
            "predict_proba sums to 1 within 1e-4, not the 1e-6 the check asks; the ONNX model "
            "outputs the same float16 values, so predict_proba is not renormalised"
        ),
    },
    "float32": {},
}


def expected_failures(estimator):
    return BY_DESIGN[estimator.leaf_dtype]


@parametrize_with_checks(
    [model.PartForest(leaf_dtype="float32", **SMALL), model.PartForest(leaf_dtype="float16", **SMALL)],
    expected_failed_checks=expected_failures,
    xfail_strict=True,
)
def test_sklearn_estimator_checks(estimator, check):
    check(estimator)


def pool_data(n=600, n_features=6, seed=3):
    rng = np.random.default_rng(seed)
    off = features.draw_offsets(n_features, 50.0, 0.2, rng)
    X = rng.normal(0, 0.2, (n, n_features)).astype(np.float32)  # depth differences, metres
    y = np.where(X[:, 0] > 0, 1, 12) + (X[:, 1] > 0.1)  # head, neck, hand_left, elbow_right
    return off, X, y


def test_predict_before_fit_is_not_fitted_error():
    off, X, _ = pool_data()
    f = model.PartForest(offsets=off)
    for method in (f.predict, f.predict_proba, f.part_proba):
        with pytest.raises(NotFittedError):
            method(X)
    with pytest.raises(NotFittedError):
        f.proba_from_depth(np.full((48, 64), 2.0, np.float32), np.array([[10, 10]]))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_features_are_refused(bad):
    off, X, y = pool_data()
    X_bad = X.copy()
    X_bad[17, 2] = bad
    with pytest.raises(ValueError, match="NaN|infinity"):
        model.PartForest(offsets=off, n_jobs=1).fit(X_bad, y)
    f = model.PartForest(offsets=off, n_jobs=1, random_state=0).fit(X, y)
    with pytest.raises(ValueError, match="NaN|infinity"):
        f.predict(X_bad)


def test_sparse_features_are_refused():
    off, X, y = pool_data()
    with pytest.raises(TypeError, match="[Ss]parse"):
        model.PartForest(offsets=off, n_jobs=1).fit(scipy.sparse.csr_matrix(X), y)
    f = model.PartForest(offsets=off, n_jobs=1, random_state=0).fit(X, y)
    with pytest.raises(TypeError, match="[Ss]parse"):
        f.predict_proba(scipy.sparse.csr_matrix(X))


def test_columns_follow_classes_and_part_layout_is_fixed():
    off, X, y = pool_data()
    f = model.PartForest(offsets=off, n_jobs=1, random_state=0, min_samples_leaf=5).fit(X, y)
    assert list(f.classes_) == [1, 2, 12, 13]
    assert f.part_layout_
    p = f.predict_proba(X)
    assert p.shape == (len(X), 4)
    parts = f.part_proba(X)
    assert parts.shape == (len(X), 24)
    assert np.array_equal(parts[:, [0, 1, 11, 12]], p)
    assert parts[:, [2, 3, 4, 10, 13, 23]].max() == 0
    assert f.predict(X).dtype == np.uint8
    assert np.array_equal(f.predict(X), f.classes_[np.argmax(p, axis=1)])
    assert (f.predict(X) == y).mean() > 0.95  # two thresholds separate the four labels


def test_labels_that_are_not_parts_get_their_own_columns():
    off, X, y = pool_data()
    names = np.array(["head", "neck", "hand", "elbow"])[np.searchsorted([1, 2, 12, 13], y)]
    f = model.PartForest(offsets=off, n_jobs=1, random_state=0).fit(X, names)
    assert not f.part_layout_
    assert list(f.classes_) == ["elbow", "hand", "head", "neck"]
    assert f.tables_.values.shape[1] == 4
    assert set(f.predict(X)) <= set(names)
    with pytest.raises(ValueError, match="part ids"):
        f.part_proba(X)


def test_random_state_decides_the_trees():
    off, X, y = pool_data(n=2000)
    kw = dict(offsets=off, learner="extra", n_jobs=1, max_depth=10, max_features=2, min_samples_leaf=2)
    a = model.PartForest(random_state=7, **kw).fit(X, y).tables_
    b = model.PartForest(random_state=7, **kw).fit(X, y).tables_
    c = model.PartForest(random_state=8, **kw).fit(X, y).tables_
    assert np.array_equal(a.threshold, b.threshold) and np.array_equal(a.values, b.values)
    assert not (a.threshold.shape == c.threshold.shape and np.array_equal(a.threshold, c.threshold))


def test_wrong_number_of_features_is_refused():
    off, X, y = pool_data()
    with pytest.raises(ValueError, match="one column per pool offset"):
        model.PartForest(offsets=off[:4], n_jobs=1).fit(X, y)
    f = model.PartForest(offsets=off, n_jobs=1, random_state=0).fit(X, y)
    with pytest.raises(ValueError, match="6 features"):
        f.predict(X[:, :5])


def test_max_features_above_the_pool_means_the_whole_pool():
    off, X, y = pool_data()
    f = model.PartForest(offsets=off, n_jobs=1, random_state=0, max_features=100).fit(X, y)
    assert f.forest_.max_features == 6
