"""Stage 6: per-pixel body-part classification through the forest.

The pipeline takes any object with the :class:`PartClassifierLike` interface
(the ONNX forest of ``forest.classifier.PartClassifier``, or a hand-made one
in tests), so that stages can be tested without a trained model.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from depthskel.camera import Intrinsics, is_reflection
from depthskel.errors import DataError, bad_value, check_shape
from depthskel.parts import N_PARTS
from depthskel.resources import shipped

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


def load_classifier(path: str | Path | None = None, threads: int = 1, backend: str = "auto") -> PartClassifierLike:
    """Open the ONNX forest at ``path`` (default :data:`DEFAULT_MODEL`).

    ``threads`` and ``backend`` are :class:`forest.classifier.PartClassifier`'s
    (``classify.threads`` and ``classify.backend`` of the runtime config).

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
        clf = PartClassifier(str(path), threads=threads, backend=backend)
    except DataError:
        raise
    except Exception as exc:  # onnxruntime raises its own types for non-models
        raise DataError(f"{path}: not a forest ONNX model ({type(exc).__name__}: {exc})") from None
    check_training_view(clf.training_view, str(path))
    session = getattr(clf, "_session", None)  # the onnxruntime session PartClassifier opened
    if session is not None:
        check_graph(_signature(session.get_inputs()), _signature(session.get_outputs()), str(path))
    check_runs(clf, str(path))
    return clf


GRAPH_INPUTS = (("depth", "tensor(float)", (None, None)), ("pixels", "tensor(int64)", (None, 2)))
"""Inputs of our forest graphs (forest/onnx_export.py), in order: name, type, shape (None: any size, symbolic)."""

GRAPH_OUTPUTS = (("probabilities", "tensor(float)", (None, N_PARTS)), ("label", "tensor(uint8)", (None,)))
"""Outputs of our forest graphs, in the order ``PartClassifier`` reads them."""

VOTE_OUTPUTS = (("vote_offsets", "tensor(float)", 4), ("vote_weights", "tensor(float)", 3),
                ("vote_joints", "tensor(int32)", 3))
"""Optional further outputs of a forest with offset joint votes (forest/votes.py): name, type, rank."""

MIRROR_VOTE_OUTPUTS = tuple((f"mirror_{name}", kind, rank) for name, kind, rank in VOTE_OUTPUTS)
"""Optional outputs after :data:`VOTE_OUTPUTS`: the votes of mirrored back views."""


def _signature(args) -> list[tuple[str, str, tuple]]:
    """(name, type, shape) of onnxruntime NodeArgs; symbolic dimensions become their names (str)."""
    return [(a.name, a.type, tuple(a.shape) if a.shape is not None else None) for a in args]


def _shape_text(shape) -> str:
    return "(" + ", ".join("any" if d is None else str(d) for d in shape) + ")"


def check_graph(inputs: list[tuple], outputs: list[tuple], where: str) -> None:
    """Raise DataError unless a graph's inputs and outputs are those of our forest models.

    Metadata can be copied onto any graph; the runtime feeds ``depth`` (h, w)
    float32 of any size and ``pixels`` (n, 2) int64, and reads
    ``probabilities`` (n, 24) float32 then ``label`` (n,) uint8, so those
    names, types, ranks and fixed sizes are what a model must have. A
    dimension given as None in :data:`GRAPH_INPUTS` must be symbolic (a
    graph fixed to one image size cannot take the virtual views).

    Parameters
    ----------
    inputs, outputs : list of (name, type, shape)
        As onnxruntime reports them: type like ``"tensor(float)"``, shape a
        tuple of int (fixed) or str/None (symbolic) dimensions.
    where : str, the model file (for messages)
    """
    extra = outputs[len(GRAPH_OUTPUTS):]
    if extra:
        allowed = [VOTE_OUTPUTS, VOTE_OUTPUTS + MIRROR_VOTE_OUTPUTS]
        want = next((a for a in allowed if [e[0] for e in extra] == [v[0] for v in a]), None)
        if want is None:
            raise DataError(bad_value(where, "graph outputs", [o[0] for o in outputs],
                                      f"{[w[0] for w in GRAPH_OUTPUTS]}, optionally followed by "
                                      f"{[v[0] for v in VOTE_OUTPUTS]} and then "
                                      f"{[v[0] for v in MIRROR_VOTE_OUTPUTS]} (not a depthskel forest graph)"))
        for (name, kind, shape), (_, want_kind, rank) in zip(extra, want, strict=True):
            if kind != want_kind or shape is None or len(shape) != rank:
                raise DataError(bad_value(where, f"graph output '{name}'", f"{kind} {shape}",
                                          f"{want_kind} of rank {rank}"))
        outputs = outputs[: len(GRAPH_OUTPUTS)]
    for role, got, want in (("inputs", inputs, GRAPH_INPUTS), ("outputs", outputs, GRAPH_OUTPUTS)):
        names = [g[0] for g in got]
        if names != [w[0] for w in want]:
            raise DataError(bad_value(where, f"graph {role}", names,
                                      f"{[w[0] for w in want]} (not a depthskel forest graph)"))
        for (name, kind, shape), (_, want_kind, want_shape) in zip(got, want, strict=True):
            expected = f"{want_kind} of shape {_shape_text(want_shape)}"
            ok = kind == want_kind and shape is not None and len(shape) == len(want_shape) and all(
                (isinstance(d, int) and d == w) if w is not None else not isinstance(d, int)
                for d, w in zip(shape, want_shape, strict=True))
            if not ok:
                raise DataError(bad_value(where, f"graph {role[:-1]} '{name}'", f"{kind} {shape}", expected))


SMOKE_DEPTH_M = 2.5
"""metres: depth of the test image a model must classify when it is loaded (a person's distance)."""

