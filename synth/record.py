"""``synth record``: multi-camera test recordings with ground-truth skeletons.

A recording (``depth-rig/1``, see CONVENTIONS.md) of a room with furniture and
person-sized clutter (:mod:`synth.room`), 1 to 3 procedural people moving
through it (walking paths, turning on the spot, arm motions, crouching,
standing still, or BVH clips) and 1 to 4 calibrated depth cameras mounted the
way a camera network is (2-3 m high, tilted down, around the area), rendered
with the sensor noise model at the configured frame rate. The output folder::

    rig.json          the calibration the runtime gets (with calibration noise, if configured)
    rig_true.json     the poses the frames were rendered with
    cam0/000000.png   16-bit depth, one folder per camera
    gt.jsonl          skeletons/1: every person, every frame; joints = PosedBody.joints
    gt_meta.jsonl     per frame and person: yaw relative to the reference camera, motion, position
    scene.json        room objects, body shapes, camera layout
    config.toml       the resolved configuration (seed included)
    labels/cam0/...   8-bit part labels of every frame (only with write_labels)

Seeds: training data (``synth generate``) uses seeds below
:data:`TRAINING_SEED_LIMIT`; recordings use seeds of at least
:data:`RECORDING_SEED_MIN`, so no test scene can repeat a training body or
pose stream. Each random part of a scene draws from its own stream keyed by
(seed, stream, index): the room, the camera slots and the people do not
depend on the number of cameras, so the 1/2/3/4-camera configs of one seed
are the same scene seen by more cameras.

The run is resumable: camera frames already on disk are kept (their content
depends only on the config, seed, frame and camera), the ground truth is
recomputed (posing is cheap) and written last, atomically.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from depthskel import config as dconfig
from depthskel.camera import KINECT_V1, KINECT_V2, Intrinsics, world_from_camera_look_at
from depthskel.config import option
from depthskel.errors import ConfigError, DataError, bad_value
from depthskel.io import atomic_write_bytes, atomic_write_json, atomic_write_text, check_writable_dir
from depthskel.progress import bar, stopwatch, summary
from depthskel.rig import CameraSpec, Rig, frame_path, write_frame, write_rig
from depthskel.seeds import RECORDING_SEED_MIN, TRAINING_SEED_LIMIT
from depthskel.skeletons import Frame, Person, SkeletonWriter
from synth.body import BodyModel, sample_shape
from synth.noise import NoiseConfig, apply_noise
from synth.pose import interpolate_pose, sample_pose, walk_cycle
from synth.render import DepthRenderer
from synth.room import Room, RoomConfig, build_room
from synth.views import roll_about_axis, wrap_deg, yaw_to_camera_deg

CONFIG_FILE = "config.toml"
TRUE_RIG_FILE = "rig_true.json"
META_FILE = "gt_meta.jsonl"
SCENE_FILE = "scene.json"
LABELS_DIR = "labels"

# Random streams of a scene: (seed, stream, index...) -> numpy Generator.
STREAM_ROOM, STREAM_CAMERAS, STREAM_CALIBRATION, STREAM_PEOPLE, STREAM_NOISE, STREAM_DROPS = range(1, 7)

MOTIONS = ("walk", "turn", "arms", "crouch", "still", "bvh")
"""Motion segments a person's script is made of."""

HOLD_MOTIONS = ("still", "arms", "crouch", "bvh")
"""Motions that keep the heading they start with (bvh: roughly)."""

ARM_POSE_KINDS = ("reach", "arms_raised")
"""Pose-sampler kinds used as keyframes of an ``arms`` segment."""

BODY_RADIUS_M = 0.3
"""metres: people keep their floor position this far from furniture footprints."""

STRIDE_PER_STATURE = 0.8
"""Length of one gait cycle (two steps) per metre of stature."""

ARM_KEY_S = 1.0
"""seconds: time between arm keyframes of an ``arms`` segment."""

CROUCH_MIN_S = 1.5
"""seconds: shortest crouch (down, hold, up)."""

BLEND_S = 0.3
"""seconds: pose blend at the start of a segment, so motion stays continuous."""

MIN_TURN_DEG = 15.0
"""degrees: a walk that starts more than this off the current heading turns on the spot first."""

WALK_DIRECTIONS = 6
"""Walking directions drawn per walk; the one with the most room ahead is taken."""

MIN_WALK_M = 0.5
"""metres: shortest walk worth a segment."""

WALK_CHECK_STEP_M = 0.05
"""metres: spacing of the yaw checks along a planned walk."""

EDGE_MARGIN_M = 0.05
"""metres: walks end this far inside the edge of the walking area."""

SEGMENT_TRIES = 40
"""Candidate segments drawn before the one with the most clearance is taken."""

YAW_SLACK_DEG = 10.0
"""degrees: tolerance on the yaw band while walking (the yaw drifts as the person moves)."""

