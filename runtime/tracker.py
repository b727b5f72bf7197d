"""The runtime pipeline as one object: synchronized depth frames in, tracked skeletons out.

:class:`Tracker` chains the stages (cloud, detection, fusion, track
association, frontalization, virtual view, classification, joints, alpha-beta
smoothing) for every person of every frame; ``runtime.track.main`` runs it
over a recording and ``runtime.evaluation.methods`` builds its variants. Identities are
kept by :class:`TrackSet`: assignment on the floor plane with a gate, birth
after ``birth_hits`` consecutive hits, death after ``death_misses`` misses.
"""

from __future__ import annotations

import dataclasses
import logging
from collections import deque
from collections.abc import Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from time import perf_counter, thread_time

import numpy as np

from depthskel.camera import Intrinsics, points_from_pixels, transform_points
from depthskel.config import load
from depthskel.errors import ConfigError, DataError, bad_value
from depthskel.joints import BONES, JOINT_IDS, JOINT_NAMES, N_JOINTS, TABLE1_GROUPS
from depthskel.rig import Rig
from depthskel.skeletons import Person
from forest.frontback import crop_features, load_frontback
from forest.smoothing import smoothed_labels
from runtime.alphabeta import MIN_DT, AlphaBetaFilter
from runtime.assignment import gated_assignment
from runtime.background import BackgroundModel, load_models, save_models
from runtime.classify import PartClassifierLike, check_training_view, classify_with_votes, foreground_pixels
from runtime.cloud import camera_cloud, camera_stride, fit_floor
from runtime.config import RuntimeConfig, TrackConfig
from runtime.detect import Detection, detect_people
from runtime.frontalize import decide_facing, frontalize
from runtime.fuse import FusedPerson, drop_floor_spill, fuse, joints_at_image_edge, union_cloud
from runtime.joints import REFERENCE_HEIGHT, extract_joints, set_torso
from runtime.skeleton import (
    ANKLES,
    TrackSkeleton,
    fit_lengths,
    fuse_joint_estimates,
    separate_feet,
    view_agreement,
    views_legs_below_stature,
    views_within_knee_limit,
)
from runtime.timing import StageTimes
from runtime.virtual import (
    SurfacePatch,
    VirtualView,
    camera_patch,
    render_surfaces,
    render_virtual,
)
from runtime.votes import joints_from_votes

log = logging.getLogger(__name__)

CAMERA_TIMES_KEPT = 10_000
"""Camera-frames whose per-camera stage times :attr:`Tracker.camera_times` keeps (a bounded log for benchmarks)."""

HAND_JOINTS = (JOINT_IDS["wrist_left"], JOINT_IDS["wrist_right"])
"""Joints filtered with the hand alpha and beta."""

_KNEES_AND_ANKLES = np.isin(np.arange(N_JOINTS), TABLE1_GROUPS["knee"] + TABLE1_GROUPS["ankle"])
"""(15,) bool: the joints the fused view loses where the cameras on its side cut the legs off
(:meth:`Tracker._fused_legs_cut`)."""

HEAD = JOINT_IDS["head"]

HEAD_JOINT_BELOW_TOP = 0.07
"""The head joint (the centre of the head) lies this fraction of stature below the top of the head (the suite's
bodies: 0.12 m at 1.55-1.67 m, 0.072-0.077)."""

HEAD_TOP_SLACK_M = 0.05
"""metres: a head top may lie this much above where the track's head joint puts it (the joint's error)."""

SURE_BIRTH_CLEARANCE_M = 0.5
"""metres: a track born this near a reported one waits for ``birth_hits`` however sure the forest is (the
one-frame splits of a person seen on the suite were 0.12-0.16 m from it; two people side by side are more
than a shoulder width, 0.45 m, apart)."""


def check_depth_shape(camera: str, depth, expected: tuple[int, int]) -> None:
    """Raise DataError naming the camera unless ``depth`` is ``expected`` (height, width), as the rig says."""
    shape = np.shape(depth)
    if shape != tuple(expected):
        size = f"{shape[1]}x{shape[0]}" if len(shape) == 2 else f"of shape {shape}"
        raise DataError(f"camera '{camera}': depth is {size}; expected {expected[1]}x{expected[0]} as the rig says")


@dataclass
class Track:
    """One person's identity over time.

    Attributes
    ----------
    id : int
    position : AlphaBetaFilter
        Of the floor position (1 row, 2 columns).
    joints : AlphaBetaFilter
        Of the 15 joints.
    hits, misses : int
        Consecutive frames matched / unmatched.
    confirmed : bool
        Reported (after ``birth_hits`` hits).
    heading : (2,) float64 or None
        Facing direction carried over time.
    against_s : float, seconds
        Evidence against the heading (frames of walking backwards or feet
        pointing back, less frames of evidence for it), see
        :func:`runtime.frontalize.front_evidence`.
    """

    id: int
    position: AlphaBetaFilter
    joints: AlphaBetaFilter
    hits: int = 0
    misses: int = 0
    confirmed: bool = False
    heading: np.ndarray | None = None
    against_s: float = 0.0
    since_recheck_s: float = 0.0
    standing_height: float = 0.0
    """metres: the person's stature, the tallest head top seen (see :meth:`Track.see_head_top`)."""
    forest_confidence: float = 0.0
    """Sum over the track's classified views of the forest's mean max-probability."""
    views: int = 0
    """Views of the track classified so far."""
    sure: bool = False
    """Confirmed while the forest's mean confidence over its views was at least ``detect.keep_tracked_confidence``:
    kept so (a person bending over makes the forest less sure for a while, 0.60 -> 0.48 on standing_front), and
    its detections are kept through poses the object tests reject (:class:`PeopleSnapshot`)."""
    skeleton: TrackSkeleton | None = None
    view_skeletons: dict = field(default_factory=dict)
    """View name ("" the fused view, else a camera's) to that view's own TrackSkeleton (``fuse.fit_views``)."""
    xy: np.ndarray = field(default_factory=lambda: np.zeros(2))

    def see_head_top(self, head_top: float) -> None:
        """Raise :attr:`standing_height` to a frame's head top, no higher than the track's head joint allows.

        The tallest, so that a person crouching or kneeling keeps their stature; capped by the smoothed head
        joint (:data:`HEAD_JOINT_BELOW_TOP` and :data:`HEAD_TOP_SLACK_M`), because the head search takes hands
        raised over the head for the head: a 1.55 m person had measured 1.88 m, and the limb prior then pushed
        the knees and ankles 14 cm too low (close_pair).
        """
        cap = np.inf
        if self.joints is not None and self.joints.x is not None and self.joints.live[HEAD]:
            cap = float(self.joints.x[HEAD, 2]) / (1.0 - HEAD_JOINT_BELOW_TOP) + HEAD_TOP_SLACK_M
        self.standing_height = max(self.standing_height, min(float(head_top), cap))

    def looks_like_a_person(self, min_confidence: float) -> bool:
        """Whether the forest's mean confidence over the track's views reaches ``min_confidence`` (0: always)."""
        return min_confidence <= 0 or (self.views > 0 and self.forest_confidence / self.views >= min_confidence)

    @property
    def velocity(self) -> np.ndarray:
        """(2,) float64, metres/second, floor velocity."""
        return np.zeros(2) if self.position.v is None else self.position.v[0].copy()