SMOKE_SIZE = 16
"""pixels: side of that test image."""

PROBABILITY_SUM_TOLERANCE = 1e-3
"""Each pixel's 24 probabilities must sum to 1 within this (float32 means of the trees' leaves)."""


def check_runs(classifier: PartClassifierLike, where: str) -> None:
    """Raise DataError unless ``classifier`` labels a small test image as a forest must.

    A 16 x 16 image at 2.5 m with a hole, 4 pixels: labels (4,) in 1..24 and
    probabilities (4, 24) in [0, 1] summing to 1. This catches a graph with
    our inputs and outputs whose operators fail or compute something else,
    before the first frame.
    """
    depth = np.full((SMOKE_SIZE, SMOKE_SIZE), SMOKE_DEPTH_M, np.float32)
    depth[: SMOKE_SIZE // 4, : SMOKE_SIZE // 4] = 0.0
    pixels = np.array([[0, 0], [SMOKE_SIZE // 2, SMOKE_SIZE // 2], [SMOKE_SIZE - 1, 0],
                       [SMOKE_SIZE - 1, SMOKE_SIZE - 1]], np.int64)
    try:
        labels, probs = classifier.predict(depth, pixels)
        labels, probs = np.asarray(labels), np.asarray(probs, dtype=np.float64)
    except DataError:
        raise
    except Exception as exc:  # onnxruntime raises its own types for a graph that cannot run
        raise DataError(f"{where}: the model fails on a {SMOKE_SIZE}x{SMOKE_SIZE} test image "
                        f"({type(exc).__name__}: {str(exc)[:200]})") from None
    n = len(pixels)
    if labels.shape != (n,) or probs.shape != (n, N_PARTS):
        raise DataError(f"{where}: on a test image of {n} pixels the model returned labels {labels.shape} and "
                        f"probabilities {probs.shape}; expected ({n},) and ({n}, {N_PARTS})")
    sums = probs.sum(axis=1) if np.all(np.isfinite(probs)) else np.full(n, np.nan)
    if not (np.all((labels >= 1) & (labels <= N_PARTS)) and np.all((probs >= 0) & (probs <= 1))
            and np.all(np.abs(sums - 1.0) <= PROBABILITY_SUM_TOLERANCE)
            and np.all(labels == np.argmax(probs, axis=1) + 1)):
        raise DataError(f"{where}: on a test image the model returned labels {labels.tolist()} and probability "
                        f"sums {np.round(sums, 4).tolist()}; expected part ids 1..{N_PARTS}, each the most probable "
                        "part, and sums of 1")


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
    _tell_view(classifier, world_from_view, intrinsics)
    if len(pixels) == 0:
        return np.zeros(0, np.uint8), np.zeros((0, N_PARTS), np.float32)
    labels, probs = classifier.predict(np.ascontiguousarray(depth, dtype=np.float32), pixels)
    return _checked_outputs(labels, probs, len(pixels))


def _tell_view(classifier: PartClassifierLike, world_from_view, intrinsics) -> None:
    """Tell a classifier that has ``set_view`` where its next image was seen from."""
    set_view = getattr(classifier, "set_view", None)
    if set_view is not None and world_from_view is not None:
        set_view(world_from_view, intrinsics)


def _checked_outputs(labels, probs, n: int, votes=None) -> tuple:
    """A classifier's (labels, probs[, votes]) for ``n`` pixels as uint8 / float32, or DataError naming the
    shapes it returned and the ones expected."""
    labels, probs = np.asarray(labels), np.asarray(probs, dtype=np.float32)
    if votes is None:
        if labels.shape != (n,) or probs.shape != (n, N_PARTS):
            raise DataError(f"classifier: predict returned labels {labels.shape} and probs {probs.shape}; "
                            f"expected ({n},) and ({n}, {N_PARTS})")
        return labels.astype(np.uint8), probs
    if labels.shape != (n,) or probs.shape != (n, N_PARTS) or votes.offsets.shape[0] != n:
        raise DataError(f"classifier: predict_votes returned labels {labels.shape}, probs {probs.shape} and votes "
                        f"{votes.offsets.shape}; expected ({n},), ({n}, {N_PARTS}) and ({n}, T, K, 3)")
    return labels.astype(np.uint8), probs, votes


def classify_with_votes(
    classifier: PartClassifierLike,
    depth: np.ndarray,
    pixels: np.ndarray,
    world_from_view: np.ndarray | None = None,
    intrinsics: Intrinsics | None = None,
):
    """:func:`classify_pixels` plus the offset joint votes of a forest that has them.

    A view whose ``world_from_view`` is a reflection (a mirrored back view,
    :mod:`runtime.frontalize`) gets the model's mirrored back views' votes
    when it has them.

    Returns
    -------
    labels : (n,) uint8, probs : (n, 24) float32, as :func:`classify_pixels`
    votes : forest.classifier.Votes or None
        None for a classifier without votes (no ``predict_votes``, or a model
        made without them).
    """
    predict_votes = getattr(classifier, "predict_votes", None)
    if predict_votes is None or not getattr(classifier, "has_votes", False) or len(pixels) == 0:
        return (*classify_pixels(classifier, depth, pixels, world_from_view, intrinsics), None)
    check_shape("pixels", pixels, (None, 2))
    _tell_view(classifier, world_from_view, intrinsics)
    mirrored = world_from_view is not None and is_reflection(world_from_view)
    if mirrored and getattr(classifier, "has_mirror_votes", False):
        labels, probs, votes = predict_votes(np.ascontiguousarray(depth, dtype=np.float32), pixels, mirrored=True)
    else:
        labels, probs, votes = predict_votes(np.ascontiguousarray(depth, dtype=np.float32), pixels)
    return _checked_outputs(labels, probs, len(pixels), votes)