CAMERA_MODELS = {"kinect_v1": KINECT_V1, "kinect_v2": KINECT_V2}
MAX_CAMERAS = 4
MAX_PEOPLE = 3


@dataclass
class CameraNetworkConfig:
    """The depth cameras: where they hang and how well they are calibrated."""

    count: int = option(2, "number of cameras (cam0 is the reference camera)", lo=1, hi=MAX_CAMERAS)
    model: str = option("kinect_v1", "camera intrinsics", choices=tuple(CAMERA_MODELS))
    image_scale: float = option(1.0, "resolution factor of the images (0.25 gives 160x120 for tests)", lo=0.1, hi=2.0)
    reference_azimuth_deg: float = option(
        0.0, "azimuth of cam0 about the area centre, degrees (0 = on the +x side)", lo=-180.0, hi=180.0
    )
    layout_deg: list[float] = option(
        [0.0, 180.0, 90.0, 270.0], "azimuth of camera k relative to cam0, degrees; camera k takes entry k",
        lo=-360.0, hi=360.0,
    )
    azimuth_jitter_deg: float = option(8.0, "random offset of each camera's azimuth, degrees", lo=0.0, hi=45.0)
    distance_m: list[float] = option(
        [2.5, 2.8],
        "horizontal distance of each camera from the area centre, metres (min, max)",
        lo=0.5,
        hi=15.0,
        length=2,
    )
    height_m: list[float] = option([2.0, 3.0], "mounting height, metres (min, max)", lo=0.3, hi=5.0, length=2)
    aim_height_m: list[float] = option(
        [0.8, 1.1], "height of the point each camera looks at, metres (min, max)", lo=0.0, hi=3.0, length=2
    )
    aim_offset_m: float = option(
        0.3, "horizontal random offset of that point from the area centre, metres", lo=0.0, hi=3.0
    )
    roll_jitter_deg: float = option(1.5, "random roll of each camera about its optical axis, degrees", lo=0.0, hi=20.0)
    calibration_rotation_deg: float = option(
        0.0, "calibration error written to rig.json: rotation of each camera pose about a random axis, degrees",
        lo=0.0, hi=20.0,
    )
    calibration_translation_m: float = option(
        0.0, "calibration error written to rig.json: shift of each camera in a random direction, metres", lo=0.0, hi=1.0
    )
    dropped_frame_fraction: float = option(
        0.0, "fraction of camera frames dropped (no file written), as unsynchronised networks do", lo=0.0, hi=0.5
    )


@dataclass
class PeopleConfig:
    """Who is in the scene and how they move."""

    count: int = option(1, "number of people", lo=1, hi=MAX_PEOPLE)
    area_radius_m: float = option(1.4, "people stay within this distance of the area centre, metres", lo=0.3, hi=10.0)
    yaw_range_deg: list[float] = option(
        [0.0, 180.0],
        "|yaw relative to cam0| people keep when they hold a direction, degrees (min, max); [0, 180] = any",
        lo=0.0, hi=180.0, length=2,
    )
    motions: list[str] = option(
        ["walk", "turn", "arms", "crouch", "still"], "motion segments to draw from", choices=MOTIONS
    )
    motion_weights: list[float] = option([3.0, 2.0, 2.0, 1.0, 1.0], "relative frequency of each motion", lo=0.0)
    segment_s: list[float] = option(
        [1.2, 2.5], "duration of a motion segment, seconds (min, max)", lo=0.1, hi=60.0, length=2
    )
    walk_speed_mps: list[float] = option(
        [0.6, 1.1], "walking speed, metres per second (min, max)", lo=0.1, hi=3.0, length=2
    )
    turn_speed_dps: list[float] = option(
        [60.0, 120.0], "turning speed, degrees per second (min, max)", lo=5.0, hi=720.0, length=2
    )
    turn_deg: list[float] = option(
        [60.0, 180.0], "size of a free turn on the spot, degrees (min, max)", lo=0.0, hi=360.0, length=2
    )
    min_separation_m: float = option(0.8, "least floor distance between two people, metres", lo=0.3, hi=5.0)
    bvh_dir: str = option("", "folder of BVH files for 'bvh' segments (empty: none)")


