"""Front or back: does a person seen by one camera face it?

With every camera on one side of a person, the runtime's two facing candidates render one view and its mirror
image (``runtime.frontalize.candidates_mirror_each_other``), so the part forest cannot tell them apart. The
camera's own depth of the person still can be told: a chest, a belly, knees that bend backwards and toes seen
from the front are not the back of the same body mirrored. This module is a small classifier of that.

- :func:`crop_features`: a person's depth on a camera's pixel grid -> (:data:`N_FEATURES`,) relative depths of a
  :data:`GRID_ROWS` x :data:`GRID_COLS` grid over the person's box (the runtime and training call the same
  function);
- :func:`training_set`: the features of rendered images (``synth generate`` datasets), every image also mirrored
  left-right (a mirrored front is a front), label "faces the camera" = |yaw| < 90 deg;
- :func:`fit`: scikit-learn's ``HistGradientBoostingClassifier`` on them, both classes weighted alike;
- :func:`export_onnx`: the boosted trees as one ONNX ``ai.onnx.ml`` ``TreeEnsembleRegressor`` and a ``Sigmoid``
  (input ``features`` (n, N_FEATURES) float32, output ``p_front`` (n, 1) float32);
- :class:`FrontBackClassifier`: loads the file (onnxruntime), ``p_front(features)``.

``forest train-frontback`` and ``forest make-model`` (``[frontback]``) make ``models/frontback.onnx``; FOREST.md
has the measurements.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

GRID_ROWS, GRID_COLS = 48, 24
"""Rows and columns of the grid a person's box is resampled to (the box is about twice as tall as wide)."""
N_FEATURES = GRID_ROWS * GRID_COLS
"""Length of a feature vector."""
RELATIVE_DEPTH_CLIP_M = 0.4
"""metres: depths are taken relative to the person's median and clipped to +- this (the body's own relief)."""
EMPTY_CELL_VALUE = RELATIVE_DEPTH_CLIP_M
"""Value of a grid cell with (almost) no person pixel: as far back as the clip allows."""
MIN_COVERAGE = 0.05
"""A cell needs this share of person pixels to carry their mean depth."""
MIN_PIXELS = 60
"""Fewest person pixels a crop is made of (fewer: no features)."""
FORMAT = "depthskel-frontback/1"
"""Value of the ``format`` metadata key of the files this module writes."""


def crop_features(pixels: np.ndarray, depth_m: np.ndarray, stride: int) -> np.ndarray | None:
    """The classifier's input from a person's pixels in one camera.

    Parameters
    ----------
    pixels : (k, 2) int64, (row, col) in the camera image
        The person's pixels, on a grid of ``stride`` (every pixel: 1).
    depth_m : (k,) float, metres
        Their depth (camera z).
    stride : int
        Pixel spacing of that grid.

    Returns
    -------
    (N_FEATURES,) float32, metres, or None
        Depth relative to the person's median depth, clipped to +-:data:`RELATIVE_DEPTH_CLIP_M`, averaged over
        each cell of a :data:`GRID_ROWS` x :data:`GRID_COLS` grid on the pixels' box; None with fewer than
        :data:`MIN_PIXELS` pixels.
    """
    import cv2

    pixels = np.asarray(pixels)
    depth_m = np.asarray(depth_m, dtype=np.float64)
    if pixels.ndim != 2 or pixels.shape[1] != 2 or depth_m.shape != (len(pixels),):
        raise ValueError(f"pixels, depth_m: expected shapes (k, 2) and (k,), got {pixels.shape} and {depth_m.shape}")
    if stride < 1:
        raise ValueError(f"stride: {stride}; expected an integer >= 1")
    if len(pixels) < MIN_PIXELS:
        return None
    r = (pixels[:, 0] - pixels[:, 0].min()) // stride
    c = (pixels[:, 1] - pixels[:, 1].min()) // stride
    rel = np.clip(depth_m - np.median(depth_m), -RELATIVE_DEPTH_CLIP_M, RELATIVE_DEPTH_CLIP_M)
    img = np.zeros((int(r.max()) + 1, int(c.max()) + 1), np.float32)
    mask = np.zeros_like(img)
    img[r, c] = rel
    mask[r, c] = 1.0
    total = cv2.resize(img, (GRID_COLS, GRID_ROWS), interpolation=cv2.INTER_AREA)
    cover = cv2.resize(mask, (GRID_COLS, GRID_ROWS), interpolation=cv2.INTER_AREA)
    out = np.where(cover > MIN_COVERAGE, total / np.maximum(cover, 1e-6), EMPTY_CELL_VALUE)
    return out.astype(np.float32).ravel()


