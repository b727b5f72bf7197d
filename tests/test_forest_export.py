"""ONNX export: parity with the Python model, metadata, and rejection of foreign files."""


import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper

from depthskel.errors import DataError
from forest import classifier, features, onnx_export, testdata


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    f, m = testdata.toy_forest(images=12, n_trees=3, max_depth=4)
    path = tmp_path_factory.mktemp("model") / "toy.onnx"
    path.write_bytes(m.SerializeToString())
    return f, path, testdata.TOY_VIEW


def test_onnx_matches_python_on_borders_holes_and_background(trained):
    f, path, _ = trained
    clf = classifier.PartClassifier(path, threads=1)
    rng = np.random.default_rng(9)
    intr = testdata.TINY
    d, lab = testdata.toy_image(intr, 2.2, 8.0, rng, hole_fraction=0.1)  # body cut by the left border
    d[0, :] = 1.0  # foreground on the top row
    d[:, -1] = 3.0  # and the last column
    pixels = np.argwhere(np.ones_like(d, dtype=bool)).astype(np.int64)  # every pixel, holes included
    probs = clf.predict_proba(d, pixels)
    ref = f.part_proba(features.depth_features(d, pixels, f.offsets_))
    assert probs.shape == (len(pixels), 24) and probs.dtype == np.float32
    assert np.abs(probs - ref).max() < 1e-5
    assert np.abs(f.proba_from_depth(d, pixels) - ref).max() == 0
    labels, probs2 = clf.predict(d, pixels)
    assert labels.dtype == np.uint8 and labels.min() >= 1 and labels.max() <= 24
    top2 = np.sort(ref, axis=1)[:, -2:]
    clear = top2[:, 1] - top2[:, 0] > 1e-5
    assert np.array_equal(labels[clear], (np.argmax(ref, axis=1) + 1)[clear])
    assert np.array_equal(probs2, probs)


def test_onnx_matches_python_at_kinect_resolution(trained):
    f, path, _ = trained
    clf = classifier.PartClassifier(path)
    rng = np.random.default_rng(1)
    from depthskel.camera import KINECT_V1

    d, _ = testdata.toy_image(KINECT_V1, 2.5, 320.0, rng)
    pixels = np.argwhere(d > 0).astype(np.int64)
    ref = f.part_proba(features.depth_features(d, pixels, f.offsets_))
    assert np.abs(clf.predict_proba(d, pixels) - ref).max() < 1e-5
    full = classifier.classify_image(clf, d)
    assert full.shape == d.shape and full.dtype == np.uint8
    assert np.all(full[d == 0] == 0) and np.all(full[d > 0] >= 1)


def test_graph_uses_standard_ops_only(trained):
    _, path, _ = trained
    m = onnx.load(str(path))
    assert {o.domain for o in m.opset_import} == {""}
    assert all(n.domain == "" for n in m.graph.node)
    onnx.checker.check_model(m)


def test_metadata_round_trips(trained):
    f, path, view = trained
    clf = classifier.PartClassifier(path)
    meta = clf.metadata
    assert meta["format"] == onnx_export.FORMAT
    assert clf.training_view == view
    assert meta["labels"]["1"] == "head" and meta["labels"]["24"] == "foot_right"
    assert np.array_equal(np.asarray(meta["offsets"], np.float32), f.offsets_)
    assert float(meta["background_depth"]) == 10.0
    assert "floor" in meta["probe_rule"]


def test_foreign_files_are_rejected_naming_the_file(tmp_path):
    missing = tmp_path / "none.onnx"
    with pytest.raises(DataError, match="none.onnx"):
        classifier.PartClassifier(missing)
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"\x00not a model at all" * 10)
    with pytest.raises(DataError, match="junk.onnx"):
        classifier.PartClassifier(junk)
    node = helper.make_node("Identity", ["x"], ["y"])
    g = helper.make_graph([node], "g", [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1])],
                          [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1])])
    other = tmp_path / "other.onnx"
    onnx.save(helper.make_model(g), str(other))
    with pytest.raises(DataError, match="other.onnx.*not a depthskel forest"):
        classifier.PartClassifier(other)


def test_pixels_outside_the_image_are_an_error(trained):
    _, path, _ = trained
    clf = classifier.PartClassifier(path)
    with pytest.raises(ValueError, match="inside"):
        clf.predict_proba(np.ones((120, 160), np.float32), np.array([[120, 0]]))


def test_strided_classification_fills_every_foreground_pixel(trained):
    _, path, _ = trained
    clf = classifier.PartClassifier(path)
    rng = np.random.default_rng(2)
    d, _ = testdata.toy_image(testdata.TINY, 2.0, 80.0, rng, hole_fraction=0.2)
    full = classifier.classify_image(clf, d)
    fast = classifier.classify_image(clf, d, stride=2)
    fg = d > 0
    assert np.all(fast[~fg] == 0) and np.all(fast[fg] >= 1)
    grid = np.zeros_like(fg)
    grid[::2, ::2] = True
    assert np.array_equal(fast[fg & grid], full[fg & grid])  # grid pixels are classified themselves
    assert (fast[fg] == full[fg]).mean() > 0.7  # neighbours mostly share the part
