"""The front/back classifier of one camera's depth of a person (forest/frontback.py)."""

from __future__ import annotations

import numpy as np
import pytest

from depthskel.errors import ConfigError
from forest import frontback
from forest.frontback import GRID_COLS, GRID_ROWS, N_FEATURES, FrontBackClassifier, crop_features, mirrored


def _person_pixels(stride=3, lean_m=0.0):
    """A 0.5 m x 1.7 m slab 3 m from a Kinect-v1-like camera (fx 525), its top ``lean_m`` nearer than its feet."""
    rows, cols = np.mgrid[90:390:stride, 270:370:stride]
    depth = 3.0 - lean_m * (390 - rows) / 300.0
    return np.stack([rows.ravel(), cols.ravel()], axis=1), depth.ravel()


def test_crop_features_are_depths_relative_to_the_median_on_the_grid():
    pixels, depth = _person_pixels(lean_m=0.2)
    f = crop_features(pixels, depth, 3)
    assert f.shape == (N_FEATURES,) and f.dtype == np.float32
    grid = f.reshape(GRID_ROWS, GRID_COLS)
    # the slab fills the box: the top row is ~0.1 m nearer than the median, the bottom ~0.1 m farther
    assert grid[0].mean() == pytest.approx(-0.1, abs=0.01) and grid[-1].mean() == pytest.approx(0.1, abs=0.01)
    assert np.allclose(grid, grid[:, :1], atol=1e-6)  # no change across a row
    # the same person sampled every pixel gives the same grid (the stride is undone)
    dense = crop_features(*_person_pixels(stride=1, lean_m=0.2), 1)
    np.testing.assert_allclose(dense, f, atol=0.01)
    # mirroring reverses the columns only
    np.testing.assert_array_equal(mirrored(f).reshape(GRID_ROWS, GRID_COLS), grid[:, ::-1])


def test_crop_features_reject_bad_shapes_and_tiny_crops():
    pixels, depth = _person_pixels()
    assert crop_features(pixels[: frontback.MIN_PIXELS - 1], depth[: frontback.MIN_PIXELS - 1], 3) is None
    with pytest.raises(ValueError, match=r"expected shapes \(k, 2\) and \(k,\)"):
        crop_features(pixels, depth[:-1], 3)
    with pytest.raises(ValueError, match="stride"):
        crop_features(pixels, depth, 0)


def test_the_onnx_export_scores_as_scikit_learn(tmp_path):
    # a rule the trees can learn: "faces the camera" when the upper half of the crop is nearer than the lower
    rng = np.random.default_rng(0)
    X = rng.normal(0.0, 0.1, size=(600, N_FEATURES)).astype(np.float32)
    y = X[:, : N_FEATURES // 2].mean(axis=1) < X[:, N_FEATURES // 2:].mean(axis=1)
    clf = frontback.fit(X, y, max_iter=15, random_state=3)
    path = frontback.export_onnx(clf, tmp_path / "fb.onnx", metadata={"note": "test"})
    model = FrontBackClassifier(path)
    np.testing.assert_allclose(model.p_front(X), clf.predict_proba(X)[:, 1], atol=1e-5)
    assert model.metadata["note"] == "test" and model.metadata["grid"] == [GRID_ROWS, GRID_COLS]
    with pytest.raises(ValueError, match=f"expected shape \\(n, {N_FEATURES}\\)"):
        model.p_front(X[:, :10])


def test_fit_and_load_say_what_is_wrong(tmp_path):
    X = np.zeros((10, N_FEATURES), np.float32)
    with pytest.raises(ValueError, match="both classes"):
        frontback.fit(X, np.ones(10, bool))
    with pytest.raises(ValueError, match="expected shapes"):
        frontback.fit(X[:, :5], np.ones(10, bool))
    with pytest.raises(ConfigError, match="not found"):
        FrontBackClassifier(tmp_path / "missing.onnx")
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    with pytest.raises(ConfigError, match="not a readable ONNX model"):
        FrontBackClassifier(tmp_path / "junk.onnx")


def test_the_shipped_classifier_tells_front_from_back_on_new_bodies(tmp_path):
    """The shipped models/frontback.onnx on 24 procedural bodies of a seed no training set uses, every yaw, sampled
    as the runtime samples a Kinect-v1-like camera: right on most of the views from the front or the back."""
    from depthskel.config import load
    from runtime.config import RuntimeConfig
    from synth import generate

    cfg = load(generate.SynthConfig, None, {"views.frontal_fraction": 0.0, "output.shard_size": 24})
    generate.main(cfg, tmp_path / "views", images=24, seed=777_777, workers=1)
    model = load(RuntimeConfig, None).frontalize.frontback_model
    result = frontback.evaluate(frontback.load_frontback(model).path, [tmp_path / "views"])
    bins = {b["bin"]: b for b in result["by_abs_yaw"]}
    ends = [bins[k] for k in ("0-30", "150-180") if bins[k]["images"]]
    right = sum(b["accuracy"] * b["images"] for b in ends) / sum(b["images"] for b in ends)
    assert right >= 0.7 and result["accuracy"] >= 0.55, result  # a constant answer scores 4 / 9 at the ends