@dataclass
class RecordConfig:
    """Everything that defines a recording of ``synth record``."""

    seed: int = option(
        RECORDING_SEED_MIN,
        f"seed of the scene (>= {RECORDING_SEED_MIN}; training data uses < {TRAINING_SEED_LIMIT})",
        lo=RECORDING_SEED_MIN,
    )
    seed_range: list[int] = option(
        [RECORDING_SEED_MIN, RECORDING_SEED_MIN + 999_999], "seeds this config is meant for (min, max), inclusive",
        lo=RECORDING_SEED_MIN, length=2,
    )
    frames: int = option(60, "number of frames", lo=1, hi=100_000)
    fps: float = option(15.0, "frame rate, frames per second", lo=1.0, hi=120.0)
    write_labels: bool = option(False, "also write each frame's part labels to labels/<camera>/ (8-bit PNG)")
    cameras: CameraNetworkConfig = option(CameraNetworkConfig(), "the camera network")
    people: PeopleConfig = option(PeopleConfig(), "the people and their motion")
    room: RoomConfig = option(RoomConfig(), "the room")
    noise: NoiseConfig = option(NoiseConfig(), "sensor noise of every camera")

    def validate(self, where: str = "<config>"):
        lo, hi = self.seed_range
        if lo > hi:
            raise ConfigError(bad_value(where, "seed_range", self.seed_range, "min <= max"))
        if not lo <= self.seed <= hi:
            raise ConfigError(bad_value(where, "seed", self.seed, f"a seed in seed_range [{lo}, {hi}]"))
        cams, ppl = self.cameras, self.people
        if len(cams.layout_deg) < cams.count:
            raise ConfigError(
                bad_value(
                    where, "cameras.layout_deg", cams.layout_deg, f"at least cameras.count = {cams.count} entries"
                )
            )
        for key in ("distance_m", "height_m", "aim_height_m"):
            a, b = getattr(cams, key)
            if a > b:
                raise ConfigError(bad_value(where, f"cameras.{key}", [a, b], "min <= max"))
        for key in ("yaw_range_deg", "segment_s", "walk_speed_mps", "turn_speed_dps", "turn_deg"):
            a, b = getattr(ppl, key)
            if a > b:
                raise ConfigError(bad_value(where, f"people.{key}", [a, b], "min <= max"))
        if len(ppl.motion_weights) != len(ppl.motions) or not any(w > 0 for w in ppl.motion_weights):
            raise ConfigError(bad_value(where, "people.motion_weights", ppl.motion_weights,
                                        f"{len(ppl.motions)} weights (one per people.motions entry), not all 0"))
        if "bvh" in ppl.motions and not ppl.bvh_dir:
            raise ConfigError(
                bad_value(where, "people.bvh_dir", ppl.bvh_dir, "a folder of BVH files when motions has 'bvh'")
            )
        inner = min(self.room.width_m, self.room.length_m) / 2
        if cams.distance_m[1] > inner - 0.1:
            raise ConfigError(
                bad_value(
                    where,
                    "cameras.distance_m",
                    cams.distance_m,
                    f"cameras inside the room: max < {inner - 0.1:g} m (half the room's smaller side - 0.1)",
                )
            )
        if ppl.area_radius_m > inner - BODY_RADIUS_M:
            raise ConfigError(
                bad_value(where, "people.area_radius_m", ppl.area_radius_m, f"<= {inner - BODY_RADIUS_M:g} m")
            )


# ---------------------------------------------------------------------------
# Pure helpers
# ---------------------------------------------------------------------------