def mirrored(features: np.ndarray) -> np.ndarray:
    """(..., N_FEATURES) features of the left-right mirrored crop."""
    f = np.asarray(features)
    return f.reshape(f.shape[:-1] + (GRID_ROWS, GRID_COLS))[..., ::-1].reshape(f.shape)


def image_features(units: np.ndarray, labels: np.ndarray, intr, stride: int, world_from_camera: np.ndarray,
                   floor_cut_m: float) -> np.ndarray | None:
    """:func:`crop_features` of one rendered image, its person sampled as the runtime samples a camera.

    Parameters
    ----------
    units : (h, w) uint16, depth units; labels : (h, w) uint8, part ids (0 background)
    intr : depthskel.camera.Intrinsics, the image's camera (its ``depth_scale`` converts the units)
    stride : int, the runtime's cloud stride for that camera (``runtime.cloud.camera_stride``)
    world_from_camera : (4, 4) float64, OpenCV camera to world
    floor_cut_m : float, metres: person points this close to the floor are left out, as the runtime's floor cut does
    """
    from depthskel.camera import points_from_pixels, transform_points
    from forest import sampling

    fg = sampling.foreground(labels, units)
    grid = np.zeros_like(fg)
    grid[::stride, ::stride] = True
    pixels = np.argwhere(fg & grid)
    if len(pixels) < MIN_PIXELS:
        return None
    # float64 metres, not the runtime's float32 (sampling.depth_metres): the shipped classifier was trained so
    cam = points_from_pixels(units.astype(np.float64) * intr.depth_scale, pixels, intr)
    keep = transform_points(world_from_camera, cam)[:, 2] >= floor_cut_m
    return crop_features(pixels[keep], cam[keep, 2], stride)


def training_set(folders, front_keep: float = 1.0, seed: int = 0, progress: bool = True, mirror: bool = True,
                 cloud=None, floor_cut_m: float | None = None):
    """Features and labels of the images of ``folders``, each image also mirrored (with ``mirror``).

    Parameters
    ----------
    folders : list of path-like, ``synth generate`` datasets
    front_keep : float
        Share of the front views (|yaw| < 90 deg) kept, at random (training sets are mostly frontal; all the
        back views are kept).
    seed : int, of that draw
    mirror : bool
        Also each crop mirrored left-right (training); without, the crops as seen (evaluation).
    cloud : runtime.config.CloudConfig, optional
        The runtime's sampling of a camera (``runtime.cloud.camera_stride``); default the runtime's.
    floor_cut_m : float, metres, optional
        The runtime's floor clearance (default ``DetectConfig.floor_clearance``).

    Returns
    -------
    X : (n, N_FEATURES) float32; faces_camera : (n,) bool; abs_yaw_deg : (n,) float32
    """
    from depthskel.camera import Intrinsics
    from depthskel.progress import bar
    from forest import sampling
    from runtime.cloud import camera_stride
    from runtime.config import CloudConfig, DetectConfig

    cloud = cloud if cloud is not None else CloudConfig()
    floor_cut_m = DetectConfig().floor_clearance if floor_cut_m is None else floor_cut_m
    rng = np.random.default_rng(seed)
    datasets = sampling.open_datasets([Path(f) for f in folders])
    X, y, yaw = [], [], []
    with bar(total=sum(ds.n_images for ds in datasets), desc="front/back features", unit="img",
             disable=not progress) as pbar:
        for ds in datasets:
            for _p, a in ds.iter_shards():
                h, w = a["depth"].shape[1:]
                for i in range(len(a["depth"])):
                    pbar.update(1)
                    ay = abs(float(a["yaw_deg"][i]))
                    if ay < 90.0 and rng.random() >= front_keep:
                        continue
                    fx, fy, cx, cy = (float(v) for v in a["intrinsics"][i])
                    intr = Intrinsics(w, h, fx, fy, cx, cy, ds.depth_scale)
                    f = image_features(a["depth"][i], a["labels"][i], intr, camera_stride(cloud, intr),
                                       a["world_from_camera"][i], floor_cut_m)
                    if f is None:
                        continue
                    for g in (f, mirrored(f)) if mirror else (f,):
                        X.append(g)
                        y.append(ay < 90.0)
                        yaw.append(ay)
    if not X:
        raise ValueError(f"front/back training set: no image of {', '.join(map(str, folders))} shows a person")
    return np.array(X, np.float32), np.array(y), np.array(yaw, np.float32)


