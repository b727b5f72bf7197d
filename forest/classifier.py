"""Run an exported forest with onnxruntime: the runtime's per-pixel classifier.

Contract (the runtime codes against it)::

    PartClassifier(path, threads=1)
        .predict_proba(depth (h, w) float32 m, pixels (n, 2) int64) -> (n, 24) float32
        .predict(depth, pixels) -> (labels (n,) uint8 1..24, probs (n, 24) float32)
        .metadata -> dict, .training_view -> dict
    classify_image(classifier, depth) -> (h, w) uint8 labels
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from depthskel.errors import DataError, bad_value
from depthskel.parts import N_PARTS
from forest import compiled, features
from forest.onnx_export import FORMAT

BACKENDS = ("auto", "compiled", "onnxruntime")
"""Who walks the trees (:class:`PartClassifier`)."""

VOTE_OUTPUTS = ("vote_offsets", "vote_weights", "vote_joints")
MIRROR_VOTE_OUTPUTS = ("mirror_vote_offsets", "mirror_vote_weights", "mirror_vote_joints")
"""The votes for mirrored back views (forest/votes.py), when the model has them."""
"""Graph outputs of a forest with offset joint votes (forest/votes.py)."""


@dataclass
class Votes:
    """Offset joint votes of classified pixels (see :meth:`PartClassifier.predict_votes`)."""

    offsets: np.ndarray
    weights: np.ndarray
    joints: np.ndarray

JSON_KEYS = ("training_view", "labels", "offsets", "offset_columns", "report", "votes")
"""Metadata values stored as JSON text (parsed by :attr:`PartClassifier.metadata`)."""


def read_metadata(path: str | os.PathLike) -> dict:
    """metadata_props of a model file, checked to be one of ours, JSON values parsed."""
    import onnx

    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: model file not found")
    try:
        model = onnx.load(str(path), load_external_data=False)
    except Exception as exc:  # onnx raises DecodeError and others for non-ONNX bytes
        raise DataError(f"{path}: not an ONNX model ({type(exc).__name__})") from None
    return _parse_metadata({p.key: p.value for p in model.metadata_props}, path)


def _parse_metadata(props: dict, path) -> dict:
    if props.get("format") != FORMAT:
        raise DataError(
            f"{path}: not a depthskel forest model (metadata 'format' is {props.get('format')!r}; "
            f"expected '{FORMAT}'; make one with 'forest train')"
        )
    meta = dict(props)
    for key in JSON_KEYS:
        if key in meta:
            try:
                meta[key] = json.loads(meta[key])
            except json.JSONDecodeError:
                raise DataError(f"{path}: metadata '{key}' is not valid JSON") from None
    if "training_view" not in meta:
        raise DataError(f"{path}: metadata lacks 'training_view'")
    return meta


def cpu_session(path: str | os.PathLike, threads: int = 1):
    """An onnxruntime CPU session of the model file ``path`` on ``threads`` intra-op threads, quiet, its idle
    threads not spinning (onnxruntime's errors for unreadable files pass through)."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = int(threads)
    opts.inter_op_num_threads = 1
    # Idle worker threads would otherwise spin for a while after each run,
    # taking a core from whatever the caller does next (the next frame's
    # detection threads in the runtime).
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    opts.log_severity_level = 3
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


class PartClassifier:
    """Per-pixel body-part classifier backed by onnxruntime.

    Parameters
    ----------
    path : path of a ``.onnx`` model written by ``forest train``
    threads : int
        onnxruntime intra-op threads (1 for the real-time runtime; 0 = all cores), and the
        compiled traversal's (0: the machine's cores).
    backend : {"auto", "compiled", "onnxruntime"}
        Who walks the trees: ``onnxruntime`` runs the graph; ``compiled`` walks the same file's
        tables in numba (:mod:`forest.compiled`: same labels and votes, about three times faster);
        ``auto`` is ``compiled`` when numba is installed. The onnxruntime session is opened in every
        case (it checks the file and reads the metadata).

    Raises
    ------
    DataError
        Missing file, not ONNX, or an ONNX model that is not one of ours.
    """

    def __init__(self, path: str | os.PathLike, threads: int = 1, backend: str = "auto"):
        if backend not in BACKENDS:
            raise ValueError(bad_value("PartClassifier", "backend", backend, "one of " + ", ".join(BACKENDS)))

        self.path = Path(path)
        if not self.path.is_file():
            raise DataError(f"{self.path}: model file not found")
        try:
            self._session = cpu_session(self.path, threads)
        except Exception as exc:  # onnxruntime raises its own errors for non-ONNX bytes
            raise DataError(f"{self.path}: not an ONNX model ({type(exc).__name__})") from None
        # the metadata from the session: parsing the file a second time with onnx cost ~40 ms
        self.metadata = _parse_metadata(dict(self._session.get_modelmeta().custom_metadata_map), self.path)
        outputs = {o.name for o in self._session.get_outputs()}
        self.has_votes = "vote_offsets" in outputs
        self.has_mirror_votes = "mirror_vote_offsets" in outputs
        self._compiled = None
        if backend == "compiled" or (backend == "auto" and compiled.available()):
            try:
                if "depth" not in self.metadata:
                    raise DataError(f"{self.path}: metadata lacks 'depth' (the graph's levels)")
                self._compiled = compiled.CompiledForest(self.path, int(self.metadata["depth"]),
                                                         int(threads) or (os.cpu_count() or 1))
            except DataError:
                if backend == "compiled":
                    raise
                # auto: a graph this traversal does not know is still run by onnxruntime
        self.backend = "compiled" if self._compiled is not None else "onnxruntime"

    @property
    def training_view(self) -> dict:
        """Median distance_m, camera_height_m, pitch_deg and the intrinsics of the training images."""
        return self.metadata["training_view"]

    def predict_proba(self, depth: np.ndarray, pixels: np.ndarray) -> np.ndarray:
        """Part probabilities of pixels.

        Parameters
        ----------
        depth : (h, w) float32, metres, 0 = no measurement
        pixels : (n, 2) int64, (row, col) inside the image

        Returns
        -------
        (n, 24) float32 : column k is part k + 1; rows sum to 1.
        """
        return self._run(depth, pixels)[0]

    def predict(self, depth: np.ndarray, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Most probable part of pixels.

        Returns
        -------
        labels : (n,) uint8, part ids 1..24
        probs : (n, 24) float32
        """
        probs, labels = self._run(depth, pixels)
        return labels.astype(np.uint8), probs

    def predict_votes(self, depth: np.ndarray, pixels: np.ndarray, mirrored: bool = False):
        """Most probable part of pixels and, when the model has them, their offset joint votes.

        ``mirrored``: the image is a mirrored back view (``runtime.frontalize``): its own tables' votes when
        the model has them (:attr:`has_mirror_votes`), else the ordinary ones.

        Returns
        -------
        labels : (n,) uint8, part ids 1..24
        probs : (n, 24) float32
        votes : Votes or None
            Per pixel, tree and vote: ``offsets`` (n, T, K, 3) float32 metres
            in the image's camera frame (joint minus the pixel's surface point),
            ``weights`` (n, T, K) float32 and ``joints`` (n, T, K) int32 joint
            indices (-1: none); None for a model without votes.
        """
        if not self.has_votes:
            labels, probs = self.predict(depth, pixels)
            return labels, probs, None
        out = self._run(depth, pixels, votes=True, mirrored=mirrored and self.has_mirror_votes)
        return out[1].astype(np.uint8), out[0], Votes(*out[2:])

    def _run(self, depth, pixels, votes: bool = False, mirrored: bool = False):
        depth = np.ascontiguousarray(depth, dtype=np.float32)
        if depth.ndim != 2:
            raise ValueError(f"depth: expected shape (h, w), got {depth.shape}")
        pixels = np.ascontiguousarray(pixels, dtype=np.int64).reshape(-1, 2)
        features.check_pixels(pixels, depth.shape)
        names = ["probabilities", "label"] + (list(MIRROR_VOTE_OUTPUTS if mirrored else VOTE_OUTPUTS) if votes else [])
        if len(pixels) == 0:
            empty = [np.zeros((0, N_PARTS), np.float32), np.zeros(0, np.uint8)]
            if votes:
                t = int(self.metadata.get("n_trees", 1))
                k = int(self.metadata["votes"]["mirror_per_leaf" if mirrored else "per_leaf"])
                empty += [np.zeros((0, t, k, 3), np.float32), np.zeros((0, t, k), np.float32),
                          np.zeros((0, t, k), np.int32)]
            return empty
        if self._compiled is not None:
            return self._compiled.run(depth, pixels, votes, mirrored)
        return self._session.run(names, {"depth": depth, "pixels": pixels})


def classify_image(classifier: PartClassifier, depth: np.ndarray, stride: int = 1) -> np.ndarray:
    """Label every pixel with depth > 0 (previews, and the fast path of the runtime).

    Parameters
    ----------
    classifier : PartClassifier
    depth : (h, w) float32, metres
    stride : int
        1 classifies every pixel. ``s > 1`` classifies the pixels on a grid of
        step ``s`` (s**2 times fewer) and gives every other foreground pixel
        the label of its grid pixel (the top-left corner of its s x s cell);
        foreground pixels whose grid pixel has no depth are classified
        themselves.

    Returns
    -------
    labels : (h, w) uint8, 0 where depth is not > 0, else part ids 1..24
    """
    depth = np.asarray(depth, dtype=np.float32)
    if depth.ndim != 2:
        raise ValueError(f"depth: expected shape (h, w), got {depth.shape}")
    if int(stride) < 1:
        raise ValueError(f"stride: expected an integer >= 1, got {stride!r}")
    stride = int(stride)
    out = np.zeros(depth.shape, dtype=np.uint8)
    with np.errstate(invalid="ignore"):
        fg = depth > 0
    todo = fg.copy()
    if stride > 1:
        grid = np.zeros_like(fg)
        grid[::stride, ::stride] = True
        pixels = np.argwhere(fg & grid).astype(np.int64)
        if len(pixels):
            out[pixels[:, 0], pixels[:, 1]] = classifier.predict(depth, pixels)[0]
        h, w = depth.shape
        cell = np.repeat(np.repeat(out[::stride, ::stride], stride, axis=0), stride, axis=1)[:h, :w]
        out = np.where(fg, cell, 0).astype(np.uint8)
        todo = fg & (out == 0)
    pixels = np.argwhere(todo).astype(np.int64)
    if len(pixels):
        out[pixels[:, 0], pixels[:, 1]] = classifier.predict(depth, pixels)[0]
    return out
