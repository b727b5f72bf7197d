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

With ``votes`` the oracle is a perfect forest with offset votes too: each
pixel on a body votes, for every joint of that body, the true offset from
the surface point that labelled it (the nearest true surface point) to the
joint. A pixel whose back-projected point lies where the body is lands its
votes on the true joints; one that fusion, noise or calibration put off the
surface lands them off by as much. The voted joints then measure what the
fused geometry costs the voted pipeline, as the labels alone measure it for
the blob rules. :func:`main` (``runtime oracle``) runs it over recordings.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from depthskel.camera import Intrinsics, points_from_pixels, transform_points
from depthskel.config import option
from depthskel.errors import ConfigError, DataError, check_shape
from depthskel.joints import N_JOINTS
from depthskel.parts import N_PARTS
from runtime.config import RuntimeConfig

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
    votes : bool
        Give offset joint votes too (:attr:`has_votes`, :meth:`predict_votes`).

    Attributes
    ----------
    world_from_view : (4, 4) float64 or None
        Pose of the camera of the next :meth:`predict` image; set by
        :meth:`set_view`, which the tracker calls before classifying.
    last_distances : (n,) float64, metres
        Distance of each pixel of the last :meth:`predict` to the surface
        point that labelled it (a check that the pose was right).
    """

    has_mirror_votes = False
    """The true offsets need no tables of their own for mirrored back views."""

    def __init__(self, intrinsics: Intrinsics, training_view: dict | None = None, votes: bool = False):
        self.intrinsics = intrinsics
        self.has_votes = bool(votes)
        self.training_view = dict(training_view or DEFAULT_TRAINING_VIEW)
        self.world_from_view: np.ndarray | None = None
        self.last_distances = np.zeros(0)
        self._last_nearest = np.zeros(0, np.int64)  # the surface point of each pixel of the last predict
        self._tree: cKDTree | None = None
        self._parts = np.zeros(0, np.uint8)
        self._centres = np.zeros((0, 3))
        self._body_of = np.zeros(0, np.int64)
        self._joints = np.zeros((0, N_JOINTS, 3))

    def set_view(self, world_from_view: np.ndarray, intrinsics: Intrinsics | None = None) -> None:
        """Where the next image is seen from (called by runtime.classify.classify_pixels)."""
        self.world_from_view = np.asarray(world_from_view, dtype=np.float64)
        if intrinsics is not None:
            self.intrinsics = intrinsics

    def set_bodies(self, bodies) -> None:
        """The true posed bodies of the current frame (objects with vertices, faces, face_parts, joints)."""
        centres, parts, body_of, joints = [], [], [], []
        for k, b in enumerate(bodies):
            v = np.asarray(b.vertices, dtype=np.float64)
            f = np.asarray(b.faces, dtype=np.int64)
            centres.append(v[f].mean(axis=1))
            parts.append(np.asarray(b.face_parts, dtype=np.uint8))
            body_of.append(np.full(len(f), k, np.int64))
            joints.append(np.asarray(b.joints, dtype=np.float64) if self.has_votes else np.zeros((N_JOINTS, 3)))
        if not centres:
            self._tree, self._parts = None, np.zeros(0, np.uint8)
            return
        self._centres = np.concatenate(centres)
        self._tree = cKDTree(self._centres)
        self._parts = np.concatenate(parts)
        self._body_of = np.concatenate(body_of)
        self._joints = np.stack(joints)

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
        self._last_nearest = idx
        return labels.astype(np.uint8), probs

    def predict_votes(self, depth: np.ndarray, pixels: np.ndarray, mirrored: bool = False):
        """:meth:`predict` and the true offset votes (``votes``; the forest's ``predict_votes`` contract).

        Each pixel within :data:`FAR_DISTANCE` of a body votes once for every joint of that body, weight 1,
        with the offset from the surface point that labelled it to the joint, in the image's camera frame
        (mirrored or not: the offset is a rotation of the world's). Other pixels vote with weight 0.

        Returns
        -------
        labels : (n,) uint8; probs : (n, 24) float32, as :meth:`predict`
        votes : forest.classifier.Votes, ``offsets`` (n, 1, 15, 3) float32 metres, ``weights`` (n, 1, 15)
            float32, ``joints`` (n, 1, 15) int32
        """
        from forest.classifier import Votes

        if not self.has_votes:
            raise ConfigError("oracle: predict_votes of an oracle made without votes (OracleClassifier(votes=True))")
        labels, probs = self.predict(depth, pixels)
        idx = self._last_nearest
        offsets_world = self._joints[self._body_of[idx]] - self._centres[idx][:, None, :]
        # row vectors: the camera frame's offset is R^T applied to the world's, for a rotation or a reflection
        offsets = offsets_world @ self.world_from_view[:3, :3]
        near = (self.last_distances <= FAR_DISTANCE).astype(np.float32)
        n = len(pixels)
        weights = np.repeat(near[:, None], N_JOINTS, axis=1)[:, None, :]
        joints = np.broadcast_to(np.arange(N_JOINTS, dtype=np.int32), (n, 1, N_JOINTS)).copy()
        return labels, probs, Votes(offsets[:, None].astype(np.float32), weights, joints)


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
                   training_view: dict | None = None, votes: bool = False, bodies: SceneBodies | None = None):
    """A tracker of ``runtime.evaluation.methods.make(method)`` whose classifier is the oracle of ``recording``.

    Parameters
    ----------
    rig : Rig, the recording's rig (``depthskel.rig.Recording(recording).rig``)
    recording : path of a ``synth record`` recording
    config : RuntimeConfig, optional
    method : str, one of ``runtime.evaluation.methods.METHODS``, or ``multi-skeleton`` (every camera's
        single-view chain with the oracle, then the skeletons fused:
        :class:`runtime.evaluation.skeleton_fusion.SkeletonFusionTracker`)
    training_view : dict, optional (default :data:`DEFAULT_TRAINING_VIEW`)
    votes : bool, the oracle gives the true offset votes too (:meth:`OracleClassifier.predict_votes`)
    bodies : SceneBodies, optional
        The recording's true bodies, when already built (building them rebuilds the scene, about a second)

    Returns
    -------
    Tracker (a SkeletonFusionTracker for ``multi-skeleton``), with ``.classifier`` the :class:`OracleClassifier`
    """
    import dataclasses

    from runtime.evaluation import methods

    config = config or RuntimeConfig()
    # the labels are exact: averaging them over neighbours would only blur the parts' boundaries
    config = dataclasses.replace(config, classify=dataclasses.replace(config.classify, smooth_radius_m=0.0))
    oracle = OracleClassifier(rig.reference_camera.intrinsics, training_view, votes)
    bodies = bodies if bodies is not None else SceneBodies(recording)
    if method == "multi-skeleton":
        from runtime.evaluation.skeleton_fusion import SkeletonFusionTracker

        # each camera's single-view chain with the oracle: the skeletons' fusion gets perfect skeletons of each
        per_camera = methods.per_camera(rig, oracle, config)
        for tracker in per_camera.values():
            attach(tracker, oracle, bodies)
        return SkeletonFusionTracker(rig, oracle, config, trackers=per_camera)
    tracker = methods.make(method, rig, oracle, config)
    attach(tracker, oracle, bodies)
    return tracker


ORACLE_MODES = ("labels", "votes")
"""``labels``: true part labels, joints from the blob rules only; ``votes``: true labels and true offset votes
(the voted joints as the pipeline has them, :meth:`OracleClassifier.predict_votes`)."""


ORACLE_METHODS = ("multi-fused", "multi-skeleton")
"""The methods ``runtime oracle`` can run with the ground-truth classifier: fusing the cameras' depth before
classification, or each camera's skeleton after it."""


@dataclass
class OracleConfig:
    """``runtime oracle``: the pipeline's error with a ground-truth classifier."""

    recordings: list[str] = option([], "depth-rig/1 recordings written by synth record (their config.toml "
                                   "rebuilds the true bodies)")
    out: str = option("", "output folder: oracle.json, oracle.md, config.toml")
    frames: int = option(30, "the first this many frames of each recording (0: all)", lo=0)
    modes: list[str] = option(list(ORACLE_MODES), "what the oracle gives: labels (blob rules only) and/or votes "
                              "(labels and true offset votes)", choices=ORACLE_MODES)
    methods: list[str] = option(["multi-fused"], "the methods run with the oracle: multi-fused, and multi-skeleton "
                                "(the floor of fusing skeletons, to compare with multi-fused's)",
                                choices=ORACLE_METHODS)
    runtime: RuntimeConfig = option(RuntimeConfig(), "settings of the pipelines")


def floor_of_recording(folder: str | Path, config: OracleConfig, mode: str, progress: bool = True,
                       bodies: SceneBodies | None = None, method: str = "multi-fused") -> dict:
    """``method``'s scores on one recording with the oracle of ``mode`` (:func:`runtime.evaluation.scoring.score`);
    ``bodies``: the recording's :class:`SceneBodies` when already built.

    Returns
    -------
    dict: ``overall_error_mm``, ``group_error_mm``, ``missed``, ``spurious``, ``frames``
    """
    from depthskel.rig import Recording
    from runtime.evaluation.evaluate import _read_gt, run_methods, score_config
    from runtime.evaluation.scoring import ScoreConfig, score, yaw_rig

    folder = Path(folder)
    rec = Recording(folder)
    gt = _read_gt(folder)
    n = rec.n_frames if config.frames == 0 else min(config.frames, rec.n_frames)
    tracker = oracle_tracker(rec.rig, folder, config.runtime, method, votes=mode == "votes", bodies=bodies)
    frames, _, _ = run_methods(rec, {method: tracker}, n, f"oracle {method} {mode} {folder.name}", progress)
    s = score(frames[method], [f for f in gt if f.frame < n], yaw_rig(folder, rec.rig),
              config=score_config(method, ScoreConfig()))
    return {"overall_error_mm": s["overall_error_mm"], "group_error_mm": s["group_error_mm"],
            "joint_error_mm": s["joint_error_mm"], "missed": s["missed"], "spurious": s["spurious"], "frames": n}


def main(config: OracleConfig, progress: bool = True) -> dict:
    """Run the oracle of every mode over every recording; write oracle.json, oracle.md and config.toml."""
    from depthskel import config as dconfig
    from depthskel.io import atomic_write_json, atomic_write_text, check_writable_dir
    from depthskel.progress import summary
    from depthskel.provenance import git_commit

    if not config.recordings:
        raise ConfigError("oracle: 'recordings' is empty; expected recording folders written by synth record")
    if not config.out:
        raise ConfigError("oracle: 'out' is empty; expected an output folder")
    for r in config.recordings:
        if not (Path(r) / "gt.jsonl").is_file():
            raise DataError(f"{r}: no gt.jsonl; the oracle needs a recording written by synth record")
        SceneBodies(r)  # its config.toml must rebuild the scene, before anything runs
    out = check_writable_dir(config.out)
    rows = {}
    for r in config.recordings:
        bodies = SceneBodies(r)  # one scene for every mode (the checks above built and dropped theirs)
        rows[Path(r).name] = {method: {m: floor_of_recording(r, config, m, progress, bodies, method)
                                       for m in config.modes} for method in config.methods}
    report = {"git_commit": git_commit(), "frames": config.frames, "methods": list(config.methods),
              "modes": list(config.modes), "recordings": rows}
    columns = [(method, m) for method in config.methods for m in config.modes]
    lines = [f"# The ground-truth classifier's error (runtime oracle, {config.frames or 'all'} frames)",
             "", "| recording | " + " | ".join(f"{method} {m}, mm" for method, m in columns) + " |",
             "|---|" + "---:|" * len(columns)]
    for name, row in rows.items():
        lines.append(f"| {name} | " + " | ".join(f"{row[method][m]['overall_error_mm']:.1f}" for method, m in columns)
                     + " |")
    atomic_write_json(out / "oracle.json", report)
    atomic_write_text(out / "oracle.md", "\n".join(lines) + "\n")
    dconfig.save(config, out / "config.toml")
    worst = {c: max(row[c[0]][c[1]]["overall_error_mm"] for row in rows.values()) for c in columns}
    summary(f"runtime oracle: {len(rows)} recordings; worst " +
            ", ".join(f"{method} {m} {v:.1f} mm" for (method, m), v in worst.items()) + f" -> {out / 'oracle.md'}")
    return report
