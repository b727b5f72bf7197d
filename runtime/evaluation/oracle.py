"""A ground-truth part classifier: an analysis and test tool, not part of the runtime.

:class:`OracleClassifier` has the runtime's classifier interface
(:class:`runtime.classify.PartClassifierLike`) but labels pixels with the
ground-truth part of the body surface they show: each requested pixel is
back-projected with the pose of the view it belongs to, and takes the part of
the nearest labelled point of the true posed bodies (``synth.record``'s
``PosedBody`` meshes: face centres with their face parts). Running the
pipeline with it measures the error floor of everything downstream of
classification (frontalization, virtual view, joint extraction), independent
of the forest.

The classifier contract carries no camera pose, so the oracle must be told
the view and the frame: :func:`attach` wraps a :class:`runtime.tracker.Tracker`
instance so that before each classification the oracle learns the virtual
camera pose the tracker chose (``runtime.frontalize.frontalize`` on the same
inputs, the function the tracker itself calls) and, on each ``process``,
the frame's bodies; ``single-raw`` trackers classify the reference camera's
raw image, whose pose is the camera's. :func:`oracle_tracker` builds such a
tracker for a recording written by ``synth record``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from depthskel.camera import Intrinsics, points_from_pixels, transform_points
from depthskel.errors import DataError, check_shape
from depthskel.parts import N_PARTS

DEFAULT_TRAINING_VIEW = {
    "distance_m": 3.13,
    "camera_height_m": 1.72,
    "pitch_deg": 12.9,
    "intrinsics": {"fx": 525.0, "fy": 525.0, "cx": 319.5, "cy": 239.5, "width": 640, "height": 480},
}
"""The training view of the forests made by ``forest train`` on ``synth generate``'s
default views (medians read from a trained model's metadata), used when none is given."""

FAR_DISTANCE = 0.1
"""metres: a pixel farther than this from every true body surface (floor or
clutter left in the view) is still given its nearest part, but with a flat
probability; :attr:`OracleClassifier.last_distances` lets analyses count them."""

CONFIDENT_PROB = 1.0
"""Probability of the true part for pixels on a body surface."""


class OracleClassifier:
    """Labels pixels with the ground-truth part of the nearest true body surface point.

    Parameters
    ----------
    intrinsics : Intrinsics
        Of the images :meth:`predict` is given (the virtual camera's).
    training_view : dict, optional
        Returned as :attr:`training_view` so the tracker places its virtual
        camera as for the real forest (default :data:`DEFAULT_TRAINING_VIEW`).

    Attributes
    ----------
    world_from_view : (4, 4) float64 or None
        Pose of the camera of the next :meth:`predict` image; set by
        :meth:`set_view`, which the tracker calls before classifying.
    last_distances : (n,) float64, metres
        Distance of each pixel of the last :meth:`predict` to the surface
        point that labelled it (a check that the pose was right).
    """

    def __init__(self, intrinsics: Intrinsics, training_view: dict | None = None):
        self.intrinsics = intrinsics
        self.training_view = dict(training_view or DEFAULT_TRAINING_VIEW)
        self.world_from_view: np.ndarray | None = None
        self.last_distances = np.zeros(0)
        self._tree: cKDTree | None = None
        self._parts = np.zeros(0, np.uint8)

    def set_view(self, world_from_view: np.ndarray, intrinsics: Intrinsics | None = None) -> None:
        """Where the next image is seen from (called by runtime.classify.classify_pixels)."""
        self.world_from_view = np.asarray(world_from_view, dtype=np.float64)
        if intrinsics is not None:
            self.intrinsics = intrinsics

    def set_bodies(self, bodies) -> None:
        """The true posed bodies of the current frame (objects with vertices, faces, face_parts)."""
        centres, parts = [], []
        for b in bodies:
            v = np.asarray(b.vertices, dtype=np.float64)
            f = np.asarray(b.faces, dtype=np.int64)
            centres.append(v[f].mean(axis=1))
            parts.append(np.asarray(b.face_parts, dtype=np.uint8))
        if not centres:
            self._tree, self._parts = None, np.zeros(0, np.uint8)
            return
        self._tree = cKDTree(np.concatenate(centres))
        self._parts = np.concatenate(parts)

    def predict(self, depth: np.ndarray, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ground-truth labels of pixels of a depth image seen from :attr:`world_from_view`.

        Parameters
        ----------
        depth : (h, w) float32, metres, 0 = none
        pixels : (n, 2) int64, (row, col)

        Returns
        -------
        labels : (n,) uint8, part ids 1..24
        probs : (n, 24) float32, one-hot on body surfaces, flat beyond :data:`FAR_DISTANCE`
        """
        check_shape("depth", depth, (None, None))
        check_shape("pixels", pixels, (None, 2))
        if self._tree is None or self.world_from_view is None:
            raise DataError(
                "oracle: predict before set_bodies and set_view "
                "(runtime.evaluation.oracle.attach and the tracker call them)"
            )
        cam = points_from_pixels(depth, pixels, self.intrinsics)
        dist, idx = self._tree.query(transform_points(self.world_from_view, cam))
        labels = self._parts[idx]
        probs = np.full((len(pixels), N_PARTS), 1.0 / N_PARTS, np.float32)
        near = dist <= FAR_DISTANCE
        probs[near] = (1.0 - CONFIDENT_PROB) / (N_PARTS - 1)
        probs[np.nonzero(near)[0], labels[near].astype(np.int64) - 1] = CONFIDENT_PROB
        self.last_distances = dist
        return labels.astype(np.uint8), probs


def attach(tracker, oracle: OracleClassifier, bodies_of_frame) -> None:
    """Make ``tracker`` (a :class:`runtime.tracker.Tracker` using ``oracle``) give it each frame's bodies.

    Wraps this one instance's ``process`` so that the oracle gets
    ``bodies_of_frame(frame_index)`` before the frame; the view poses reach
    it through :meth:`OracleClassifier.set_view`, which the tracker calls.
    """
    if tracker.classifier is not oracle:
        raise ValueError("attach: the tracker does not use this oracle as its classifier")
    process = tracker.process

    def process_with_bodies(depth_by_camera, frame_index, time):
        oracle.set_bodies(bodies_of_frame(frame_index))
        return process(depth_by_camera, frame_index, time)

    tracker.process = process_with_bodies


class SceneBodies:
    """The true posed bodies of each frame of a ``synth record`` recording (posed once per frame, cached).

    Parameters
    ----------
    recording : path of the recording folder (its ``config.toml`` rebuilds the scene)
    """

    def __init__(self, recording: str | Path):
        from depthskel import config as dconfig
        from synth.record import CONFIG_FILE, RecordConfig, build_scene

        path = Path(recording) / CONFIG_FILE
        if not path.is_file():
            raise DataError(f"{recording}: no {CONFIG_FILE}; the oracle needs a recording written by synth record")
        self.config = dconfig.load(RecordConfig, path)
        self.scene = build_scene(self.config)
        self._frame, self._bodies = None, []

    def __call__(self, frame: int) -> list:
        if frame != self._frame:
            self._frame, self._bodies = frame, self.scene.bodies(frame)
        return self._bodies


def oracle_tracker(rig, recording: str | Path, config=None, method: str = "multi-fused",
                   training_view: dict | None = None):
    """A tracker of ``runtime.evaluation.methods.make(method)`` whose classifier is the oracle of ``recording``.

    Parameters
    ----------
    rig : Rig, the recording's rig (``depthskel.rig.Recording(recording).rig``)
    recording : path of a ``synth record`` recording
    config : RuntimeConfig, optional
    method : str, one of ``runtime.evaluation.methods.METHODS``
    training_view : dict, optional (default :data:`DEFAULT_TRAINING_VIEW`)

    Returns
    -------
    Tracker, with ``.classifier`` the :class:`OracleClassifier`
    """
    import dataclasses

    from runtime.config import RuntimeConfig
    from runtime.evaluation import methods

    config = config or RuntimeConfig()
    # the labels are exact: averaging them over neighbours would only blur the parts' boundaries
    config = dataclasses.replace(config, classify=dataclasses.replace(config.classify, smooth_radius_m=0.0))
    oracle = OracleClassifier(rig.reference_camera.intrinsics, training_view)
    tracker = methods.make(method, rig, oracle, config)
    attach(tracker, oracle, SceneBodies(recording))
    return tracker