def stream_rng(seed: int, stream: int, *keys: int) -> np.random.Generator:
    """The random generator of one stream of a scene (independent of all others)."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(stream), *map(int, keys)]))


def heading_for_yaw(position_xy, yaw_deg: float, camera_xy) -> float:
    """Heading (radians) that gives a person at ``position_xy`` the yaw ``yaw_deg`` to the camera."""
    d = np.asarray(camera_xy, dtype=np.float64) - np.asarray(position_xy, dtype=np.float64)
    return float(np.arctan2(d[1], d[0]) - np.radians(yaw_deg))


def perturb_pose(world_from_camera: np.ndarray, rotation_deg: float, translation_m: float,
                 rng: np.random.Generator) -> np.ndarray:
    """A camera pose with a calibration error of exactly the given size.

    The rotation error turns the camera about its own centre by ``rotation_deg``
    about a uniformly random axis; the translation error moves the centre by
    ``translation_m`` in a uniformly random direction.

    Parameters
    ----------
    world_from_camera : (4, 4) float64
    rotation_deg : float, degrees
    translation_m : float, metres
    rng : numpy Generator

    Returns
    -------
    (4, 4) float64, the perturbed world_from_camera
    """
    from scipy.spatial.transform import Rotation

    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    shift = rng.normal(size=3)
    shift /= np.linalg.norm(shift)
    out = np.array(world_from_camera, dtype=np.float64)
    out[:3, :3] = Rotation.from_rotvec(axis * np.radians(rotation_deg)).as_matrix() @ out[:3, :3]
    out[:3, 3] = out[:3, 3] + translation_m * shift
    return out


def camera_poses(cfg: CameraNetworkConfig, rng: np.random.Generator) -> list[tuple[float, np.ndarray]]:
    """Poses of every camera slot of the layout (not only the first ``count``).

    Each slot draws its jitter in turn from ``rng`` whether it is used or not,
    so camera k is the same in every config that has it.

    Returns
    -------
    list of (azimuth_deg, world_from_camera (4, 4) float64), one per layout entry
    """
    out = []
    for offset in cfg.layout_deg:
        az = cfg.reference_azimuth_deg + offset + rng.uniform(-1, 1) * cfg.azimuth_jitter_deg
        dist = rng.uniform(*cfg.distance_m)
        height = rng.uniform(*cfg.height_m)
        aim = np.r_[rng.uniform(-1, 1, size=2) * cfg.aim_offset_m / math.sqrt(2), rng.uniform(*cfg.aim_height_m)]
        roll = np.radians(rng.uniform(-1, 1) * cfg.roll_jitter_deg)
        position = np.array([dist * math.cos(math.radians(az)), dist * math.sin(math.radians(az)), height])
        out.append((float(wrap_deg(az)), roll_about_axis(world_from_camera_look_at(position, aim), roll)))
    return out


def make_rigs(cfg: RecordConfig, seed: int) -> tuple[Rig, Rig, list[float]]:
    """(true rig, rig with calibration noise, camera azimuths) of a scene."""
    intr = CAMERA_MODELS[cfg.cameras.model]
    if cfg.cameras.image_scale != 1.0:
        intr = intr.scaled(cfg.cameras.image_scale)
    slots = camera_poses(cfg.cameras, stream_rng(seed, STREAM_CAMERAS))[: cfg.cameras.count]
    true_cams, noisy_cams = [], []
    for k, (_, pose) in enumerate(slots):
        name = f"cam{k}"
        true_cams.append(CameraSpec(name, intr, pose))
        noisy = perturb_pose(pose, cfg.cameras.calibration_rotation_deg, cfg.cameras.calibration_translation_m,
                             stream_rng(seed, STREAM_CALIBRATION, k))
        noisy_cams.append(CameraSpec(name, intr, noisy))
    return (Rig(tuple(true_cams), fps=cfg.fps, reference="cam0"),
            Rig(tuple(noisy_cams), fps=cfg.fps, reference="cam0"),
            [az for az, _ in slots])


def dropped(seed: int, frame: int, camera_index: int, fraction: float) -> bool:
    """Whether camera ``camera_index`` drops frame ``frame`` (deterministic)."""
    return fraction > 0 and stream_rng(seed, STREAM_DROPS, frame, camera_index).random() < fraction


# ---------------------------------------------------------------------------
# People: a script of motion segments per person
# ---------------------------------------------------------------------------


@dataclass
class Track:
    """One person's motion over the whole recording.

    Attributes
    ----------
    person_id : int
    model : synth.body.BodyModel
    poses : list of synth.pose.Pose, one per frame (heading and position set)
    motions : list of str, the motion segment of each frame
    """

    person_id: int
    model: object
    poses: list = field(default_factory=list)
    motions: list[str] = field(default_factory=list)

    @property
    def positions(self) -> np.ndarray:
        """(n, 2) float64, metres: floor position per frame."""
        return np.array([p.position_xy for p in self.poses], dtype=np.float64).reshape(-1, 2)

    @property
    def headings(self) -> np.ndarray:
        """(n,) float64, radians: heading per frame."""
        return np.array([p.heading_rad for p in self.poses], dtype=np.float64)


@dataclass
class _Segment:
    poses: list
    motion: str


def _smooth(t):
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3 - 2 * t)


def _placed(pose, heading: float, xy) -> object:
    return dataclasses.replace(pose, heading_rad=float(heading), position_xy=(float(xy[0]), float(xy[1])))


class _Planner:
    """Draws one person's motion script, keeping clear of furniture and earlier people."""

    def __init__(self, cfg: RecordConfig, rng, room: Room, camera_xy, others: list[Track], stature_m: float, bvh):
        self.cfg, self.p, self.rng, self.room = cfg, cfg.people, rng, room
        self.camera_xy = np.asarray(camera_xy, dtype=np.float64)
        self.others = others
        self.fps = cfg.fps
        self.stride_m = STRIDE_PER_STATURE * stature_m
        self.bvh = bvh
        lo, hi = self.p.yaw_range_deg
        self.banded = not (lo <= 0.0 and hi >= 180.0)

    # -- constraints --------------------------------------------------------
    def clearance(self, positions: np.ndarray, start: int) -> float:
        """Smallest margin (metres, negative = violated) of a run of positions from frame ``start``."""
        r = np.linalg.norm(positions, axis=1)
        margin = float(np.min(self.p.area_radius_m - r))
        for fx, fy, fr in self.room.footprints:
            d = np.hypot(positions[:, 0] - fx, positions[:, 1] - fy)
            margin = min(margin, float(np.min(d - fr - BODY_RADIUS_M)))
        for other in self.others:
            theirs = other.positions[start: start + len(positions)]
            d = np.linalg.norm(positions[: len(theirs)] - theirs, axis=1)
            if len(d):
                margin = min(margin, float(np.min(d - self.p.min_separation_m)))
        return margin

    def band_yaw(self) -> float:
        lo, hi = self.p.yaw_range_deg
        return float(self.rng.uniform(lo, hi) * self.rng.choice([-1.0, 1.0]))

    def in_band(self, yaw_deg, slack: float = 0.0) -> bool:
        lo, hi = self.p.yaw_range_deg
        a = np.abs(np.asarray(yaw_deg))
        return bool(np.all((a >= lo - slack) & (a <= hi + slack)))

    # -- segments -----------------------------------------------------------
    def frames(self, seconds: float) -> int:
        return max(1, int(round(seconds * self.fps)))

    def blend(self, prev, target, i: int):
        """Pose ``target`` eased in from ``prev`` over the first BLEND_S seconds."""
        n = max(1, int(round(BLEND_S * self.fps)))
        return target if i >= n else interpolate_pose(prev, target, _smooth((i + 1) / n))

    def hold(self, prev, xy, heading, n: int, keys: list, motion: str) -> _Segment:
        """Stand at ``xy`` passing through the keyframe poses ``keys`` evenly over ``n`` frames."""
        keys = [prev] + keys
        poses = []
        for i in range(n):
            s = (i + 1) / n * (len(keys) - 1)
            k = min(int(s), len(keys) - 2)
            poses.append(_placed(interpolate_pose(keys[k], keys[k + 1], _smooth(s - k)), heading, xy))
        return _Segment(poses, motion)

    def turn_frames(self, prev, xy, h0: float, h1: float, target_pose) -> list:
        dh = (h1 - h0 + np.pi) % (2 * np.pi) - np.pi
        n = self.frames(abs(np.degrees(dh)) / self.rng.uniform(*self.p.turn_speed_dps))
        return [_placed(self.blend(prev, target_pose, i), h0 + dh * _smooth((i + 1) / n), xy) for i in range(n)]

    def seg_still(self, prev, xy, heading, seconds):
        n = self.frames(seconds)
        keys = [sample_pose(self.rng, kind="stand"), sample_pose(self.rng, kind="stand")]
        return self.hold(prev, xy, heading, n, keys, "still")

    def seg_arms(self, prev, xy, heading, seconds):
        n = self.frames(seconds)
        k = max(1, int(round(seconds / ARM_KEY_S)))
        keys = [sample_pose(self.rng, kind=str(self.rng.choice(ARM_POSE_KINDS))) for _ in range(k)]
        return self.hold(prev, xy, heading, n, keys + [sample_pose(self.rng, kind="stand")], "arms")

    def seg_crouch(self, prev, xy, heading, seconds):
        n = self.frames(max(seconds, CROUCH_MIN_S))
        down = sample_pose(self.rng, kind="crouch")
        return self.hold(prev, xy, heading, n, [down, down, sample_pose(self.rng, kind="stand")], "crouch")

    def seg_turn(self, prev, xy, heading, seconds):
        if self.banded:
            h1 = heading_for_yaw(xy, self.band_yaw(), self.camera_xy)
        else:
            h1 = heading + np.radians(self.rng.uniform(*self.p.turn_deg)) * self.rng.choice([-1.0, 1.0])
        if abs(wrap_deg(np.degrees(h1 - heading))) < MIN_TURN_DEG:
            return _Segment([], "reject")
        return _Segment(self.turn_frames(prev, xy, heading, h1, sample_pose(self.rng, kind="stand")), "turn")

    def room_ahead(self, xy, direction: float) -> float:
        """Distance (metres) from ``xy`` along ``direction`` to the edge of the walking area."""
        unit = np.array([math.cos(direction), math.sin(direction)])
        radius = self.p.area_radius_m - EDGE_MARGIN_M
        b = float(xy @ unit)
        disc = b * b - (float(xy @ xy) - radius * radius)
        return max(0.0, -b + math.sqrt(disc)) if disc > 0 else 0.0

    def walkable(self, xy, direction: float) -> float:
        """How far (metres) a walk from ``xy`` along ``direction`` may go.

        Up to the edge of the walking area and, with a yaw band, until the yaw
        to the reference camera drifts more than YAW_SLACK_DEG out of it.
        """
        length = self.room_ahead(xy, direction)
        if not self.banded or length <= 0:
            return length
        unit = np.array([math.cos(direction), math.sin(direction)])
        s = np.arange(0.0, length + 1e-9, WALK_CHECK_STEP_M)
        yaw = yaw_to_camera_deg(xy + s[:, None] * unit, direction, self.camera_xy)
        lo, hi = self.p.yaw_range_deg
        bad = np.flatnonzero((np.abs(yaw) < lo - YAW_SLACK_DEG) | (np.abs(yaw) > hi + YAW_SLACK_DEG))
        return length if bad.size == 0 else float(s[bad[0]] - WALK_CHECK_STEP_M) if bad[0] > 0 else 0.0

    def seg_walk(self, prev, xy, heading, seconds):
        xy = np.asarray(xy, dtype=np.float64)
        # Of a few directions allowed by the yaw band, take the one with the most room ahead.
        directions = [heading_for_yaw(xy, self.band_yaw(), self.camera_xy) if self.banded
                      else self.rng.uniform(-np.pi, np.pi) for _ in range(WALK_DIRECTIONS)]
        room = [self.walkable(xy, d) for d in directions]
        direction = directions[int(np.argmax(room))]
        speed = self.rng.uniform(*self.p.walk_speed_mps)
        length = min(speed * seconds, max(room))
        if length < MIN_WALK_M:
            return _Segment([], "reject")
        poses = []
        if abs(wrap_deg(np.degrees(direction - heading))) > MIN_TURN_DEG:
            poses = self.turn_frames(prev, xy, heading, direction, sample_pose(self.rng, kind="stand"))
            prev = poses[-1]
        n = self.frames(length / speed)
        step = length / n
        unit = np.array([math.cos(direction), math.sin(direction)])
        phase0 = self.rng.uniform(0.0, 1.0)
        for i in range(n):
            p = xy + unit * step * (i + 1)
            walk = walk_cycle(phase0 + step * (i + 1) / self.stride_m)
            poses.append(_placed(self.blend(prev, walk, i), direction, p))
        return _Segment(poses, "walk")

    def seg_bvh(self, prev, xy, heading, seconds):
        motion = self.bvh[int(self.rng.integers(len(self.bvh)))]
        n = self.frames(seconds)
        span = int(math.ceil(n * motion.fps / self.fps))
        start = int(self.rng.integers(0, max(1, motion.n_frames - span)))
        first = motion.pose(start)
        rot = heading - first.heading_rad
        c, s = math.cos(rot), math.sin(rot)
        poses = []
        for i in range(n):
            src = motion.pose(min(start + int(round((i + 1) * motion.fps / self.fps)), motion.n_frames - 1))
            d = np.asarray(src.position_xy) - np.asarray(first.position_xy)
            p = np.asarray(xy) + np.array([c * d[0] - s * d[1], s * d[0] + c * d[1]])
            poses.append(_placed(self.blend(prev, src, i), src.heading_rad + rot, p))
        return _Segment(poses, "bvh")

    # -- the script ---------------------------------------------------------
    def start(self, n_frames: int):
        """A starting position where the person could stand all along, and a heading."""
        best, best_margin = None, -np.inf
        for _ in range(SEGMENT_TRIES * 5):
            r = self.p.area_radius_m * math.sqrt(self.rng.uniform(0.0, 0.8))
            a = self.rng.uniform(-np.pi, np.pi)
            xy = np.array([r * math.cos(a), r * math.sin(a)])
            margin = self.clearance(np.repeat(xy[None], n_frames, axis=0), 0)
            if margin > best_margin:
                best, best_margin = xy, margin
            if margin >= 0:
                break
        if self.banded:
            heading = heading_for_yaw(best, self.band_yaw(), self.camera_xy)
        else:
            heading = self.rng.uniform(-np.pi, np.pi)
        return best, heading

    def script(self, n_frames: int) -> tuple[list, list[str]]:
        xy, heading = self.start(n_frames)
        prev = _placed(sample_pose(self.rng, kind="stand"), heading, xy)
        makers = {"walk": self.seg_walk, "turn": self.seg_turn, "arms": self.seg_arms,
                  "crouch": self.seg_crouch, "still": self.seg_still, "bvh": self.seg_bvh}
        weights = np.asarray(self.p.motion_weights, dtype=np.float64)
        weights = weights / weights.sum()
        poses, motions = [], []
        last = ""
        while len(poses) < n_frames:
            best, best_margin = None, -np.inf
            yaw_ok = not self.banded or self.in_band(yaw_to_camera_deg(xy, heading, self.camera_xy))
            for attempt in range(SEGMENT_TRIES):
                kind = str(self.rng.choice(self.p.motions, p=weights))
                if kind == last and len(self.p.motions) > 1 and attempt < SEGMENT_TRIES // 2:
                    continue  # variety: the same motion twice in a row only when little else fits
                if attempt >= SEGMENT_TRIES - 2:
                    # Always possible where the person already stands (a turn if the yaw left the band).
                    kind = "still" if yaw_ok else "turn"
                if kind in HOLD_MOTIONS and not yaw_ok:
                    continue  # holding a direction outside the yaw band: turn or walk first
                seg = makers[kind](prev, xy, heading, self.rng.uniform(*self.p.segment_s))
                if seg.motion == "reject":
                    continue
                # The segment, then standing at its end until the last frame, must be clear: so
                # standing still stays a safe choice for every later segment.
                path = np.array([q.position_xy for q in seg.poses])
                rest = max(0, n_frames - len(poses) - len(path))
                path = np.vstack([path, np.repeat(path[-1:], rest, axis=0)])
                margin = self.clearance(path, len(poses))
                if margin >= 0:
                    best = seg
                    break
                if margin > best_margin:
                    best, best_margin = seg, margin
            if best is None:  # every candidate was impossible: stand (safe by construction)
                best = self.seg_still(prev, xy, heading, self.p.segment_s[0])
            poses.extend(best.poses)
            motions.extend([best.motion] * len(best.poses))
            last = best.motion
            prev = best.poses[-1]
            xy, heading = np.asarray(prev.position_xy), prev.heading_rad
        return poses[:n_frames], motions[:n_frames]