@dataclass
class PeopleSnapshot:
    """Where the tracked people were, as a frame's camera stages are told (:meth:`Tracker.tracked_people`).

    Attributes
    ----------
    xy : (k, 2) float64, metres, floor positions at ``time`` (the filter's, or the last measured where it is
        not live)
    velocity : (k, 2) float64, metres/second (0 where not live)
    seen : (k,) bool, matched in the frame at ``time``
    time : float or None, seconds, the frame the tracks last took (None: no frame yet)
    sure : (k,) bool, tracks the forest was sure are people (:attr:`Track.sure`): their detections are kept
        through poses the object tests reject (:func:`runtime.detect.detect_people`)
    """

    xy: np.ndarray
    velocity: np.ndarray
    seen: np.ndarray
    time: float | None
    sure: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))

    @classmethod
    def empty(cls) -> PeopleSnapshot:
        return cls(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, bool), None)

    @classmethod
    def of(cls, tracks: list[Track], time: float | None) -> PeopleSnapshot:
        """The tracks' state now, the last frame they took being at ``time``."""
        live = [bool(t.position.live[0]) for t in tracks]
        xy = np.array([t.position.x[0] if ok else t.xy for t, ok in zip(tracks, live, strict=True)],
                      np.float64).reshape(-1, 2)
        velocity = np.array([t.position.v[0] if ok else np.zeros(2) for t, ok in zip(tracks, live, strict=True)],
                            np.float64).reshape(-1, 2)
        return cls(xy, velocity, np.array([t.misses == 0 for t in tracks], bool), time,
                   np.array([t.sure for t in tracks], bool))

    def at(self, time: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(positions (k, 2) predicted to ``time``, seen (k,), sure (k,))."""
        dt = 0.0 if self.time is None else max(float(time) - self.time, MIN_DT)
        return self.xy + self.velocity * dt, self.seen.copy(), self.sure.copy()


class TrackSet:
    """Tracks of people on the floor plane.

    Parameters
    ----------
    config : TrackConfig
    """

    def __init__(self, config: TrackConfig):
        self.config = config
        self.tracks: list[Track] = []
        self._next_id = 0

    def _new(self, xy: np.ndarray) -> Track:
        c = self.config
        alpha = np.full(N_JOINTS, c.alpha)
        beta = np.full(N_JOINTS, c.beta)
        alpha[list(HAND_JOINTS)] = c.hand_alpha
        beta[list(HAND_JOINTS)] = c.hand_beta
        track = Track(
            id=self._next_id,
            position=AlphaBetaFilter([c.alpha], [c.beta], gate=np.inf, max_coast=c.death_misses),
            joints=AlphaBetaFilter(alpha, beta, gate=c.joint_gate, max_coast=c.max_coast,
                                   coast_confidence=c.coast_confidence, reset=c.outlier_restart_m,
                                   coast_velocity=c.coast_velocity),
            xy=np.asarray(xy, dtype=np.float64),
        )
        self._next_id += 1
        self.tracks.append(track)
        return track

    def step(self, positions: np.ndarray, dt: float) -> list[Track]:
        """Match this frame's floor positions to tracks, creating and dropping tracks.

        Parameters
        ----------
        positions : (k, 2) float, metres, floor positions of the people seen
        dt : float, seconds since the previous frame

        Returns
        -------
        list of Track, the track of each position (in order)
        """
        positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
        out: list[Track | None] = [None] * len(positions)
        if self.tracks and len(positions):
            pred = np.array([t.position.predict(dt)[0] if t.position.live[0] else t.xy for t in self.tracks])
            cost = np.linalg.norm(pred[:, None] - positions[None], axis=2)
            for r, c in gated_assignment(cost, self.config.gate):
                out[c] = self.tracks[r]
        matched = {id(t) for t in out if t is not None}
        for t in self.tracks:
            if id(t) not in matched:
                t.misses += 1
                t.hits = 0
                t.position.update(np.full((1, 2), np.nan), None, dt)
        self.tracks = [t for t in self.tracks if t.misses < self.config.death_misses]
        for k, xy in enumerate(positions):
            track = out[k] if out[k] is not None else self._new(xy)
            track.position.update(xy[None], None, dt)
            track.xy = xy
            track.hits += 1
            track.misses = 0
            track.confirmed |= track.hits >= self.config.birth_hits
            out[k] = track
        return out


def _intrinsics_from_view(view: dict) -> Intrinsics:
    i = view["intrinsics"]
    return Intrinsics(width=int(i["width"]), height=int(i["height"]), fx=float(i["fx"]), fy=float(i["fy"]),
                      cx=float(i["cx"]), cy=float(i["cy"]))


@dataclass
class ViewResult:
    """What one person's virtual view gave (kept for the video and for tests)."""

    track_id: int
    view: VirtualView
    labels: np.ndarray
    """(h, w) uint8 part ids of the classified pixels (0 elsewhere)."""
    joints: np.ndarray
    """(15, 3) float64, metres, world: the raw (unfiltered) joints."""
    confidence: np.ndarray
    facing: np.ndarray


class Tracker:
    """Tracked 3D skeletons from synchronized depth frames of a calibrated rig.

    Parameters
    ----------
    rig : Rig
    classifier : PartClassifierLike
    config : RuntimeConfig, optional
        ``method`` chooses the variant: ``multi-fused`` (the paper: every
        camera, fused), ``single-detect`` (the chain on ``single_view`` alone)
        or ``single-raw`` (every valid pixel of the reference camera
        classified directly, no detection).

    Attributes
    ----------
    times : StageTimes
        Milliseconds per stage of every processed frame.
    last_views : list of ViewResult
        The virtual views of the last frame.
    """

    def __init__(self, rig: Rig, classifier: PartClassifierLike | None, config: RuntimeConfig | None = None):
        self.config = config if config is not None else load(RuntimeConfig, None)
        if classifier is not None:  # None: a camera node's tracker, which runs camera_stage only
            check_training_view(getattr(classifier, "training_view", None), "classifier")
        self.classifier = classifier
        cfg = self.config
        self.frontback = None
        if classifier is not None and cfg.frontalize.enabled and cfg.frontalize.frontback_model:
            self.frontback = load_frontback(cfg.frontalize.frontback_model)
        names = list(cfg.cameras) or rig.names
        for n in names:
            rig.camera(n)  # raises naming the unknown camera
        if cfg.method == "single-detect":
            names = [cfg.single_view or (rig.reference if rig.reference in names else names[0])]
            rig.camera(names[0])
        elif cfg.method == "single-raw":
            names = [rig.reference if rig.reference in names else names[0]]
        self.rig = rig.subset(names)
        self.cameras = names
        self.order = [self.rig.reference] + [n for n in names if n != self.rig.reference]
        view = classifier.training_view if classifier is not None else None
        self.training_view = view
        self.virtual_intrinsics = (
            _intrinsics_from_view(view) if cfg.virtual.intrinsics == "training" and view is not None
            else self.rig.reference_camera.intrinsics
        )
        self.tracks = TrackSet(cfg.track)
        self.times = StageTimes()
        self.floor_correction: dict[str, np.ndarray] = {}
        self._floor_age: dict[str, int] = {}
        self._last_time: float | None = None
        self.last_views: list[ViewResult] = []
        self.last_fused: list[FusedPerson] = []  # the last frame's fused people (rerun logging)
        self.background = self._background_models()
        self.camera_times: deque = deque(maxlen=CAMERA_TIMES_KEPT)
        """(camera, cloud ms, detect ms, detect CPU ms of its thread) of the latest camera-frames (the per-camera
        stage's own times; the CPU time does not grow when other processes share the cores)."""
        self._detect_cpu_ms: dict[str, float] = {}
        self._people_before = PeopleSnapshot.empty()
        """The tracks as they were before the last frame's person stages (the next camera stage's people)."""
        threads = min(cfg.camera_threads, len(self.cameras))
        self._pool = ThreadPoolExecutor(threads, thread_name_prefix="camera") if threads > 1 else None
        self._warm_up()

    def _warm_up(self) -> None:
        """Run the compiled kernels this tracker's stages use once on tiny inputs: numba loads each from its cache
        on first use (some 10-70 ms apiece, more for the first in a process), which a tracker's first frame
        should not pay (a network master skips late frames; the camera-stage worker is ready only after it).
        The forest's own kernel is loaded by :class:`forest.compiled.CompiledForest`."""
        from runtime.background import warm_up
        from runtime.cloud import cell_components

        if self.background:
            warm_up(self.config.background)
        cell_components(np.zeros((2, 3), np.int64), 1)
        if self.classifier is not None:  # the person stages
            from runtime.virtual import fill_holes
            from runtime.votes import strongest_modes

            fill_holes(np.eye(8, dtype=np.float32), 2.0)
            strongest_modes(np.zeros((2, 3)), np.ones(2), np.zeros(2, np.int64), 1, 0.06)
            fit_lengths(np.zeros((N_JOINTS, 3)), np.ones(N_JOINTS), np.full(len(BONES), 0.3), rounds=1)
            fuse_joint_estimates(np.zeros((2, N_JOINTS, 3)), np.ones((2, N_JOINTS)))

    # -- stages ---------------------------------------------------------------------------------
    def _background_models(self) -> dict[str, BackgroundModel]:
        """One background model per camera (none when ``background.enabled`` is off or for single-raw)."""
        cfg = self.config
        if not cfg.background.enabled or cfg.method == "single-raw":
            return {}
        shapes = {n: (self.rig.camera(n).intrinsics.height, self.rig.camera(n).intrinsics.width) for n in self.cameras}
        strides = {n: self.cloud_stride(n) for n in self.cameras}
        if cfg.background.file:
            return load_models(cfg.background.file, shapes, strides, cfg.background, self.rig.fps)
        return {n: BackgroundModel(shape, strides[n], cfg.background, self.rig.fps) for n, shape in shapes.items()}

    def cloud_stride(self, name: str) -> int:
        """The pixel stride of camera ``name``'s cloud (:func:`runtime.cloud.camera_stride`)."""
        return camera_stride(self.config.cloud, self.rig.camera(name).intrinsics)

    def save_background(self, path) -> Path | None:
        """Write every camera's background model to ``path`` (``.npz``); None when there is none."""
        return save_models(path, self.background) if self.background else None

    def _camera_cloud(self, name: str, depth: np.ndarray, mask: np.ndarray | None = None):
        """One camera's frame as a floor-corrected cloud (refitting the floor when due).

        ``mask`` (the background model's foreground, on the pixel grid) keeps
        only those pixels; the floor refit, when due, still sees them all.
        """
        cam = self.rig.camera(name)
        check_depth_shape(name, depth, (cam.intrinsics.height, cam.intrinsics.width))
        pose = self.floor_correction.get(name, np.eye(4)) @ cam.world_from_camera
        refit = self.config.floor.refine and self._floor_age.get(name, 0) <= 0
        cloud = camera_cloud(depth, name, cam.intrinsics, pose, self.config.cloud, None if refit else mask)
        if refit:
            corr = fit_floor(cloud.points_world, self.config.floor)
            self._floor_age[name] = self.config.floor.refit_every
            if corr is not None:
                self.floor_correction[name] = corr @ self.floor_correction.get(name, np.eye(4))
                cloud.points_world = transform_points(corr, cloud.points_world)
                cloud.origin = transform_points(corr, cloud.origin[None])[0]
            if mask is not None:
                s = self.cloud_stride(name)
                cloud = cloud.subset(mask[cloud.pixels[:, 0] // s, cloud.pixels[:, 1] // s])
        self._floor_age[name] = self._floor_age.get(name, 0) - 1
        return cloud

    def tracked_people(self, time: float, snapshot: PeopleSnapshot | None = None) -> tuple:
        """What the background models and the detection of the frame at ``time`` are told of the people.

        The tracks as they were before the previous frame's person stages
        (:class:`PeopleSnapshot`), predicted to ``time``: so a frame's camera
        stages never wait for the previous frame's person stages, and
        :meth:`process_stream` can run them beside those with the results of
        :meth:`process`.

        ``snapshot`` is another one to read (a camera-stage worker's, handed to it with the frame).

        Returns
        -------
        positions : (k, 2) float64, metres, floor positions
        seen : (k,) bool, seen in the frame the snapshot followed
        sure : (k,) bool, confirmed and sure to be people (:class:`PeopleSnapshot`)
        """
        return (self._people_before if snapshot is None else snapshot).at(time)

    @property
    def camera_state(self) -> tuple:
        """The cameras' state, (background models, floor corrections, frames to each floor refit): what a
        camera-stage worker takes over and hands back (:mod:`runtime.camera_process`)."""
        return self.background, self.floor_correction, self._floor_age

    @camera_state.setter
    def camera_state(self, state: tuple) -> None:
        self.background, self.floor_correction, self._floor_age = state

    def _camera_stages(self, name: str, depth: np.ndarray, people: tuple | None = None):
        """Stages 1-2 of one camera: (cloud, detections, cloud ms, detect ms).

        Self-contained per camera (its state: floor correction and background
        model). ``people`` is :meth:`tracked_people` (None: no tracks known,
        e.g. on a node that gets none): the background is not learned on them,
        and the sure ones stay detected through poses the object tests reject.
        The background's foreground mask is counted in the cloud's time, its
        update with this frame's detections in detection's.
        """
        t0 = perf_counter()
        model = self.background.get(name)
        mask = None
        if model is not None:
            if people is not None:
                cam = self.rig.camera(name)
                pose = self.floor_correction.get(name, np.eye(4)) @ cam.world_from_camera
                model.track_people(depth, people[0], people[1], cam.intrinsics, pose)
            mask = model.foreground(depth)
        cloud = self._camera_cloud(name, depth, mask)
        t1, c1 = perf_counter(), thread_time()
        dets = detect_people(cloud, self.config.detect, None if people is None else people[0][people[2]])
        if model is not None:
            model.update(depth, [d.pixels for d in dets])
        self._detect_cpu_ms[name] = (thread_time() - c1) * 1e3
        return cloud, dets, (t1 - t0) * 1e3, (perf_counter() - t1) * 1e3

    def camera_stage(self, name: str, depth: np.ndarray, people: PeopleSnapshot | None = None,
                     time: float | None = None) -> list[Detection]:
        """Stages 1-2 of one camera alone: its depth frame in, its people out.

        What a camera node runs (:mod:`runtime.net.node`); :meth:`process` runs
        it for every camera. The camera's state (its floor correction) lives in
        this tracker and is touched by this camera's calls only.

        Parameters
        ----------
        name : str, a camera of the rig
        depth : (h, w) float32, metres, 0 = no measurement
        people : PeopleSnapshot, optional
            The tracks before the previous frame's person stages (the master's
            :meth:`people_snapshot`), predicted to ``time``: the background is
            not learned on them and sure ones stay detected, as in :meth:`process`.
            None: no tracks known.
        time : float, seconds, the frame's time (needed with ``people``)

        Returns
        -------
        list of Detection
        """
        if people is None:
            return self._camera_stages(name, depth)[1]
        if time is None:
            raise ConfigError("camera_stage: a people snapshot needs the frame's time")
        return self._camera_stages(name, depth, self.tracked_people(time, people))[1]

    def _detections(self, depth_by_camera: dict[str, np.ndarray], time: float | None = None) -> dict:
        """Detections of every camera that delivered a frame (dropped frames sit out), the stage times recorded.

        ``time`` is the frame's (the background models' people are predicted to it; None: one frame period
        after the last frame).
        """
        result = self.camera_frame(depth_by_camera, time)
        self._record_camera_frame(result)
        return result[0]

    def camera_frame(self, depth_by_camera: dict[str, np.ndarray], time: float | None,
                     people: PeopleSnapshot | None = None) -> tuple:
        """Stages 1-2 of every camera: (detections by camera, wall ms, per-camera time rows).

        ``people``: the tracks' snapshot the background models are told of (default this tracker's own,
        :meth:`tracked_people`).

        With ``camera_threads > 1`` the cameras run side by side; each
        camera's state (its floor correction and background model) is touched
        by its own task only, and the tracks only through
        :meth:`tracked_people`'s snapshot, so this may run beside the previous
        frame's person stages, in another thread or process
        (:meth:`process_stream`).
        """
        names = [n for n in self.cameras if depth_by_camera.get(n) is not None]
        start = perf_counter()
        if time is None:
            time = (self._last_time or 0.0) + 1.0 / self.rig.fps
        people = self.tracked_people(time, people)
        if self._pool is not None and len(names) > 1:
            results = list(self._pool.map(lambda n: self._camera_stages(n, depth_by_camera[n], people), names))
        else:
            results = [self._camera_stages(n, depth_by_camera[n], people) for n in names]
        wall = (perf_counter() - start) * 1e3
        rows = [(n, r[2], r[3], self._detect_cpu_ms.get(n, np.nan)) for n, r in zip(names, results, strict=True)]
        return {n: r[1] for n, r in zip(names, results, strict=True)}, wall, rows

    def _record_camera_frame(self, result: tuple) -> None:
        """Record :meth:`camera_frame`'s times: the wall time split between "cloud" and "detect" in
        proportion to the per-camera times (stage sums still add up to the frame's wall time)."""
        _, wall, rows = result
        self.camera_times.extend(rows)
        cloud_ms = sum(r[1] for r in rows)
        busy = cloud_ms + sum(r[2] for r in rows)
        share = cloud_ms / busy if busy > 0 else 0.0
        self.times.add("cloud", wall * share)
        self.times.add("detect", wall * (1.0 - share))

    def _render_and_classify(self, person: FusedPerson, facing: np.ndarray, cull: bool = True,
                             stride: int | None = None, smooth: bool = True):
        with self.times("frontalize"):
            frontal = frontalize(person.cloud, facing, self.training_view, self._seen_by(person))
        with self.times("virtual"):
            # the cameras kept are those on the virtual camera's side (behind the person in a mirrored back view)
            view = self._virtual_view(person, frontal.side, frontal.world_from_virtual, cull)
        with self.times("classify"):
            stride = stride or self.config.classify.stride
            pixels = foreground_pixels(view.depth, stride)
            labels, probs, votes = classify_with_votes(self.classifier, view.depth, pixels,
                                                       frontal.world_from_virtual, self.virtual_intrinsics)
            if smooth:
                labels = self.view_labels(view.depth, pixels, labels, probs, self.virtual_intrinsics.fx, stride)
        return frontal, view, pixels, labels, probs, votes

    def _front_probability(self, person: FusedPerson):
        """``front_probability`` of :func:`runtime.frontalize.decide_facing` for ``person`` (None without the
        front/back classifier): each camera's crop classified once, on first use, its log-odds of facing that
        camera averaged over the cameras."""
        if self.frontback is None:
            return None
        cache: list = []

        def probabilities(cands):
            if not cache:
                feats, cams = [], []
                for d in person.detections:
                    f = crop_features(d.pixels, d.points_cam[:, 2], self.cloud_stride(d.camera))
                    if f is not None:
                        feats.append(f)
                        cams.append(self._camera_xy(d.camera))
                p = self.frontback.p_front(np.stack(feats)) if feats else None  # timed in "frontalize"
                cache.append((p, np.array(cams)))
            p, cams = cache[0]
            if p is None:
                return None
            logit = np.log(np.clip(p, 1e-4, 1 - 1e-4) / np.clip(1 - p, 1e-4, 1.0))  # (cameras,)
            rays = cams - person.floor_xy
            cos = np.asarray(cands) @ (rays / np.maximum(np.linalg.norm(rays, axis=1), 1e-9)[:, None]).T
            # a camera that sees the person side-on does not vote (its crops are right about as often as not)
            seen = np.abs(cos[0]) >= np.cos(np.radians(self.config.frontalize.frontback_max_side_deg))
            if not seen.any():
                return None
            mean = np.where(cos[:, seen] > 0, logit[seen], -logit[seen]).mean(axis=1)  # (2,)
            return 1.0 / (1.0 + np.exp(-mean))

        return probabilities

    def _seen_by(self, person: FusedPerson) -> np.ndarray | None:
        """(k, 2) floor positions of the cameras that see ``person``, for the mirrored back view (None when
        ``frontalize.mirror_back`` is off)."""
        if not self.config.frontalize.mirror_back:
            return None
        return np.array([self._camera_xy(d.camera) for d in person.detections])

    def _camera_xy(self, name: str) -> np.ndarray:
        """(2,) float64, metres: the floor position of camera ``name``."""
        return self.rig.camera(name).world_from_camera[:2, 3]

    def view_labels(self, depth, pixels, labels, probs, fx: float, stride: int) -> np.ndarray:
        """A view's labels after ``classify.smooth_radius_m``'s averaging (the forest's own at 0).

        Only the labels change. The probabilities passed on stay the forest's: the person gate
        (``track.min_forest_confidence``) and the facing rules compare their mean maximum with thresholds set on
        them, and the average's maximum is lower (with the averaged ones the suite's calibration recording missed
        57 person-frames of 60, 2 without).
        """
        c = self.config.classify
        if c.smooth_radius_m <= 0:
            return labels
        return smoothed_labels(depth, pixels, probs, fx, c.smooth_radius_m, c.smooth_depth_tolerance_m, stride)

    def _virtual_view(self, person: FusedPerson, facing: np.ndarray, world_from_virtual: np.ndarray,
                      cull: bool = True) -> VirtualView:
        """Stage 5 with the configured renderer, on the cameras :meth:`_front_detections` keeps."""
        vcfg = self.config.virtual if cull else dataclasses.replace(self.config.virtual, cull_back_faces=False)
        dets = self._front_detections(person, facing)
        if vcfg.renderer == "points":
            return render_virtual(self._front_cloud(person, facing), world_from_virtual, self.virtual_intrinsics, vcfg)
        if person.patches is None:
            person.patches = self._surface_patches(person)
        keep = {d.camera for d in dets}
        patches = [p for p in person.patches if p.camera in keep]
        return render_surfaces(patches, world_from_virtual, self.virtual_intrinsics, vcfg)

    def _surface_patches(self, person: FusedPerson) -> list[SurfacePatch]:
        """Each camera's person pixels as a mesh in the world (ICP applied, floor spill left out)."""
        bg = self.config.background
        patches = []
        for det in person.detections:
            world = transform_points(person.corrections.get(det.camera, np.eye(4)), det.points_world)
            patch = camera_patch(det.camera, det.points_cam, det.pixels, world,
                                 self.rig.camera(det.camera).intrinsics.fx, self.cloud_stride(det.camera),
                                 self.config.virtual, (bg.sigma_a, bg.sigma_b, bg.sigma_z0))
            # the fused cloud's floor-spill rule, on the raw points against the whole person's shins
            keep = drop_floor_spill(world, shins_of=person.cloud)
            patches.append(SurfacePatch(det.camera, world[keep], _reindex(patch.triangles, keep),
                                        patch.footprint[keep]))
        return patches

    def _front_detections(self, person: FusedPerson, facing: np.ndarray) -> list:
        """The person's detections without the cameras that see the person from behind.

        A camera more than ``virtual.max_camera_angle_deg`` from the facing
        direction (seen from the person) sees the back: in the frontal view
        its points lie behind the front surface and show through its gaps.
        All cameras are kept when none would remain.
        """
        limit = self.config.virtual.max_camera_angle_deg
        if limit >= 180.0 or len(person.detections) < 2:
            return list(person.detections)
        centre, min_cos = person.floor_xy, np.cos(np.radians(limit))
        keep = []
        for det in person.detections:
            d = self.rig.camera(det.camera).world_from_camera[:2, 3] - centre
            if float(d @ facing) / max(float(np.linalg.norm(d)), 1e-9) >= min_cos:
                keep.append(det)
        return keep or list(person.detections)

    def _front_cloud(self, person: FusedPerson, facing: np.ndarray) -> np.ndarray:
        """The fused cloud of the cameras :meth:`_front_detections` keeps (the ``points`` renderer's input)."""
        dets = self._front_detections(person, facing)
        if len(dets) == len(person.detections):
            return person.cloud
        return union_cloud([transform_points(person.corrections[d.camera], d.cloud) for d in dets],
                           self.config.fuse.voxel)

    def _facing(self, person: FusedPerson, track, dt: float) -> tuple[np.ndarray, tuple | None]:
        """The facing direction, and the classification already made for it (or None).

        The policy is :func:`runtime.frontalize.decide_facing`; the tracker
        only supplies the track's state and, for the forest's rules, renders
        and classifies the candidate views (without back-face culling: from
        the side no camera sees, a culled view would be empty and lose),
        and where the cameras that see the person stand.
        """
        fcfg = self.config.frontalize
        results = {}

        def forest_scores(cands):
            for i, c in enumerate(cands):  # labels averaged only for the candidate chosen, below
                results[i] = self._render_and_classify(person, c, cull=False, smooth=False)
            return [float(r[4].max(axis=1).mean()) if len(r[4]) else 0.0 for r in results.values()]

        recheck = False
        if track is not None and track.heading is not None and fcfg.recheck_s > 0 and len(person.detections) == 1:
            track.since_recheck_s += dt
            if track.since_recheck_s >= fcfg.recheck_s:
                track.since_recheck_s, recheck = 0.0, True
        if track is not None:
            track.see_head_top(person.head_top)
        heading = None if track is None else track.heading
        with self.times("frontalize"):
            decision = decide_facing(
                person.cloud, len(person.detections), person.floor_xy,
                self.rig.reference_camera.world_from_camera[:2, 3],
                heading, 0.0 if track is None else track.against_s,
                np.zeros(2) if track is None else track.velocity, 0 if track is None else track.hits,
                person.height if track is None else track.standing_height, dt, fcfg, forest_scores, recheck,
                seen_by=self._seen_by(person), front_probability=self._front_probability(person))
        if track is not None:
            track.against_s = decision.against_s
        done = results.get(decision.forest_choice) if decision.forest_choice is not None else None
        if done is not None and self.config.virtual.cull_back_faces and self.config.virtual.renderer == "surfaces":
            done = None  # classified without culling: render the chosen side again as the pipeline does
        if done is not None:
            frontal, view, pixels, labels, probs, votes = done
            labels = self.view_labels(view.depth, pixels, labels, probs, self.virtual_intrinsics.fx,
                                      self.config.classify.stride)
            done = (frontal, view, pixels, labels, probs, votes)
        return decision.facing, done

    def _with_camera_views(self, person: FusedPerson, facing: np.ndarray,
                           fused_rows: tuple, stature: float, track: Track,
                           dt: float, view_side: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The fused view's joints combined, joint by joint, with those of each camera's own view.

        Each camera's detection alone is frontalized (its mirrored back view
        when that camera is behind the person) and classified; every view is
        given joints (:meth:`_joints_from_view`); per joint,
        estimates farther than ``fuse.camera_views_outlier_m`` from the
        confidence-weighted median of all of them are dropped and the rest
        averaged by confidence (:func:`runtime.skeleton.fuse_joint_estimates`):
        one view's wrong blob is outvoted by the others. The fused view's
        estimates stand for ``1 + fuse.fused_view_weight x (cameras - 1)``
        views there (one view, like each camera's, by default). With
        ``fuse.view_agreement_m`` the combination is made again, each view
        standing also for how well its skeleton agrees with the first one
        (:func:`runtime.skeleton.view_agreement`). With
        ``fuse.fit_views`` every view's estimates are first fitted on their
        own (:meth:`_fitted_view`).

        Parameters
        ----------
        fused_rows : (joints, conf), the fused view's :meth:`_joints_from_view` estimates (``both``)
        stature : float, metres, the person's standing height: with ``fuse.legs_below_stature`` the views' hips,
            knees and ankles higher than a standing person's are left out of the combination
            (:func:`runtime.skeleton.views_legs_below_stature`; NaN: none are)
        track : Track, the person's track (its prediction and bone lengths for ``fuse.fit_views``)
        dt : float, seconds since the track's last frame
        view_side : (2,) float, the floor direction from the person to the fused view's virtual camera
            (:attr:`runtime.frontalize.Frontal.side`: ``facing``, or its opposite for a mirrored back view)
        """
        scale = person.height / REFERENCE_HEIGHT
        fit = self.config.fuse.fit_views and self.config.track.skeleton
        predicted = _prediction(track, dt) if fit else None

        def fitted(key: str, j: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return self._fitted_view(track, key, j, c, predicted, dt, facing) if fit else (j, c)

        first = fitted("", np.asarray(fused_rows[0]), np.asarray(fused_rows[1]))
        legs_cut = self._fused_legs_cut(person, np.asarray(fused_rows[0]), view_side)
        all_joints, all_conf = list(first[0]), list(np.where(legs_cut, 0.0, first[1]))
        for det in person.detections:
            correction = person.corrections.get(det.camera, np.eye(4))
            j, c = self.camera_view_estimates(det, correction, facing, scale, person.floor_xy)
            cut = self._at_image_edge(det, correction, j)
            j, c = fitted(det.camera, j, c)
            c = np.where(cut, 0.0, c)
            all_joints.extend(j)
            all_conf.extend(c)
        with self.times("joints"):
            estimates, estimates_conf = np.array(all_joints), np.array(all_conf)
            standing = np.ones(len(estimates))  # the fused view's rows come first
            standing[:len(fused_rows[0])] += self.config.fuse.fused_view_weight * (len(person.detections) - 1)
            if self.config.fuse.legs_below_stature:
                estimates_conf = views_legs_below_stature(estimates, estimates_conf, stature)
            joints, conf = fuse_joint_estimates(estimates, estimates_conf, self.config.fuse.camera_views_outlier_m,
                                                weights=standing)
            agreement = self.config.fuse.view_agreement_m
            if agreement > 0:  # again, each view standing for how well it agrees with the first combination
                standing = standing * view_agreement(estimates, joints, agreement)
                joints, conf = fuse_joint_estimates(estimates, estimates_conf,
                                                    self.config.fuse.camera_views_outlier_m, weights=standing)
            limit = self.config.track.knee_limit_deg
            if limit > 0:
                kept = views_within_knee_limit(estimates, estimates_conf, joints, facing, limit)
                if (kept != estimates_conf).any():  # the ankles again without the views' that bend a knee forward
                    estimates_conf = kept
                    again, again_conf = fuse_joint_estimates(estimates, kept, self.config.fuse.camera_views_outlier_m,
                                                             weights=standing)
                    # views_within_knee_limit changes the ankles' confidences only
                    ankles = list(ANKLES)
                    joints[ankles], conf[ankles] = again[ankles], again_conf[ankles]
            if self.config.fuse.separate_feet:
                joints, conf = separate_feet(joints, conf, estimates, estimates_conf,
                                             self.config.fuse.camera_views_outlier_m)
            return joints, conf

    def _at_image_edge(self, det: Detection, correction: np.ndarray, joints: np.ndarray) -> np.ndarray:
        """(k, 15) bool: ``joints`` of ``det``'s camera's own view where its image cuts the person off
        (:func:`runtime.fuse.joints_at_image_edge` with ``fuse.view_edge_m``; none without the detection's
        world points, which give the pixels' heights)."""
        if len(det.points_world) != len(det.pixels):
            return np.zeros(joints.shape[:2], dtype=bool)
        cam = self.rig.camera(det.camera)
        world_from_camera = correction @ self.floor_correction.get(det.camera, np.eye(4)) @ cam.world_from_camera
        return joints_at_image_edge(joints, np.linalg.inv(world_from_camera), cam.intrinsics, det.pixels,
                                    det.points_world[:, 2], self.cloud_stride(det.camera),
                                    self.config.fuse.view_edge_m)

    def _fused_legs_cut(self, person: FusedPerson, joints: np.ndarray, view_side: np.ndarray) -> np.ndarray:
        """(k, 15) bool: the fused view's knees and ankles (``joints``, (k, 15, 3)) that every camera on its virtual
        camera's side has at its image's edge (:meth:`_at_image_edge`), while one camera at least cuts them off.

        There the fused view has the legs only from the cameras on the other side, which see their far surface:
        in the view it is seen from inside, relief inverted, and the forest misplaces the joints on it (frontal,
        frames 27-36: the ankles at the near camera's cut, 0.5 m up, or 0.15-0.2 m behind). The cameras' own views,
        that far camera's mirrored back view among them, still give them.
        """
        cut = np.zeros(joints.shape[:2], dtype=bool)
        seen = np.zeros(joints.shape[:2], dtype=bool)
        for det in person.detections:
            at_edge = self._at_image_edge(det, person.corrections.get(det.camera, np.eye(4)), joints)
            cut |= at_edge
            if float((self._camera_xy(det.camera) - person.floor_xy) @ view_side) > 0:
                seen |= ~at_edge
        return cut & ~seen & _KNEES_AND_ANKLES

    def camera_view_estimates(self, det: Detection, correction: np.ndarray, facing: np.ndarray, scale: float,
                              floor_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One camera's own view of a person (:meth:`_with_camera_views`): its joint estimates and confidences.

        A pure function of its arguments and the tracker's settings.

        Parameters
        ----------
        det : Detection, the camera's detection of the person
        correction : (4, 4) float64, the ICP correction of that camera's cloud (identity without ICP)
        facing : (2,) float64, the person's facing direction on the floor
        scale : float, the person's height over the reference height
        floor_xy : (2,) float64, metres, the fused person's floor position

        Returns
        -------
        joints : (k, 15, 3) float64; conf : (k, 15) float64, scaled down for a camera that sees the person side-on
        """
        alone = FusedPerson(transform_points(correction, det.cloud), [det], {det.camera: correction})
        _, view, pixels, labels, probs, votes = self._render_and_classify(
            alone, facing, stride=self.config.fuse.camera_views_stride or None)
        with self.times("joints"):
            j, c = self._joints_from_view(view, pixels, labels, probs, scale, votes, both=True,
                                          vote_stride=self.config.fuse.camera_views_vote_stride)
        # a camera that sees the person side-on sees half the body at a grazing angle: its view counts less
        floor = self.config.fuse.camera_views_side_weight
        d = self.rig.camera(det.camera).world_from_camera[:2, 3] - floor_xy
        along = abs(float(d @ facing)) / max(float(np.linalg.norm(d)), 1e-9)
        return j, c * (floor + (1.0 - floor) * along)

    def _joints_from_view(self, view: VirtualView, pixels, labels, probs, scale, votes=None, both=False,
                          vote_stride: int = 0):
        """The view's 15 joints (15, 3) and confidences (15,): the blob rules, the votes for ``joints.vote_joints``.

        With ``both``, (k, 15, 3) and (k, 15) estimates instead, for :func:`runtime.skeleton.fuse_joint_estimates`:
        the first row as above, then, when one of ``joints.blend_joints`` was voted, a row with the blob rules'
        estimates of those (NaN elsewhere).

        Parameters
        ----------
        view : VirtualView; pixels, labels, probs : its classified pixels
        scale : float, the person's height over the reference height
        votes : the classifier's votes, None where the model has none
        both : bool
        vote_stride : int
            Every k-th classified pixel votes (0: ``joints.vote_stride``).
        """
        world = transform_points(view.world_from_virtual, points_from_pixels(view.depth, pixels, view.intrinsics))
        jcfg = self.config.joints
        joints, conf = extract_joints(world, labels, probs, view.world_from_virtual[:3, 3], jcfg, scale)
        blob_joints, blob_conf = joints.copy(), conf.copy()
        blended = np.zeros(N_JOINTS, bool)
        if votes is not None and jcfg.vote_joints:
            names = JOINT_NAMES if "all" in jcfg.vote_joints else jcfg.vote_joints
            # pixels in raster order: every k-th of them votes
            every = slice(None, None, vote_stride or jcfg.vote_stride)
            voted, vconf = joints_from_votes(world[every], votes.offsets[every], votes.weights[every],
                                             votes.joints[every], view.world_from_virtual, jcfg.vote_bandwidth,
                                             [JOINT_IDS[n] for n in names])
            for name in names:
                k = JOINT_IDS[name]
                if np.all(np.isfinite(voted[k])) and vconf[k] >= jcfg.min_vote_share:
                    blended[k] = name in jcfg.blend_joints
                    joints[k], conf[k] = voted[k], max(conf[k], vconf[k])
            if "torso" not in names:  # the spec's midpoint of whatever neck and hips are now
                set_torso(joints, conf)
        if not both:
            return joints, conf
        if not blended.any():
            return joints[None], conf[None]
        extra = np.where(blended[:, None], blob_joints, np.nan)
        return np.stack([joints, extra]), np.stack([conf, np.where(blended, blob_conf, 0.0)])

    def _blend(self, joints: np.ndarray, conf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One view's estimates of :meth:`_joints_from_view` (``both``) combined for ``joints.blend_joints`` only
        (the others as the first row has them: the combination drops the least sure estimates)."""
        out, out_conf = joints[0].copy(), conf[0].copy()
        blend = [JOINT_IDS[n] for n in self.config.joints.blend_joints]
        if len(joints) > 1:  # a second row only where a blended joint was voted
            fused, fused_conf = fuse_joint_estimates(joints, conf, self.config.fuse.camera_views_outlier_m)
            ok = np.isfinite(fused[blend]).all(axis=1)
            idx = np.asarray(blend)[ok]
            out[idx], out_conf[idx] = fused[idx], fused_conf[idx]
        return out, out_conf

    # -- the frame ------------------------------------------------------------------------------
    def process(self, depth_by_camera: dict[str, np.ndarray], frame_index: int, time: float) -> list[Person]:
        """One synchronized set of depth frames in, that frame's tracked persons out.

        Parameters
        ----------
        depth_by_camera : dict of camera name to (h, w) float32, metres, 0 = no measurement
            Cameras that dropped the frame are simply absent.
        frame_index : int
        time : float, seconds

        Returns
        -------
        list of Person (confirmed tracks seen in this frame)
        """
        if self.config.method == "single-raw":
            persons = self._process_raw(depth_by_camera, self._step_time(time))
            self.times.end_frame()
            return persons
        detections = self._detections(depth_by_camera, time)
        self._snapshot_people()
        return self.process_detections(detections, frame_index, time)

    def process_stream(self, frames: Iterable[tuple[int, float, dict[str, np.ndarray]]],
                       camera_stages=None, stop=None) -> Iterator[tuple[int, list[Person]]]:
        """:meth:`process` of every frame, each frame's camera stages run beside the previous frame's person stages.

        The same persons as :meth:`process` frame by frame (the camera stages
        are told only of the tracks' snapshot that :meth:`process` gives them
        too). The camera stages run in ``camera_stages``: by default a second
        process (:class:`runtime.camera_process.CameraStageProcess`) when
        ``camera_process`` is on, so that they use the second core (in a thread
        they would wait for the GIL the person stages hold); else in this
        thread, one after the other. After the last frame the camera state
        (background models, floor corrections) is this tracker's again. The
        stage times of a frame's camera stages are recorded with that frame.

        Parameters
        ----------
        frames : iterable of (frame index, time in seconds, depth by camera)
        camera_stages : an object with ``submit(depth, time, snapshot)``, ``result()``, ``finish()`` and
            ``close()`` (:class:`runtime.camera_process.CameraStageProcess`), optional
        stop : callable returning bool, optional
            Asked after each frame: True ends the stream there (the next frame, already handed to the camera
            stages, is dropped), as :meth:`process` frame by frame would stop.

        Yields
        ------
        (frame index, list of Person), in order, each once its person stages are done
        """
        if self.config.method == "single-raw":
            for index, time, depth in frames:
                yield index, self.process(depth, index, time)
            return
        from runtime.camera_process import CameraStageProcess, InlineCameraStages

        own = camera_stages is None
        if own:
            camera_stages = CameraStageProcess(self) if self.config.camera_process else InlineCameraStages(self)
        try:
            pending = None
            for index, time, depth in frames:
                if pending is not None:
                    yield self._person_stages_of(camera_stages, *pending, next_frame=(depth, time))
                    if stop is not None and stop():
                        camera_stages.result()  # the frame handed over: its person stages will not run
                        pending = None
                        break
                else:
                    camera_stages.submit(depth, time, self._people_before)
                pending = (index, time)
            if pending is not None:
                yield self._person_stages_of(camera_stages, *pending)
            camera_stages.finish()
        finally:
            if own:
                camera_stages.close()

    def people_snapshot(self) -> PeopleSnapshot:
        """The tracks as they are now, for a later frame's camera stages (:meth:`tracked_people`): what the
        master of a camera network sends its nodes before a frame's person stages (:mod:`runtime.net.master`)."""
        return PeopleSnapshot.of(self.tracks.tracks, self._last_time)

    def _snapshot_people(self) -> None:
        """Keep the tracks as they are now, before a frame's person stages, for the next frame's camera stages."""
        self._people_before = self.people_snapshot()

    def _person_stages_of(self, camera_stages, index: int, time: float, next_frame=None) -> tuple[int, list]:
        """The pending frame's detections from ``camera_stages``, the next frame handed to them, then this frame's
        person stages (:meth:`process_stream`)."""
        result = camera_stages.result()
        self._snapshot_people()
        if next_frame is not None:
            camera_stages.submit(*next_frame, self._people_before)
        self._record_camera_frame(result)
        return index, self.process_detections(result[0], index, time)

    def _dt(self, time: float) -> float:
        """Seconds from the previous frame to ``time`` (one frame period for the first)."""
        return 1.0 / self.rig.fps if self._last_time is None else float(time - self._last_time)

    def _step_time(self, time: float) -> float:
        """Seconds since the previous frame (:meth:`_dt`); starts a new frame."""
        dt = self._dt(time)
        self._last_time = float(time)
        self.last_views = []
        return dt

    def process_detections(self, detections_by_camera: dict[str, list[Detection]], frame_index: int,
                           time: float) -> list[Person]:
        """One frame's detections of every camera in, that frame's tracked persons out.

        Stages 3-8 (fusion, frontalization, virtual view, classification,
        joints, tracking): what the master of a camera network runs on the
        detections its nodes send (:mod:`runtime.net.master`);
        :meth:`process` is :meth:`camera_stage` of every camera, then this.

        Parameters
        ----------
        detections_by_camera : dict of camera name to list of Detection
            Cameras that dropped the frame are simply absent.
        frame_index : int
        time : float, seconds

        Returns
        -------
        list of Person (confirmed tracks seen in this frame)
        """
        if self.config.method == "single-raw" or self.classifier is None:
            raise ConfigError("process_detections: needs a classifier and a method other than single-raw "
                              "(single-raw classifies depth images, not detections)")
        unknown = sorted(set(detections_by_camera) - set(self.cameras))
        if unknown:
            raise DataError(f"process_detections: camera(s) {', '.join(unknown)} not among this tracker's "
                            f"cameras {', '.join(self.cameras)}")
        detections = {n: detections_by_camera[n] for n in self.cameras if n in detections_by_camera}
        dt = self._step_time(time)
        with self.times("fuse"):
            people = self.last_fused = fuse(detections, [n for n in self.order if n in detections], self.config.fuse)
        with self.times("track"):
            tracks = self.tracks.step(np.array([p.floor_xy for p in people]).reshape(-1, 2), dt)
        persons = []
        for person, track in zip(people, tracks, strict=True):
            facing, done = self._facing(person, track, dt)
            track.heading = facing
            frontal, view, pixels, labels, probs, votes = done or self._render_and_classify(person, facing)
            _count_view(track, probs)
            track.sure |= track.confirmed and track.looks_like_a_person(self.config.detect.keep_tracked_confidence)
            with self.times("joints"):
                rows = self._joints_from_view(view, pixels, labels, probs, person.height / REFERENCE_HEIGHT, votes,
                                              both=True)
            if self.config.fuse.camera_views and len(person.detections) > 1:
                # the standing height, or this frame's head top when higher (a jump lifts the legs with it)
                stature = max(track.standing_height, person.height)
                joints, conf = self._with_camera_views(person, facing, rows, stature, track, dt, frontal.side)
            else:
                with self.times("joints"):
                    joints, conf = self._blend(*rows)
            persons.extend(self._emit(track, joints, conf, dt, view, pixels, labels, facing, len(person.detections)))
        self.times.end_frame()
        return persons

    def _fitted_view(self, track: Track, key: str, joints: np.ndarray, conf: np.ndarray, predicted: np.ndarray,
                     dt: float, facing: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One view's estimates with their first row fitted on its own (``fuse.fit_views``).

        The view keeps its own bone lengths (``track.view_skeletons[key]``) and is fitted against the track's
        prediction with the track's rules, as a camera's own chain fits its skeleton before skeleton-level
        fusion: a wrist a camera put a metre from its elbow is pulled to forearm length before the combination
        weighs it. A view whose skeleton is implausible (head below hips, torso folded) gives no estimates.

        Parameters
        ----------
        track : Track, the person's track
        key : str, the view's name: "" the fused view, else the camera's
        joints : (k, 15, 3) float64, metres, world; conf : (k, 15) float64, the view's estimates
        predicted : (15, 3) float64, metres, the track's prediction for this frame (NaN where none)
        dt : float, seconds
        facing : (2,) float64, the person's facing direction on the floor

        Returns
        -------
        joints : (k, 15, 3) float64; conf : (k, 15) float64
        """
        skeleton = track.view_skeletons.get(key)
        if skeleton is None:
            skeleton = track.view_skeletons[key] = self._new_skeleton()
        with self.times("track"):
            out = self._fit(skeleton, joints[0], conf[0], predicted, dt, facing, False, track)
        if out is None:
            return np.full_like(joints, np.nan), np.zeros_like(conf)
        joints, conf = joints.copy(), conf.copy()
        joints[0], conf[0] = out
        return joints, conf

    def _new_skeleton(self) -> TrackSkeleton:
        """A track's (or one of its views') skeleton, learning its bone lengths for ``track.hold_lengths_s``."""
        return TrackSkeleton(hold_after_s=self.config.track.hold_lengths_s)

    def _fit(self, skeleton: TrackSkeleton, joints, conf, predicted, dt: float, facing, swaps: bool, track):
        """:meth:`TrackSkeleton.step` with the tracker's ``track`` settings (None: the skeleton is implausible)."""
        length = float(np.linalg.norm(facing))
        backward = -np.asarray(facing, dtype=np.float64) / length if length > 0 else None
        tcfg = self.config.track
        return skeleton.step(joints, conf, predicted, dt, swaps=swaps,
                             stature=track.standing_height if tcfg.limb_prior and track.standing_height > 0
                             else float("nan"),
                             backward=backward, floor=tcfg.feet_above_floor, level=tcfg.level_hips,
                             under=tcfg.ankles_under_knees, knee_limit_deg=tcfg.knee_limit_deg,
                             hips_cap=tcfg.hips_below_stature, apart=tcfg.legs_apart,
                             proportions=tcfg.limb_proportions)

    def _emit(self, track, joints, conf, dt, view, pixels, labels, facing, n_cameras: int = 1,
              min_confidence: float | None = None) -> list[Person]:
        """Fit, smooth and report one track's joints; ``min_confidence`` overrides
        ``track.min_forest_confidence`` (the person gate)."""
        with self.times("track"):
            if self.config.track.skeleton:
                if track.skeleton is None:
                    track.skeleton = self._new_skeleton()
                predicted = _prediction(track, dt)
                fitted = self._fit(track.skeleton, joints, conf, predicted, dt, facing, n_cameras > 1, track)
                if fitted is None:
                    if np.isfinite(predicted[JOINT_IDS["torso"]]).all() or not self.config.track.emit_implausible:
                        # implausible: the filters coast on their prediction
                        joints, conf = np.full(joints.shape, np.nan), np.zeros(len(conf))
                    # else the coast has run out: the frame's own skeleton beats a person without joints
                else:
                    joints, conf = fitted
            # restarts only for people several cameras see: one camera's wrong joints agree with themselves
            smooth, sconf = track.joints.update(joints, conf, dt, restarts=n_cameras > 1)
        img = np.zeros(view.depth.shape, np.uint8)
        if len(pixels):
            img[pixels[:, 0], pixels[:, 1]] = labels
        self.last_views.append(ViewResult(track.id, view, img, joints, conf, facing))
        gate = self.config.track.min_forest_confidence if min_confidence is None else min_confidence
        if min_confidence is None:
            track.confirmed |= sure_of_birth(track, self.tracks.tracks, self.config.track.sure_birth_confidence)
        if not track.confirmed or not track.looks_like_a_person(gate):
            return []
        if not np.isfinite(smooth).any():
            # the fit was implausible and the filters have coasted out: a person without a single joint
            # tells a user nothing (fresh oblique frames 32-33: scored as one spurious and one missed each)
            return []
        return [Person(id=track.id, joints=smooth, confidence=sconf)]

    def _process_raw(self, depth_by_camera, dt) -> list[Person]:
        """single_raw: classify every valid pixel of the one camera, no detection."""
        name = self.cameras[0]
        depth = depth_by_camera.get(name)
        with self.times("track"):
            if depth is None:
                self.tracks.step(np.zeros((0, 2)), dt)
                return []
        cam = self.rig.camera(name)
        intr = cam.intrinsics
        view = VirtualView(depth, intr, cam.world_from_camera, (0, intr.height, 0, intr.width))
        with self.times("classify"):
            pixels = foreground_pixels(depth, self.config.classify.stride)
            labels, probs, votes = classify_with_votes(self.classifier, depth, pixels, cam.world_from_camera, intr)
            labels = self.view_labels(depth, pixels, labels, probs, intr.fx, self.config.classify.stride)
        with self.times("joints"):
            joints, conf = self._joints_from_view(view, pixels, labels, probs, 1.0, votes)
        if not np.isfinite(joints).all(axis=1).any():
            with self.times("track"):
                self.tracks.step(np.zeros((0, 2)), dt)
            return []
        with self.times("track"):
            xy = np.nanmean(joints[:, :2], axis=0)
            (track,) = self.tracks.step(xy[None], dt)
        # the whole image is classified, floor and walls too: the forest's confidence says nothing of a body there
        return self._emit(track, joints, conf, dt, view, pixels, labels, np.zeros(2), min_confidence=0.0)


def _prediction(track: Track, dt: float) -> np.ndarray:
    """(15, 3) float64, metres: the track's joints predicted ``dt`` seconds on, NaN before its first update."""
    predicted = track.joints.predict(dt)
    return predicted if predicted.shape == (N_JOINTS, 3) else np.full((N_JOINTS, 3), np.nan)


def sure_of_birth(track: Track, tracks: list[Track], sure: float) -> bool:
    """Whether a track not yet confirmed is reported now, before ``birth_hits``: the forest's mean confidence
    over its views reaches ``sure`` (> 0) and no confirmed track is within :data:`SURE_BIRTH_CLEARANCE_M`
    (a one-frame split of a reported person waits like any other track)."""
    if track.confirmed or sure <= 0 or not track.looks_like_a_person(sure):
        return False
    return all(np.linalg.norm(np.asarray(t.xy) - track.xy) > SURE_BIRTH_CLEARANCE_M
               for t in tracks if t is not track and t.confirmed)


def _count_view(track: Track, probs: np.ndarray) -> None:
    """Add one classified view's mean max-probability to the track (how sure the forest is that it is a body:
    a coat stand's views 0.37, people's 0.52-0.62 on the suite)."""
    if len(probs):
        track.forest_confidence += float(probs.max(axis=1).mean())
        track.views += 1


def _reindex(triangles: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Triangles of the kept vertices only, renumbered for ``vertices[keep]``."""
    new_index = np.cumsum(keep) - 1
    return new_index[triangles[keep[triangles].all(axis=1)]]


def check_method(config: RuntimeConfig, rig: Rig, where: str = "<config>") -> None:
    """Raise ConfigError for a camera selection the rig cannot satisfy."""
    for n in list(config.cameras) + ([config.single_view] if config.single_view else []):
        if n not in rig.names:
            raise ConfigError(bad_value(where, "cameras" if n in config.cameras else "single_view", n,
                                        "one of " + ", ".join(rig.names)))