def fit(X: np.ndarray, faces_camera: np.ndarray, max_iter: int = 400, learning_rate: float = 0.1,
        random_state: int = 0):
    """A ``HistGradientBoostingClassifier`` of "faces the camera", both classes weighted alike."""
    from sklearn.ensemble import HistGradientBoostingClassifier

    X = np.asarray(X, np.float32)
    y = np.asarray(faces_camera, bool)
    if X.ndim != 2 or X.shape[1] != N_FEATURES or len(y) != len(X):
        raise ValueError(f"X, faces_camera: expected shapes (n, {N_FEATURES}) and (n,), got {X.shape} and {y.shape}")
    if y.all() or not y.any():
        raise ValueError("faces_camera: both classes are needed (front and back views)")
    w = np.where(y, 0.5 / y.mean(), 0.5 / (1.0 - y.mean()))
    clf = HistGradientBoostingClassifier(max_iter=max_iter, learning_rate=learning_rate, random_state=random_state,
                                         early_stopping=False)
    return clf.fit(X, y, sample_weight=w)


def export_onnx(clf, path: str | os.PathLike, metadata: dict | None = None) -> Path:
    """Write a fitted binary ``HistGradientBoostingClassifier`` as ONNX (see the module doc); atomic."""
    import onnx
    from onnx import TensorProto, helper

    from depthskel.io import atomic_write_bytes

    if list(clf.classes_) != [False, True]:
        raise ValueError(f"clf: expected classes [False, True], got {list(clf.classes_)}")
    attrs = {k: [] for k in ("nodes_treeids", "nodes_nodeids", "nodes_featureids", "nodes_values", "nodes_modes",
                             "nodes_truenodeids", "nodes_falsenodeids", "target_treeids", "target_nodeids",
                             "target_ids", "target_weights")}
    for t, (predictor,) in enumerate(clf._predictors):
        for n, node in enumerate(predictor.nodes):
            attrs["nodes_treeids"].append(t)
            attrs["nodes_nodeids"].append(n)
            leaf = bool(node["is_leaf"])
            attrs["nodes_featureids"].append(0 if leaf else int(node["feature_idx"]))
            # x <= threshold goes left in scikit-learn; float32 keeps the comparison of float32 features exact
            attrs["nodes_values"].append(0.0 if leaf else float(np.float32(node["num_threshold"])))
            attrs["nodes_modes"].append("LEAF" if leaf else "BRANCH_LEQ")
            attrs["nodes_truenodeids"].append(0 if leaf else int(node["left"]))
            attrs["nodes_falsenodeids"].append(0 if leaf else int(node["right"]))
            if leaf:
                attrs["target_treeids"].append(t)
                attrs["target_nodeids"].append(n)
                attrs["target_ids"].append(0)
                attrs["target_weights"].append(float(node["value"]))
    # the logistic as an operator of its own: onnxruntime's regressor leaves post_transform LOGISTIC unapplied
    trees = helper.make_node("TreeEnsembleRegressor", ["features"], ["raw"], domain="ai.onnx.ml", n_targets=1,
                             aggregate_function="SUM", post_transform="NONE",
                             base_values=[float(np.ravel(clf._baseline_prediction)[0])], **attrs)
    sigmoid = helper.make_node("Sigmoid", ["raw"], ["p_front"])
    graph = helper.make_graph([trees, sigmoid], "frontback",
                              [helper.make_tensor_value_info("features", TensorProto.FLOAT, ["n", N_FEATURES])],
                              [helper.make_tensor_value_info("p_front", TensorProto.FLOAT, ["n", 1])])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17), helper.make_opsetid("ai.onnx.ml", 3)],
                              producer_name="depthskel")
    meta = {"format": FORMAT, "grid": [GRID_ROWS, GRID_COLS], "relative_depth_clip_m": RELATIVE_DEPTH_CLIP_M,
            **(metadata or {})}
    for k, v in meta.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = k, v if k == "format" else json.dumps(v)
    onnx.checker.check_model(model)
    path = Path(path)
    atomic_write_bytes(path, model.SerializeToString())
    return path