def stature_of(shape) -> float:
    """Stature of a body shape, metres."""
    return float(shape.stature_m)


# ---------------------------------------------------------------------------
# The scene
# ---------------------------------------------------------------------------


@dataclass
class Scene:
    """Everything of a recording that is drawn at random, before rendering.

    Attributes
    ----------
    rig_true : Rig, the camera poses frames are rendered with
    rig_written : Rig, the calibration written to rig.json (with calibration noise)
    room : Room
    tracks : list of Track
    camera_azimuths_deg : list of float
    """

    rig_true: Rig
    rig_written: Rig
    room: Room
    tracks: list[Track]
    camera_azimuths_deg: list[float]

    def bodies(self, frame: int) -> list:
        """The posed bodies (synth.body.PosedBody) of every person at ``frame``."""
        return [t.model.pose(t.poses[frame]) for t in self.tracks]


def build_scene(cfg: RecordConfig, seed: int | None = None) -> Scene:
    """Draw the room, the cameras and every person's motion of a recording.

    Parameters
    ----------
    cfg : RecordConfig
    seed : int, optional
        Overrides ``cfg.seed``.

    Returns
    -------
    Scene
    """
    seed = cfg.seed if seed is None else int(seed)
    rig_true, rig_written, azimuths = make_rigs(cfg, seed)
    # Clutter keeps clear of every camera slot of the layout, so it does not
    # depend on how many cameras this config uses.
    all_az = [az for az, _ in camera_poses(cfg.cameras, stream_rng(seed, STREAM_CAMERAS))]
    room = build_room(cfg.room, stream_rng(seed, STREAM_ROOM), camera_azimuths_deg=all_az,
                      reference_azimuth_deg=cfg.cameras.reference_azimuth_deg)
    bvh = None
    if "bvh" in cfg.people.motions:
        from synth.bvh import load_bvh_dir  # only recordings that play BVH clips need the parser

        bvh = load_bvh_dir(cfg.people.bvh_dir)
    if bvh is not None and not bvh:
        raise DataError(f"{cfg.people.bvh_dir}: no BVH files found (people.bvh_dir)")
    camera_xy = rig_true.reference_camera.world_from_camera[:2, 3]
    tracks: list[Track] = []
    for k in range(cfg.people.count):
        rng = stream_rng(seed, STREAM_PEOPLE, k)
        shape = sample_shape(rng)
        planner = _Planner(cfg, rng, room, camera_xy, tracks, stature_of(shape), bvh)
        poses, motions = planner.script(cfg.frames)
        tracks.append(Track(person_id=k + 1, model=BodyModel(shape), poses=poses, motions=motions))
    return Scene(rig_true, rig_written, room, tracks, azimuths)


