"""The compiled traversal (forest.compiled) against onnxruntime running the same file's graph."""

import json

import numpy as np
import onnx
import pytest

from depthskel.camera import KINECT_V1
from depthskel.errors import DataError
from forest import classifier, compiled, features, testdata
from runtime.classify import DEFAULT_MODEL

pytestmark = pytest.mark.skipif(not compiled.available(), reason="numba is not installed")


@pytest.fixture(scope="module")
def toy_models(tmp_path_factory):
    """The toy forest exported with float16 leaves (the default) and with float32 leaves."""
    folder = tmp_path_factory.mktemp("models")
    out = {}
    for dtype in ("float16", "float32"):
        f, m = testdata.toy_forest(images=12, n_trees=3, max_depth=6)
        if dtype == "float32":
            from forest import model as fmodel
            from forest import onnx_export

            tables = fmodel.tables_from_trees(f.forest_.estimators_, f.forest_.classes_, f.offsets_, "float32")
            m = onnx_export.build_model(tables, f.offsets_, {"training_view": json.dumps(testdata.TOY_VIEW)})
        path = folder / f"toy_{dtype}.onnx"
        path.write_bytes(m.SerializeToString())
        out[dtype] = (f, path)
    return out


def awkward_image(rng) -> tuple[np.ndarray, np.ndarray]:
    """A Kinect-size body cut by the border, with holes, NaN and foreground on the first row and last column;
    every pixel queried (background ones too)."""
    d, _ = testdata.toy_image(KINECT_V1, 2.4, 300.0, rng, hole_fraction=0.1)
    d[0, :] = 1.0
    d[:, -1] = 3.0
    d[100:104, 200:204] = np.nan
    pixels = np.argwhere(np.ones_like(d, dtype=bool))[::3].astype(np.int64)
    return d, pixels


@pytest.mark.parametrize("dtype", ["float16", "float32"])
def test_compiled_leaves_and_labels_equal_onnxruntime(toy_models, dtype):
    f, path = toy_models[dtype]
    rng = np.random.default_rng(3)
    d, pixels = awkward_image(rng)
    ort = classifier.PartClassifier(path, threads=1, backend="onnxruntime")
    fast = classifier.PartClassifier(path, threads=2, backend="compiled")
    assert fast.backend == "compiled" and ort.backend == "onnxruntime"
    labels_a, probs_a = ort.predict(d, pixels)
    labels_b, probs_b = fast.predict(d, pixels)
    assert probs_b.dtype == np.float32 and labels_b.dtype == np.uint8
    assert np.abs(probs_a - probs_b).max() < 1e-6  # the tree mean summed in another order
    top2 = np.sort(probs_a, axis=1)[:, -2:]
    clear = top2[:, 1] - top2[:, 0] > 1e-5
    assert clear.mean() > 0.5 and np.array_equal(labels_a[clear], labels_b[clear])
    # and the numpy model, the trainer's own traversal (its tables are the float16 ones)
    ref = f.part_proba(features.depth_features(d, pixels[:2000], f.offsets_))
    assert np.abs(probs_b[:2000] - ref).max() < (1e-5 if dtype == "float16" else 2e-3)


def test_shipped_model_votes_equal_onnxruntime_one_and_two_threads():
    if not DEFAULT_MODEL.is_file():
        pytest.skip("no shipped model")
    rng = np.random.default_rng(8)
    d, _ = testdata.toy_image(KINECT_V1, 2.6, 40.0, rng, hole_fraction=0.05)
    pixels = np.argwhere(d[::2, ::2] > 0).astype(np.int64) * 2
    assert len(pixels) > 2 * compiled.MIN_PIXELS_PER_THREAD  # the two-thread split is exercised
    ort = classifier.PartClassifier(DEFAULT_MODEL, threads=1, backend="onnxruntime")
    for threads in (1, 2):
        fast = classifier.PartClassifier(DEFAULT_MODEL, threads=threads, backend="compiled")
        for mirrored in (False, True):
            la, pa, va = ort.predict_votes(d, pixels, mirrored=mirrored)
            lb, pb, vb = fast.predict_votes(d, pixels, mirrored=mirrored)
            assert np.abs(pa - pb).max() < 1e-6
            assert (la == lb).mean() > 0.999  # only exact ties of the tree mean may differ
            for name in ("offsets", "weights", "joints"):
                a, b = getattr(va, name), getattr(vb, name)
                assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b), name


def test_auto_falls_back_and_compiled_names_the_file(tmp_path, toy_models):
    _, path = toy_models["float16"]
    model = onnx.load(str(path))
    for init in model.graph.initializer:
        if init.name == "node_offsets":  # offsets off the 1/16 pixel-metre grid: not a table it can pack
            arr = onnx.numpy_helper.to_array(init) + np.float32(0.01)
            init.CopyFrom(onnx.numpy_helper.from_array(arr, "node_offsets"))
    odd = tmp_path / "odd_offsets.onnx"
    odd.write_bytes(model.SerializeToString())
    assert classifier.PartClassifier(odd, backend="auto").backend == "onnxruntime"
    with pytest.raises(DataError, match="odd_offsets.onnx.*sixteenths"):
        classifier.PartClassifier(odd, backend="compiled")
    with pytest.raises(ValueError, match="key 'backend' is 'gpu'; expected one of auto, compiled, onnxruntime"):
        classifier.PartClassifier(path, backend="gpu")


def test_empty_and_single_pixel_queries(toy_models):
    _, path = toy_models["float16"]
    fast = classifier.PartClassifier(path, threads=2, backend="compiled")
    d = np.full((48, 64), 2.0, np.float32)
    labels, probs = fast.predict(d, np.zeros((0, 2), np.int64))
    assert labels.shape == (0,) and probs.shape == (0, 24)
    labels, probs = fast.predict(d, np.array([[47, 63]], np.int64))
    assert labels.shape == (1,) and abs(float(probs.sum()) - 1.0) < 1e-3