class FrontBackClassifier:
    """A ``models/frontback.onnx`` file, run by onnxruntime.

    Parameters
    ----------
    path : str or PathLike
    threads : int, onnxruntime intra-op threads
    """

    def __init__(self, path: str | os.PathLike, threads: int = 1):
        from depthskel.errors import ConfigError
        from forest.classifier import cpu_session

        self.path = Path(path)
        if not self.path.is_file():
            raise ConfigError(f"{self.path}: front/back model not found")
        try:
            self._session = cpu_session(self.path, threads)
        except Exception as exc:  # onnxruntime raises its own types for unreadable files
            raise ConfigError(f"{self.path}: not a readable ONNX model ({exc})") from None
        props = self._session.get_modelmeta().custom_metadata_map
        if props.get("format") != FORMAT:
            raise ConfigError(f"{self.path}: metadata format {props.get('format')!r}; expected {FORMAT!r} "
                              "(a file of forest train-frontback)")
        self.metadata = {k: v if k == "format" else json.loads(v) for k, v in props.items()}

    def p_front(self, features: np.ndarray) -> np.ndarray:
        """(n,) float64: probability that each crop's person faces the camera.

        Parameters
        ----------
        features : (n, N_FEATURES) float32 (:func:`crop_features`)
        """
        X = np.ascontiguousarray(features, dtype=np.float32)
        if X.ndim != 2 or X.shape[1] != N_FEATURES:
            raise ValueError(f"features: expected shape (n, {N_FEATURES}), got {X.shape}")
        return self._session.run(["p_front"], {"features": X})[0][:, 0].astype(np.float64)


def load_frontback(path: str | os.PathLike, threads: int = 1) -> FrontBackClassifier:
    """A :class:`FrontBackClassifier` from ``path``: the shipped file for a repository-relative path such as the
    default ``models/frontback.onnx``, else the path as given."""
    from depthskel.resources import shipped

    p = Path(path)
    if not p.is_absolute() and not p.exists() and shipped(str(p)).exists():
        p = shipped(str(p))
    return FrontBackClassifier(p, threads=threads)


def main(data, out: str | os.PathLike, config=None, progress: bool = True, frontal_data=()) -> dict:
    """``forest train-frontback``: features of ``data`` (datasets of every yaw, all their images) and of
    ``frontal_data`` (mostly frontal datasets: their back views and ``config.train_front_keep`` of their front
    views), fit, write ``out`` (ONNX) and ``out`` with ``.report.json`` (the config, the datasets, the training
    accuracy); the report."""
    import time

    from depthskel import config as dsconfig
    from depthskel.dataset import Dataset
    from depthskel.io import atomic_write_json
    from depthskel.progress import summary
    from forest.config import FrontBackConfig
    from runtime.config import CloudConfig, DetectConfig

    config = config if config is not None else FrontBackConfig()
    cloud, detect = CloudConfig(), DetectConfig()
    start = time.perf_counter()
    X, y, _ = training_set(data, progress=progress, cloud=cloud, floor_cut_m=detect.floor_clearance)
    if frontal_data:
        X2, y2, _ = training_set(frontal_data, front_keep=config.train_front_keep, seed=config.random_state,
                                 progress=progress, cloud=cloud, floor_cut_m=detect.floor_clearance)
        X, y = np.vstack([X, X2]), np.concatenate([y, y2])
    clf = fit(X, y, max_iter=config.max_iter, learning_rate=config.learning_rate,
              random_state=config.random_state)
    seconds = time.perf_counter() - start
    out = Path(out)
    meta = {"datasets": [Dataset(Path(d)).fingerprint() for d in list(data) + list(frontal_data)],
            "crops": int(len(X)),
            "pixel_stride": cloud.pixel_stride, "stride_focal_px": cloud.stride_focal_px,
            "floor_cut_m": detect.floor_clearance}
    export_onnx(clf, out, metadata=meta)
    report = {"model": str(out), "config": dsconfig.to_dict(config), **meta, "front_share": float(y.mean()),
              "train_accuracy": float(np.mean((FrontBackClassifier(out).p_front(X) >= 0.5) == y)),
              "seconds": round(seconds, 1)}
    atomic_write_json(out.with_suffix(".report.json"), report)
    summary(f"forest train-frontback: {out} from {len(X)} crops in {seconds:.0f} s; training accuracy "
            f"{report['train_accuracy']:.3f}")
    return report


def evaluate(model: str | os.PathLike, data) -> dict:
    """Accuracy of a front/back model on datasets (every image, not mirrored), overall and by |yaw| bin."""
    X, y, yaw = training_set(data, progress=False, mirror=False)  # the crops as seen
    right = (FrontBackClassifier(model).p_front(X) >= 0.5) == y
    by_yaw = []
    for lo, hi in ((0, 30), (30, 60), (60, 90), (90, 120), (120, 150), (150, 181)):
        k = (yaw >= lo) & (yaw < hi)
        by_yaw.append({"bin": f"{lo}-{min(hi, 180)}", "images": int(k.sum()),
                       "accuracy": float(right[k].mean()) if k.any() else None})
    return {"images": int(len(y)), "accuracy": float(right.mean()), "by_abs_yaw": by_yaw}