# ---------------------------------------------------------------------------
# Writing a recording
# ---------------------------------------------------------------------------


def labels_path(folder, camera: str, index: int) -> Path:
    return Path(folder) / LABELS_DIR / frame_path("", camera, index)


def _write_labels(path: Path, labels: np.ndarray) -> None:
    import cv2

    ok, buf = cv2.imencode(".png", np.ascontiguousarray(labels, dtype=np.uint8))
    if not ok:
        raise DataError(f"{path}: PNG encoding failed")
    atomic_write_bytes(path, buf.tobytes())


def _check_resume(out: Path, cfg: RecordConfig, overwrite: bool) -> None:
    saved = out / CONFIG_FILE
    if not saved.is_file() or overwrite:
        return
    old = dconfig.flatten(dconfig.to_dict(dconfig.load(RecordConfig, saved)))
    new = dconfig.flatten(dconfig.to_dict(cfg))
    for key in new:
        if old.get(key) != new[key]:
            raise ConfigError(
                f"{out}: holds a recording made with a different config (key '{key}' was {old.get(key)!r}, "
                f"now {new[key]!r}); choose another --out or pass overwrite"
            )


def _person_meta(track: Track, frame: int, camera_xy) -> dict:
    pose = track.poses[frame]
    return {
        "id": track.person_id,
        "yaw_deg": round(float(yaw_to_camera_deg(pose.position_xy, pose.heading_rad, camera_xy)), 3),
        "heading_deg": round(float(wrap_deg(np.degrees(pose.heading_rad))), 3),
        "position_xy": [round(float(v), 4) for v in pose.position_xy],
        "motion": track.motions[frame],
        "pose_kind": pose.kind,
    }


