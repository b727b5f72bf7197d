"""The ``multi-skeleton`` baseline: single-view skeletons fused at the skeleton level.

The paper compares its cloud-level fusion with systems that estimate a
skeleton in every camera on its own and then combine the skeletons
(its references [16, 17]: confidence-weighted combination of per-camera
joints). Depth skeletons cannot be triangulated (each camera already gives 3D
joints, with errors that are not rays), so this module combines them
directly in the world frame:

1. every camera runs the single-view chain (``runtime.evaluation.methods.per_camera``:
   detection, frontalization, virtual view, forest, joints) and gives its
   *untracked* skeletons of the frame (the raw joints of
   ``Tracker.last_views``, so that smoothing is applied once, after fusion);
2. per frame, the cameras' skeletons are associated on the floor plane
   (torso, else neck, else mean of the joints) camera after camera,
   reference first, with ``runtime.fuse.associate`` and a gate;
3. per joint, the estimates of a person's cameras are combined by
   :func:`fuse_joint_estimates`: estimates farther than ``outlier_m`` from the
   confidence-weighted median are dropped, the rest averaged with their
   confidences as weights;
4. the fused skeletons go through the same identity assignment and alpha-beta
   smoothing as every other method (``runtime.tracker.TrackSet``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from depthskel.config import load, option
from depthskel.rig import Rig
from depthskel.skeletons import Person
from runtime.classify import PartClassifierLike
from runtime.config import RuntimeConfig
from runtime.evaluation import methods
from runtime.evaluation.scoring import person_floor_position
from runtime.fuse import associate
from runtime.skeleton import MIN_ESTIMATE_CONFIDENCE, OUTLIER_M, fuse_joint_estimates
from runtime.timing import StageTimes
from runtime.tracker import Tracker, TrackSet

ASSOCIATION_GATE_M = 0.6
"""metres: farthest floor distance between two cameras' skeletons of one person
(the same gate as the cloud-level fusion; single-view skeletons sit a few cm
towards their camera)."""

@dataclass
class SkeletonFusionConfig:
    """Settings of the skeleton-level fusion baseline (``multi-skeleton``)."""

    gate_m: float = option(ASSOCIATION_GATE_M, "metres: farthest floor distance between cameras' skeletons "
                           "of one person", lo=0.05, hi=3.0)
    outlier_m: float = option(OUTLIER_M, "metres: estimates farther than this from the weighted median of "
                              "a joint are dropped", lo=0.01, hi=2.0)
    min_confidence: float = option(MIN_ESTIMATE_CONFIDENCE, "estimates with confidence at or below this are ignored",
                                   lo=0.0, hi=1.0)


@dataclass
class CameraSkeleton:
    """One camera's untracked skeleton of one person in one frame.

    Attributes
    ----------
    camera : str
    joints : (15, 3) float64, metres, world frame
    confidence : (15,) float64 in [0, 1]
    """

    camera: str
    joints: np.ndarray
    confidence: np.ndarray

    @property
    def floor_xy(self) -> np.ndarray:
        """(2,) float64, metres (what ``runtime.fuse.associate`` matches on)."""
        return person_floor_position(self.joints)


def fuse_frame(
    skeletons: dict[str, list[CameraSkeleton]], order: list[str], config: SkeletonFusionConfig
) -> list[tuple[np.ndarray, np.ndarray, list[str]]]:
    """Associate one frame's per-camera skeletons and fuse each person's.

    Parameters
    ----------
    skeletons : dict of camera name to list of CameraSkeleton
        Skeletons without any finite joint must already be left out.
    order : list of str
        Cameras in matching order, the reference first.
    config : SkeletonFusionConfig

    Returns
    -------
    list of (joints (15, 3) float64 metres world, confidence (15,) float64, cameras used)
    """
    out = []
    for group in associate(skeletons, [c for c in order if c in skeletons], config.gate_m):
        joints, conf = fuse_joint_estimates(np.stack([s.joints for s in group]),
                                            np.stack([s.confidence for s in group]),
                                            config.outlier_m, config.min_confidence)
        if np.isfinite(joints).all(axis=1).any():
            out.append((joints, conf, [s.camera for s in group]))
    return out


class SkeletonFusionTracker:
    """``multi-skeleton``: per-camera single-view skeletons, fused per joint, then tracked.

    Has the ``process`` interface of :class:`runtime.tracker.Tracker`, so the
    evaluation runs it like the other methods.

    Parameters
    ----------
    rig : Rig
    classifier : PartClassifierLike
    config : RuntimeConfig, optional
        Settings of the per-camera chains (``cameras`` selects them) and of
        the final tracking (``track``).
    fusion : SkeletonFusionConfig, optional
    trackers : dict of camera name to Tracker, optional
        The per-camera single-view trackers (default:
        ``runtime.evaluation.methods.per_camera(rig, classifier, config)``).

    Attributes
    ----------
    classifier : PartClassifierLike
        The one the per-camera chains were made with (as :class:`runtime.tracker.Tracker` keeps its own).
    times : StageTimes
        ``per_camera`` (all single-view chains), ``fuse`` and ``track`` ms per frame.
    last_fused : list of (joints, confidence, cameras)
        The fused, unsmoothed skeletons of the last frame.
    """

    def __init__(self, rig: Rig, classifier: PartClassifierLike, config: RuntimeConfig | None = None,
                 fusion: SkeletonFusionConfig | None = None, trackers: dict[str, Tracker] | None = None):
        self.config = config if config is not None else load(RuntimeConfig, None)
        self.classifier = classifier
        self.fusion = fusion if fusion is not None else SkeletonFusionConfig()
        self.per_camera = trackers if trackers is not None else methods.per_camera(rig, classifier, self.config)
        names = list(self.per_camera)
        self.order = ([rig.reference] if rig.reference in names else []) + [n for n in names if n != rig.reference]
        self.cameras = names
        self.fps = rig.fps
        self.tracks = TrackSet(self.config.track)
        self.times = StageTimes()
        self.last_fused: list[tuple[np.ndarray, np.ndarray, list[str]]] = []
        self._last_time: float | None = None

    def process(self, depth_by_camera: dict[str, np.ndarray], frame_index: int, time: float) -> list[Person]:
        """One synchronized set of depth frames in, that frame's tracked persons out.

        Parameters
        ----------
        depth_by_camera : dict of camera name to (h, w) float32, metres, 0 = no measurement
        frame_index : int
        time : float, seconds

        Returns
        -------
        list of Person (confirmed tracks seen in this frame)
        """
        dt = 1.0 / self.fps if self._last_time is None else float(time - self._last_time)
        self._last_time = float(time)
        skeletons: dict[str, list[CameraSkeleton]] = {}
        with self.times("per_camera"):
            for name in self.order:
                tracker = self.per_camera[name]
                tracker.process(depth_by_camera, frame_index, time)
                found = [CameraSkeleton(name, v.joints, v.confidence) for v in tracker.last_views
                         if np.isfinite(v.joints).all(axis=1).any()]
                if found:
                    skeletons[name] = found
        with self.times("fuse"):
            self.last_fused = fuse_frame(skeletons, self.order, self.fusion)
        persons = []
        with self.times("track"):
            positions = np.array([person_floor_position(j) for j, _, _ in self.last_fused]).reshape(-1, 2)
            tracks = self.tracks.step(positions, dt)
            for track, (joints, conf, _) in zip(tracks, self.last_fused, strict=True):
                smooth, sconf = track.joints.update(joints, conf, dt)
                if track.confirmed:
                    persons.append(Person(id=track.id, joints=smooth, confidence=sconf))
        self.times.end_frame()
        return persons


DESCRIPTION = (
    "per camera, the single-view chain (detection, frontalization, virtual view, forest, joints) gives untracked "
    "skeletons; per frame they are associated on the floor plane (torso, else neck; reference camera first, "
    "Hungarian assignment, gate {gate_m:g} m); per joint, estimates farther than {outlier_m:g} m from the "
    "confidence-weighted median are dropped and the rest averaged with their confidences as weights (no "
    "triangulation: depth skeletons are already 3D); then the same identity assignment and alpha-beta smoothing "
    "as the other methods"
)
"""What ``multi-skeleton`` does, for the report (format with the config's fields)."""


def describe(config: SkeletonFusionConfig) -> str:
    """One-paragraph description of the baseline with its settings."""
    return DESCRIPTION.format(gate_m=config.gate_m, outlier_m=config.outlier_m)

