"""Stage 6: per-pixel body-part classification through the forest.

The pipeline takes any object with the :class:`PartClassifierLike` interface
(the ONNX forest of ``forest.classifier.PartClassifier``, or a hand-made one
in tests), so that stages can be tested without a trained model.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from depthskel.camera import Intrinsics
from depthskel.errors import DataError, check_shape
from depthskel.resources import shipped
from depthskel.parts import N_PARTS

DEFAULT_MODEL = shipped("models/forest.onnx")
"""The shipped forest (the checkout's, or the installed package's), used when no model is named."""


@runtime_checkable
class PartClassifierLike(Protocol):
    """What the runtime needs of a per-pixel part classifier."""

    training_view: dict
    """dict(distance_m, camera_height_m, pitch_deg, intrinsics={fx, fy, cx, cy, width, height})."""

    def predict(self, depth: np.ndarray, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Labels (n,) uint8 in 1..24 and probabilities (n, 24) float32 of the given (row, col) pixels."""
        ...


def load_classifier(path: str | Path | None = None, threads: int = 1) -> PartClassifierLike:
    """Open the ONNX forest at ``path`` (default :data:`DEFAULT_MODEL`).

    Raises
    ------
    DataError
        The file is missing or is not a forest model this runtime can use.
    """
    path = Path(path) if path else DEFAULT_MODEL
    if not path.is_file():
        raise DataError(f"{path}: model file not found (train one with 'forest make-model' or pass --model)")
    try:
        from forest.classifier import PartClassifier
    except ImportError as exc:
        raise DataError(f"{path}: cannot load the forest package to read it ({exc})") from None
    try:
        clf = PartClassifier(str(path), threads=threads)
    except DataError:
        raise
    except Exception as exc:  # onnxruntime raises its own types for non-models
        raise DataError(f"{path}: not a forest ONNX model ({type(exc).__name__}: {exc})") from None
    check_training_view(clf.training_view, str(path))
    return clf


def check_training_view(view, where: str) -> None:
    """Raise DataError unless ``view`` has the keys the virtual camera needs."""
    if not isinstance(view, dict):
        raise DataError(f"{where}: training_view is {type(view).__name__}; expected a dict")
    for key in ("distance_m", "camera_height_m", "pitch_deg", "intrinsics"):
        if key not in view:
            raise DataError(f"{where}: training_view lacks key '{key}'")
    for key in ("fx", "fy", "cx", "cy", "width", "height"):
        if key not in view["intrinsics"]:
            raise DataError(f"{where}: training_view.intrinsics lacks key '{key}'")


def foreground_pixels(depth: np.ndarray, stride: int = 1) -> np.ndarray:
    """(row, col) of the valid pixels of a depth image on a stride grid.

    Parameters
    ----------
    depth : (h, w) float32, metres, 0 = no measurement
    stride : int
        Keep pixels whose row and column are multiples of ``stride``.

    Returns
    -------
    pixels : (n, 2) int64
    """
    check_shape("depth", depth, (None, None))
    valid = depth[::stride, ::stride] > 0
    rows, cols = np.nonzero(valid)
    return np.stack([rows * stride, cols * stride], axis=1).astype(np.int64)


def classify_pixels(
    classifier: PartClassifierLike,
    depth: np.ndarray,
    pixels: np.ndarray,
    world_from_view: np.ndarray | None = None,
    intrinsics: Intrinsics | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Run the classifier on some pixels, checking what it returns.

    A classifier that has ``set_view(world_from_view, intrinsics)`` is told
    where the image was seen from first (the ground-truth oracle of
    :mod:`runtime.evaluation.oracle` needs it; the forest does not).

    Parameters
    ----------
    classifier : PartClassifierLike
    depth : (h, w) float32, metres, 0 = no measurement
    pixels : (n, 2) int64, (row, col)
    world_from_view : (4, 4) float64, optional
        Pose of the (real or virtual) camera of ``depth``.
    intrinsics : Intrinsics, optional
        Its intrinsics.

    Returns
    -------
    labels : (n,) uint8, part ids 1..24
    probs : (n, 24) float32, probability of each part
    """
    check_shape("pixels", pixels, (None, 2))
    set_view = getattr(classifier, "set_view", None)
    if set_view is not None and world_from_view is not None:
        set_view(world_from_view, intrinsics)
    if len(pixels) == 0:
        return np.zeros(0, np.uint8), np.zeros((0, N_PARTS), np.float32)
    labels, probs = classifier.predict(np.ascontiguousarray(depth, dtype=np.float32), pixels)
    labels = np.asarray(labels)
    probs = np.asarray(probs, dtype=np.float32)
    if labels.shape != (len(pixels),) or probs.shape != (len(pixels), N_PARTS):
        raise DataError(
            f"classifier: predict returned labels {labels.shape} and probs {probs.shape}; "
            f"expected ({len(pixels)},) and ({len(pixels)}, {N_PARTS})"
        )
    return labels.astype(np.uint8), probs