def _scene_json(scene: Scene, cfg: RecordConfig, seed: int) -> dict:
    def shape_json(model):
        shape = getattr(model, "shape", None)
        if dataclasses.is_dataclass(shape):
            return {k: (v if isinstance(v, (int, float, str, bool)) else str(v))
                    for k, v in dataclasses.asdict(shape).items()}
        return None

    return {
        "seed": seed,
        "room": scene.room.to_json(),
        "camera_azimuths_deg": [round(a, 3) for a in scene.camera_azimuths_deg],
        "calibration_error": {"rotation_deg": cfg.cameras.calibration_rotation_deg,
                              "translation_m": cfg.cameras.calibration_translation_m},
        "people": [{"id": t.person_id, "shape": shape_json(t.model)} for t in scene.tracks],
    }


def main(config: RecordConfig | str | os.PathLike | None, out: str | os.PathLike, seed: int | None = None,
         overwrite: bool = False,
         progress: bool = True) -> Path:
    """Render a recording (what ``synth record`` runs).

    Parameters
    ----------
    config : RecordConfig, or the path of its TOML file (None: the defaults)
    out : path, the recording folder
    seed : int, optional
        Overrides ``config.seed`` (must be in ``config.seed_range``).
    overwrite : bool
        Re-render every frame even when ``out`` holds a recording of a different config.
    progress : bool
        Show the progress bar.

    Returns
    -------
    Path of the recording folder
    """
    cfg = config if isinstance(config, RecordConfig) else dconfig.load(RecordConfig, config)
    if seed is not None:
        cfg = dataclasses.replace(cfg, seed=int(seed))
        cfg.validate(f"--seed {seed}")
    out = check_writable_dir(out, "recording folder")
    _check_resume(out, cfg, overwrite)
    dconfig.save(cfg, out / CONFIG_FILE)

    with stopwatch() as elapsed:
        scene = build_scene(cfg)
        write_rig(out, scene.rig_written)
        atomic_write_json(out / TRUE_RIG_FILE, scene.rig_true.to_json())
        atomic_write_json(out / SCENE_FILE, _scene_json(scene, cfg, cfg.seed))
        intr: Intrinsics = scene.rig_true.cameras[0].intrinsics
        camera_xy = scene.rig_true.reference_camera.world_from_camera[:2, 3]
        frames, meta = [], []
        rendered = kept = 0
        renderer = None
        try:
            with bar(cfg.frames, "record", unit="frame", disable=not progress) as pbar:
                for f in range(cfg.frames):
                    bodies = scene.bodies(f)
                    frames.append(
                        Frame(
                            f,
                            f / cfg.fps,
                            [Person(t.person_id, b.joints) for t, b in zip(scene.tracks, bodies, strict=True)],
                        )
                    )
                    meta.append({"frame": f, "persons": [_person_meta(t, f, camera_xy) for t in scene.tracks]})
                    for k, cam in enumerate(scene.rig_true.cameras):
                        if dropped(cfg.seed, f, k, cfg.cameras.dropped_frame_fraction):
                            continue
                        done = frame_path(out, cam.name, f).is_file() and (
                            not cfg.write_labels or labels_path(out, cam.name, f).is_file())
                        if done and not overwrite:
                            kept += 1
                            continue
                        if renderer is None:
                            renderer = DepthRenderer(intr)
                        depth, labels = renderer.render(bodies + scene.room.meshes, cam.world_from_camera)
                        depth, labels = apply_noise(
                            depth, labels, intr, cfg.noise, stream_rng(cfg.seed, STREAM_NOISE, f, k)
                        )
                        write_frame(out, cam, f, depth)
                        if cfg.write_labels:
                            _write_labels(labels_path(out, cam.name, f), labels)
                        rendered += 1
                    pbar.update(1)
        finally:
            if renderer is not None:
                renderer.close()
        with SkeletonWriter(out / "gt.jsonl") as writer:
            for fr in frames:
                writer.write(fr)
        atomic_write_text(out / META_FILE, "".join(json.dumps(m, separators=(",", ":")) + "\n" for m in meta))
    seconds = elapsed()
    summary(
        f"recorded {cfg.frames} frames x {cfg.cameras.count} camera(s), {cfg.people.count} person(s), seed {cfg.seed}: "
        f"{rendered} images rendered, {kept} kept from an earlier run, in {seconds:.1f} s "
        f"({rendered / max(seconds, 1e-9):.1f} images/s) -> {out}"
    )
    return out
