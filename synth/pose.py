"""Poses of the procedural body: the :class:`Pose` record, rotation helpers,
a random pose sampler within anatomical joint limits, interpolation and a
walk-cycle generator.

Angles follow the body frame of :mod:`synth.skeleton` (x forward, y the
body's own left, z up). Signs of the anatomical angles used below:

- trunk / neck flexion (bend forward) is a rotation about +y;
- lateral bend to the left is a rotation about -x;
- twist / head turn to the left is a rotation about +z;
- hip flexion (thigh forward) is a rotation about -y, hip abduction is
  relative to the rest stance (legs already 4 degrees apart), knee flexion (shin
  backward) about +y, ankle dorsiflexion (toes up) about -y;
- the upper arm is aimed by an elevation (0 = hanging straight down,
  90 = horizontal, 180 = straight up) and an azimuth (0 = forward,
  90 = out to the side, negative = across the body) in the chest frame; elbow
  flexion brings the forearm toward the front of the upper arm.

The joint limits are in :data:`JOINT_LIMITS_DEG` (and ``synth/BODY.md``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from synth import skeleton as sk
from synth.shape import BodyShape

POSE_KINDS: tuple[str, ...] = ("stand", "walk", "reach", "arms_raised", "crouch", "turn", "lean", "mix", "touch")
"""Families of the pose sampler."""

DEFAULT_KIND_WEIGHTS: dict[str, float] = {
    "stand": 0.16,
    "walk": 0.18,
    "reach": 0.16,
    "arms_raised": 0.08,
    "crouch": 0.10,
    "turn": 0.10,
    "lean": 0.10,
    "mix": 0.12,
    "touch": 0.0,
}
"""Default probability of each kind when :func:`sample_pose` picks one. ``touch`` is not in the default mix
(the shipped model's training images were rendered without it); ``forest make-model`` renders it as an extra
set of its own (``[data] extra_kinds``)."""

JOINT_LIMITS_DEG: dict[str, tuple[float, float]] = {
    "trunk_flexion": (-25.0, 95.0),
    "trunk_lateral": (-35.0, 35.0),
    "trunk_twist": (-50.0, 50.0),
    "neck_flexion": (-45.0, 55.0),
    "neck_lateral": (-35.0, 35.0),
    "neck_twist": (-75.0, 75.0),
    "clavicle_elevation": (-5.0, 30.0),
    "clavicle_protraction": (-15.0, 20.0),
    "arm_elevation": (0.0, 180.0),
    "arm_azimuth": (-50.0, 130.0),
    "arm_twist": (-60.0, 60.0),
    "elbow_flexion": (0.0, 145.0),
    "wrist_flexion": (-60.0, 60.0),
    "forearm_pronation": (-70.0, 70.0),
    "hip_flexion": (-25.0, 130.0),
    "hip_abduction": (-20.0, 45.0),
    "hip_twist": (-35.0, 35.0),
    "knee_flexion": (0.0, 150.0),
    "ankle_dorsiflexion": (-45.0, 35.0),
    "pelvis_pitch": (-15.0, 75.0),
    "pelvis_roll": (-12.0, 12.0),
}
"""Anatomical ranges (degrees) every sampled pose stays within."""

MAX_TRIES = 25
"""Resampling attempts before falling back to relaxed arms."""

TORSO_CLEAR_HALF_DEPTH = 0.070
"""Fraction of stature: half depth of the keep-out ellipse around the trunk
axis that hands and elbows must stay outside of (arms through the torso)."""
TORSO_CLEAR_HALF_WIDTH = 0.090
"""Fraction of stature: half width of that ellipse."""
THIGH_CLEAR_RADIUS = 0.045
"""Fraction of stature: hands closer than this to a thigh axis are inside it."""

TOUCH_STANDOFF = {"hip": 0.108, "thigh": 0.060, "belly": 0.090, "chest": 0.092, "head": 0.075}
"""Fraction of stature: distance of the palm centre from the body axis it rests on, per contact (just outside
the keep-out volumes of :func:`arms_clear_of_body`, so that a resting hand touches the average body's skin)."""
TOUCH_WEIGHTS = {"hip": 0.28, "thigh": 0.28, "belly": 0.16, "chest": 0.18, "head": 0.10}
"""Probability of each contact of a touching hand."""
TOUCH_TOLERANCE = 0.02
"""Fraction of stature: the arm is accepted when the palm centre reaches this close to its contact point."""
TOUCH_CANDIDATES = 384
"""Random arm configurations tried per contact (then refined around the best, :data:`TOUCH_REFINE_DEG`)."""
TOUCH_REFINE_DEG = (15.0, 8.0, 4.0, 2.0)
TOUCH_TARGET_TRIES = 3
"""Contact points drawn for a hand (same contact) before it is given up and the arm relaxed."""
TOUCH_CLEAR_TRIES = 12
"""Nearest arms of a contact tested against :func:`arms_clear_of_body` before the contact is given up."""
"""Standard deviations, degrees, of the successive refinements of a contact's arm angles."""


@dataclass
class Pose:
    """A body pose.

    Attributes
    ----------
    rotations : dict of str to (3, 3) float64
        Internal joint name (:data:`synth.skeleton.NAMES`) -> local rotation
        relative to the rest pose, in body-frame axes; missing joints keep
        their rest orientation.
    heading_rad : float, radians
        Yaw of the whole body about world z (0 = body faces +x).
    position_xy : (float, float), metres
        Floor position of the pelvis projection.
    kind : str
        Which sampler family made it (for metadata).
    grounded : bool
        Drop the body so its lowest point is at z = 0.
    """

    rotations: dict[str, np.ndarray] = field(default_factory=dict)
    heading_rad: float = 0.0
    position_xy: tuple[float, float] = (0.0, 0.0)
    kind: str = "stand"
    grounded: bool = True

    def local_rotations(self) -> np.ndarray:
        """(J, 3, 3) float64: rotations of every internal joint, identity where unset."""
        R = np.broadcast_to(np.eye(3), (sk.N_INTERNAL, 3, 3)).copy()
        for name, m in self.rotations.items():
            if name not in sk.INDEX:
                raise KeyError(f"pose: unknown joint {name!r}; expected one of {', '.join(sk.ROTATABLE)}")
            R[sk.INDEX[name]] = m
        return R


# ---------------------------------------------------------------- rotations
def rot_x(a: float) -> np.ndarray:
    """(3, 3) float64 rotation by ``a`` radians about x."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    """(3, 3) float64 rotation by ``a`` radians about y."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    """(3, 3) float64 rotation by ``a`` radians about z."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def axis_angle(axis, angle: float) -> np.ndarray:
    """(3, 3) float64 rotation by ``angle`` radians about the (3,) ``axis``."""
    k = np.asarray(axis, dtype=np.float64)
    k = k / np.linalg.norm(k)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


def rotation_between(u, v) -> np.ndarray:
    """(3, 3) float64: the smallest rotation taking direction ``u`` to ``v`` (both (3,))."""
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    u = u / np.linalg.norm(u)
    v = v / np.linalg.norm(v)
    axis = np.cross(u, v)
    s = np.linalg.norm(axis)
    c = float(np.clip(np.dot(u, v), -1.0, 1.0))
    if s < 1e-9:
        if c > 0:
            return np.eye(3)
        # antiparallel: half turn about any axis perpendicular to u
        perp = np.cross(u, [1.0, 0.0, 0.0])
        if np.linalg.norm(perp) < 1e-6:
            perp = np.cross(u, [0.0, 1.0, 0.0])
        return axis_angle(perp, np.pi)
    return axis_angle(axis, np.arctan2(s, c))


def quaternion_from_matrix(R: np.ndarray) -> np.ndarray:
    """(4,) float64 unit quaternion (w, x, y, z) of a (3, 3) rotation."""
    R = np.asarray(R, dtype=np.float64)
    t = np.trace(R)
    if t > 0:
        s = np.sqrt(t + 1.0) * 2
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k]) * 2
        q = [0.0, 0.0, 0.0, 0.0]
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q = np.array(q)
    return q / np.linalg.norm(q)


def matrix_from_quaternion(q: np.ndarray) -> np.ndarray:
    """(3, 3) float64 rotation of a (4,) quaternion (w, x, y, z)."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def slerp(a: np.ndarray, b: np.ndarray, t: float) -> np.ndarray:
    """(3, 3) float64: spherical interpolation between rotations ``a`` (t=0) and ``b`` (t=1)."""
    qa, qb = quaternion_from_matrix(a), quaternion_from_matrix(b)
    d = float(np.dot(qa, qb))
    if d < 0:  # shortest arc
        qb, d = -qb, -d
    if d > 0.9995:
        q = qa + t * (qb - qa)
    else:
        theta = np.arccos(d)
        q = (np.sin((1 - t) * theta) * qa + np.sin(t * theta) * qb) / np.sin(theta)
    return matrix_from_quaternion(q)


def interpolate_pose(a: Pose, b: Pose, t: float) -> Pose:
    """Pose between ``a`` (t = 0) and ``b`` (t = 1): slerp per joint, shortest-way heading.

    Parameters
    ----------
    a, b : Pose
    t : float in [0, 1]

    Returns
    -------
    Pose
    """
    t = float(np.clip(t, 0.0, 1.0))
    eye = np.eye(3)
    rotations = {
        n: slerp(a.rotations.get(n, eye), b.rotations.get(n, eye), t)
        for n in sorted(set(a.rotations) | set(b.rotations))
    }
    dh = (b.heading_rad - a.heading_rad + np.pi) % (2 * np.pi) - np.pi
    pos = tuple((1 - t) * np.asarray(a.position_xy, float) + t * np.asarray(b.position_xy, float))
    return Pose(
        rotations=rotations,
        heading_rad=float(a.heading_rad + t * dh),
        position_xy=(float(pos[0]), float(pos[1])),
        kind=a.kind if t < 0.5 else b.kind,
        grounded=a.grounded if t < 0.5 else b.grounded,
    )


# ------------------------------------------------------- anatomical setters
_D = np.radians


def _clip(name: str, value_deg: float) -> float:
    lo, hi = JOINT_LIMITS_DEG[name]
    return float(np.clip(value_deg, lo, hi))


def set_trunk(rot: dict, flexion=0.0, lateral=0.0, twist=0.0, shares=(0.3, 0.35, 0.35)) -> None:
    """Distribute a trunk flexion / left lateral bend / left twist (degrees) over the spine."""
    f = _D(_clip("trunk_flexion", flexion))
    lat = _D(_clip("trunk_lateral", lateral))
    tw = _D(_clip("trunk_twist", twist))
    for name, s in zip(("spine_lower", "spine_upper", "chest"), shares, strict=True):
        rot[name] = rot_z(tw * s) @ rot_y(f * s) @ rot_x(-lat * s)


def set_head(rot: dict, flexion=0.0, lateral=0.0, twist=0.0) -> None:
    """Neck/head flexion (look down), lateral tilt to the left, turn to the left (degrees)."""
    f = _D(_clip("neck_flexion", flexion))
    lat = _D(_clip("neck_lateral", lateral))
    tw = _D(_clip("neck_twist", twist))
    for name, s in (("neck_base", 0.45), ("head", 0.55)):
        rot[name] = rot_z(tw * s) @ rot_y(f * s) @ rot_x(-lat * s)


def set_arm(
    rot: dict,
    side: int,
    elevation=10.0,
    azimuth=80.0,
    twist=0.0,
    elbow=10.0,
    wrist=0.0,
    pronation=0.0,
    clavicle_elevation=None,
    protraction=0.0,
) -> None:
    """Aim one arm (``side`` +1 left, -1 right); angles in degrees (see module doc)."""
    s = 1 if side > 0 else -1
    tag = "l" if s > 0 else "r"
    el = _D(_clip("arm_elevation", elevation))
    az = _D(_clip("arm_azimuth", azimuth))
    if clavicle_elevation is None:  # the shoulder girdle joins in above horizontal
        clavicle_elevation = 0.25 * max(0.0, elevation - 80.0)
    ce = _D(_clip("clavicle_elevation", clavicle_elevation))
    pr = _D(_clip("clavicle_protraction", protraction))
    clav = rot_z(-s * pr) @ rot_x(s * ce)
    rest = sk.rest_arm_direction(s)
    target = np.array([np.sin(el) * np.cos(az), s * np.sin(el) * np.sin(az), -np.cos(el)])
    aim = axis_angle(target, s * _D(_clip("arm_twist", twist))) @ rotation_between(rest, target)
    rot[f"clavicle_{tag}"] = clav
    rot[f"shoulder_{tag}"] = clav.T @ aim
    k = np.cross(rest, [1.0, 0.0, 0.0])
    rot[f"elbow_{tag}"] = axis_angle(k, _D(_clip("elbow_flexion", elbow)))
    rot[f"wrist_{tag}"] = axis_angle(k, _D(_clip("wrist_flexion", wrist))) @ axis_angle(
        rest, s * _D(_clip("forearm_pronation", pronation))
    )


def set_leg(rot: dict, side: int, flexion=0.0, abduction=0.0, twist=0.0, knee=0.0, ankle=0.0) -> None:
    """One leg (``side`` +1 left, -1 right): hip flexion/abduction/twist, knee flexion,
    ankle dorsiflexion, degrees."""
    s = 1 if side > 0 else -1
    tag = "l" if s > 0 else "r"
    rot[f"hip_{tag}"] = (
        rot_y(-_D(_clip("hip_flexion", flexion)))
        @ rot_x(s * _D(_clip("hip_abduction", abduction)))
        @ rot_z(s * _D(_clip("hip_twist", twist)))
    )
    rot[f"knee_{tag}"] = rot_y(_D(_clip("knee_flexion", knee)))
    rot[f"ankle_{tag}"] = rot_y(-_D(_clip("ankle_dorsiflexion", ankle)))


def set_pelvis(rot: dict, pitch=0.0, roll=0.0, yaw=0.0) -> None:
    """Root tilt: pitch forward, roll toward the left, yaw to the left (degrees)."""
    rot["pelvis"] = (
        rot_z(_D(yaw)) @ rot_y(_D(_clip("pelvis_pitch", pitch))) @ rot_x(-_D(_clip("pelvis_roll", roll)))
    )


def flat_foot_ankle(pelvis_pitch: float, hip_flexion: float, knee: float) -> float:
    """Ankle dorsiflexion (degrees) that puts the sole level for the given sagittal angles."""
    return _clip("ankle_dorsiflexion", pelvis_pitch - hip_flexion + knee)


# ------------------------------------------------------------ the families
def _u(rng, lo, hi):
    return float(rng.uniform(lo, hi))


def _relaxed_arm(rot, rng, side):
    set_arm(
        rot, side,
        elevation=_u(rng, 8, 28), azimuth=_u(rng, 40, 110), twist=_u(rng, -20, 20),
        elbow=_u(rng, 5, 45), wrist=_u(rng, -15, 15), pronation=_u(rng, -20, 30),
    )


def _stand(rng) -> dict:
    rot: dict = {}
    shift = _u(rng, -1, 1)  # weight shift toward the left (+) or right (-)
    roll = 5.0 * shift
    set_pelvis(rot, pitch=_u(rng, -3, 5), roll=roll, yaw=_u(rng, -8, 8))
    relaxed = 1 if shift < 0 else -1  # the unloaded leg bends a little
    for side in (1, -1):
        knee = _u(rng, 8, 25) if side == relaxed and abs(shift) > 0.3 else _u(rng, 0, 6)
        flex = _u(rng, -3, 8) + 0.4 * knee
        set_leg(rot, side, flexion=flex, abduction=_u(rng, -4, 4) + side * roll * 0.8, twist=_u(rng, -8, 12),
                knee=knee, ankle=flat_foot_ankle(0.0, flex, knee))
    set_trunk(rot, flexion=_u(rng, -5, 10), lateral=-roll * 0.6 + _u(rng, -3, 3), twist=_u(rng, -10, 10))
    set_head(rot, flexion=_u(rng, -10, 20), lateral=_u(rng, -8, 8), twist=_u(rng, -30, 30))
    for side in (1, -1):
        if rng.random() < 0.15:  # hand on hip / arms folded-ish
            set_arm(rot, side, elevation=_u(rng, 25, 45), azimuth=_u(rng, 60, 110), elbow=_u(rng, 70, 110),
                    twist=_u(rng, -40, 0))
        else:
            _relaxed_arm(rot, rng, side)
    return rot


def _walk_rotations(phase: float, stride: float = 1.0, arm_swing: float = 1.0) -> dict:
    rot: dict = {}
    w = 2 * np.pi * phase
    set_pelvis(rot, pitch=3.0, roll=3.0 * np.sin(2 * w) * stride, yaw=6.0 * np.sin(w) * stride)
    for side, off in ((1, 0.0), (-1, np.pi)):
        a = w + off
        hip = 25.0 * stride * np.sin(a) + 3.0
        # the knee flexes in the swing phase (hip moving forward) and a little at loading
        knee = 5.0 + 55.0 * stride * max(0.0, np.cos(a)) ** 2 + 10.0 * max(0.0, np.sin(a - 0.6)) ** 4
        ankle = 10.0 * np.cos(a) * stride - 2.0
        set_leg(rot, side, flexion=hip, abduction=-2.0, knee=knee, ankle=ankle)
        # arms swing against the leg of the same side: forward when that leg is back
        swing = -25.0 * arm_swing * np.sin(a)
        el = float(np.hypot(swing, 12.0))
        az = float(np.degrees(np.arctan2(12.0, swing)))
        set_arm(rot, side, elevation=el, azimuth=az, elbow=18.0 + 20.0 * max(0.0, swing) / 25.0,
                pronation=20.0)
    set_trunk(rot, flexion=4.0, twist=-8.0 * np.sin(w) * stride)
    set_head(rot, flexion=8.0, twist=3.0 * np.sin(w))
    return rot


def walk_cycle(phase: float, stride: float = 1.0, heading_rad: float = 0.0,
               position_xy: tuple[float, float] = (0.0, 0.0)) -> Pose:
    """A deterministic walking pose at a gait-cycle phase.

    Parameters
    ----------
    phase : float
        Gait phase in cycles (0..1, wraps); at 0.25 the left heel strikes.
    stride : float
        Amplitude factor of the hip/knee motion (1 = normal walk, 0.5 = stroll).
    heading_rad : float, radians
    position_xy : (float, float), metres

    Returns
    -------
    Pose
    """
    return Pose(rotations=_walk_rotations(float(phase) % 1.0, stride), heading_rad=float(heading_rad),
                position_xy=(float(position_xy[0]), float(position_xy[1])), kind="walk")


def _walk(rng) -> dict:
    rot = _walk_rotations(_u(rng, 0, 1), stride=_u(rng, 0.5, 1.25), arm_swing=_u(rng, 0.3, 1.3))
    set_head(rot, flexion=_u(rng, -5, 20), twist=_u(rng, -25, 25))
    return rot


def _reach(rng) -> dict:
    rot = _stand(rng)
    height = rng.choice(["low", "mid", "high"], p=[0.25, 0.45, 0.30])
    sides = [1, -1] if rng.random() < 0.35 else [int(rng.choice([1, -1]))]
    el_range = {"low": (35, 70), "mid": (70, 110), "high": (110, 170)}[height]
    if height == "low":  # reaching down: bend the trunk and the knees
        f = _u(rng, 20, 70)
        set_trunk(rot, flexion=f, lateral=_u(rng, -10, 10), twist=_u(rng, -20, 20))
        set_head(rot, flexion=_u(rng, 10, 40), twist=_u(rng, -20, 20))
    az0 = _u(rng, -30, 100)
    for side in sides:
        az = az0 if len(sides) == 2 else _u(rng, -40, 120)
        set_arm(rot, side, elevation=_u(rng, *el_range), azimuth=az, twist=_u(rng, -30, 30),
                elbow=_u(rng, 0, 45), wrist=_u(rng, -30, 30), pronation=_u(rng, -40, 50),
                protraction=_u(rng, 0, 15))
    return rot


def _arms_raised(rng) -> dict:
    rot = _stand(rng)
    hands_on_head = rng.random() < 0.25
    for side in (1, -1):
        if hands_on_head:
            set_arm(rot, side, elevation=_u(rng, 115, 140), azimuth=_u(rng, 70, 110), elbow=_u(rng, 110, 140),
                    twist=_u(rng, -20, 10))
        else:
            set_arm(rot, side, elevation=_u(rng, 135, 178), azimuth=_u(rng, 20, 110), elbow=_u(rng, 0, 50),
                    twist=_u(rng, -30, 30), wrist=_u(rng, -20, 20))
    return rot


def _crouch(rng) -> dict:
    rot: dict = {}
    variant = rng.choice(["crouch", "squat", "kneel"], p=[0.45, 0.3, 0.25])
    if variant in ("crouch", "squat"):
        deep = variant == "squat"
        pitch = _u(rng, 15, 40) if not deep else _u(rng, 25, 50)
        knee = _u(rng, 60, 110) if not deep else _u(rng, 120, 148)
        shin_pitch = _u(rng, 15, 35)  # knees ahead of the ankles
        hip = pitch + knee - shin_pitch
        abd = _u(rng, 0, 12) if not deep else _u(rng, 10, 30)
        set_pelvis(rot, pitch=pitch, roll=_u(rng, -4, 4), yaw=_u(rng, -10, 10))
        for side in (1, -1):
            k = knee + _u(rng, -8, 8)
            set_leg(rot, side, flexion=hip, abduction=abd, twist=_u(rng, -5, 15), knee=k,
                    ankle=flat_foot_ankle(pitch, hip, k))
        set_trunk(rot, flexion=_u(rng, -10, 25), twist=_u(rng, -15, 15), lateral=_u(rng, -8, 8))
        set_head(rot, flexion=_u(rng, -30, 10), twist=_u(rng, -30, 30))
    else:  # one knee forward, the other knee on the floor
        front = int(rng.choice([1, -1]))
        pitch = _u(rng, -5, 15)
        set_pelvis(rot, pitch=pitch, yaw=_u(rng, -10, 10))
        back_hip = _u(rng, -15, 5)
        back_knee = _u(rng, 80, 110)
        set_leg(rot, -front, flexion=back_hip, abduction=_u(rng, 0, 8), knee=back_knee,
                ankle=_u(rng, -40, -10))
        front_knee = _u(rng, 80, 105)
        front_hip = _solve_kneel_front_hip(pitch, back_hip, back_knee, front_knee)
        set_leg(rot, front, flexion=front_hip, abduction=_u(rng, 0, 10), knee=front_knee,
                ankle=flat_foot_ankle(pitch, front_hip, front_knee))
        set_trunk(rot, flexion=_u(rng, -5, 25), twist=_u(rng, -15, 15))
        set_head(rot, flexion=_u(rng, -20, 15), twist=_u(rng, -30, 30))
    for side in (1, -1):
        if rng.random() < 0.5:
            set_arm(rot, side, elevation=_u(rng, 20, 80), azimuth=_u(rng, 0, 70), elbow=_u(rng, 20, 100),
                    twist=_u(rng, -30, 20))
        else:
            _relaxed_arm(rot, rng, side)
    return rot


def _solve_kneel_front_hip(pitch, back_hip, back_knee, front_knee) -> float:
    """Front-hip flexion (degrees) that brings the front sole level with the back knee."""
    skel = _canonical()
    off = skel.offsets

    def gap(front_hip: float) -> float:
        rot: dict = {}
        set_pelvis(rot, pitch=pitch)
        set_leg(rot, 1, flexion=front_hip, knee=front_knee)
        set_leg(rot, -1, flexion=back_hip, knee=back_knee)
        P = sk.forward_kinematics(off, Pose(rot).local_rotations())[:, :3, 3]
        sole = P[sk.INDEX["ankle_l"], 2] - sk.ANKLE_HEIGHT * skel.stature
        knee_floor = P[sk.INDEX["knee_r"], 2] - 0.03 * skel.stature
        return sole - knee_floor

    lo, hi = 20.0, 125.0  # gap falls as the hip flexes more (the foot rises)
    for _ in range(22):
        mid = 0.5 * (lo + hi)
        if gap(mid) > 0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _turn(rng) -> dict:
    rot = _stand(rng)
    tw = _u(rng, 20, 50) * rng.choice([1, -1])
    set_trunk(rot, twist=tw, flexion=_u(rng, -5, 15), lateral=_u(rng, -8, 8))
    set_head(rot, twist=np.sign(tw) * _u(rng, 10, 70), flexion=_u(rng, -10, 20), lateral=_u(rng, -10, 10))
    if rng.random() < 0.4:
        set_arm(rot, int(rng.choice([1, -1])), elevation=_u(rng, 30, 100), azimuth=_u(rng, -20, 100),
                elbow=_u(rng, 10, 90))
    return rot


def _lean(rng) -> dict:
    rot = _stand(rng)
    direction = rng.choice(["forward", "side", "back"], p=[0.55, 0.35, 0.10])
    if direction == "forward":
        p = _u(rng, 5, 55)
        set_pelvis(rot, pitch=p, yaw=_u(rng, -8, 8))
        knee = _u(rng, 0, 25)
        for side in (1, -1):
            set_leg(rot, side, flexion=p + 0.5 * knee, abduction=_u(rng, 0, 8), knee=knee,
                    ankle=flat_foot_ankle(p, p + 0.5 * knee, knee))
        set_trunk(rot, flexion=_u(rng, 5, 40), twist=_u(rng, -15, 15), lateral=_u(rng, -10, 10))
        set_head(rot, flexion=_u(rng, -40, 10), twist=_u(rng, -25, 25))
    elif direction == "side":
        set_trunk(rot, lateral=_u(rng, 15, 35) * rng.choice([1, -1]), flexion=_u(rng, -5, 15),
                  twist=_u(rng, -10, 10))
    else:
        set_trunk(rot, flexion=_u(rng, -25, -10), twist=_u(rng, -10, 10))
        set_head(rot, flexion=_u(rng, -40, -5))
    return rot


def _touch_target(P: np.ndarray, G: np.ndarray, side: int, contact: str, H: float, rng) -> np.ndarray:
    """A point where a hand of ``side`` rests on the posed body (body frame, metres)."""
    tag = "l" if side > 0 else "r"
    off = TOUCH_STANDOFF[contact] * H

    def axes(joint):
        R = G[sk.INDEX[joint], :3, :3]
        return P[sk.INDEX[joint]], R[:, 0], R[:, 1], R[:, 2]  # position, forward, left, up

    if contact == "hip":  # on the side of the pelvis, a little forward or back
        o, fwd, left, up = axes("pelvis")
        a = np.radians(_u(rng, -25, 35))
        return o + off * (np.cos(a) * side * left + np.sin(a) * fwd) + _u(rng, 0.0, 0.05) * H * up
    if contact == "thigh":  # the front or outer side of the same thigh, along its upper two thirds
        a, b = P[sk.INDEX[f"hip_{tag}"]], P[sk.INDEX[f"knee_{tag}"]]
        _, fwd, left, _ = axes(f"hip_{tag}")
        ang = np.radians(_u(rng, 0, 80))
        return a + _u(rng, 0.25, 0.8) * (b - a) + off * (np.cos(ang) * fwd + np.sin(ang) * side * left)
    if contact == "belly":
        o, fwd, left, up = axes("spine_lower")
        return o + off * fwd + _u(rng, -0.04, 0.05) * H * side * left + _u(rng, -0.02, 0.06) * H * up
    if contact == "chest":  # across the body: the other side of the chest, the arms folded
        o, fwd, left, up = axes("chest")
        return o + off * fwd - _u(rng, 0.02, 0.09) * H * side * left + _u(rng, -0.06, 0.04) * H * up
    o, fwd, left, up = axes("head")  # the side of the head or the chin
    a = np.radians(_u(rng, -40, 70))
    return o + off * (np.cos(a) * side * left + np.sin(a) * fwd) + _u(rng, -0.04, 0.02) * H * up


ARM_ANGLES = ("arm_elevation", "arm_azimuth", "arm_twist", "elbow_flexion", "wrist_flexion", "forearm_pronation")
"""The arm angles of :func:`set_arm`, in the column order of :func:`arm_rotations`' draws."""


def _arm_limits() -> tuple[np.ndarray, np.ndarray]:
    """(6,), (6,) float64 degrees: the lower and upper limits of :data:`ARM_ANGLES`."""
    return (np.array([JOINT_LIMITS_DEG[k][0] for k in ARM_ANGLES]),
            np.array([JOINT_LIMITS_DEG[k][1] for k in ARM_ANGLES]))


def _arm_draws(rng, n: int, centre: np.ndarray | None = None, spread: float = 0.0) -> np.ndarray:
    """(n, 6) arm angles (:data:`ARM_ANGLES`), degrees, within the limits."""
    lo, hi = _arm_limits()
    hi[0] = 150.0  # a resting hand: the upper arm below 150 degrees
    lo[4], hi[4] = -30.0, 30.0
    if centre is None:
        return rng.uniform(lo, hi, size=(n, 6))
    return np.clip(centre + rng.normal(0.0, spread, size=(n, 6)), lo, hi)


def _rodrigues(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotations by ``angle`` (n,) radians about the unit ``axis`` ((3,) or (n, 3))."""
    k = np.broadcast_to(axis, (len(angle), 3))
    K = np.zeros((len(angle), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    return np.eye(3) + np.sin(angle)[:, None, None] * K + (1.0 - np.cos(angle))[:, None, None] * (K @ K)


def arm_rotations(side: int, draws: np.ndarray) -> dict[str, np.ndarray]:
    """:func:`set_arm` for many arms at once (no clavicle protraction).

    Parameters
    ----------
    side : int
        +1 left, -1 right.
    draws : (n, 6) float64, degrees
        Elevation, azimuth, twist, elbow, wrist, pronation of each arm (clipped to the limits as
        :func:`set_arm` clips them).

    Returns
    -------
    dict of str to (n, 3, 3) float64
        The clavicle's, shoulder's, elbow's and wrist's local rotations.
    """
    if draws.ndim != 2 or draws.shape[1] != 6:
        raise ValueError(f"draws: expected shape (n, 6), got {draws.shape}")
    s = 1 if side > 0 else -1
    tag = "l" if s > 0 else "r"
    el, az, tw, elbow, wrist, pron = np.radians(np.clip(draws, *_arm_limits())).T
    ce = np.radians(np.clip(0.25 * np.maximum(0.0, np.degrees(el) - 80.0), *JOINT_LIMITS_DEG["clavicle_elevation"]))
    clav = _rodrigues(np.array([1.0, 0.0, 0.0]), s * ce)
    rest = sk.rest_arm_direction(s)
    rest = rest / np.linalg.norm(rest)
    target = np.stack([np.sin(el) * np.cos(az), s * np.sin(el) * np.sin(az), -np.cos(el)], axis=1)
    # the smallest rotation from the rest direction onto each target (never antiparallel: the rest arm hangs
    # out to the side and every target of the limits keeps within 180 degrees of it)
    axis = np.cross(rest, target)
    sin = np.linalg.norm(axis, axis=1)
    angle = np.arctan2(sin, target @ rest)
    swing = _rodrigues(axis / np.maximum(sin, 1e-12)[:, None], angle)
    aim = _rodrigues(target, s * tw) @ swing
    k = np.cross(rest, [1.0, 0.0, 0.0])
    k = k / np.linalg.norm(k)
    return {f"clavicle_{tag}": clav, f"shoulder_{tag}": np.swapaxes(clav, 1, 2) @ aim,
            f"elbow_{tag}": _rodrigues(k, elbow), f"wrist_{tag}": _rodrigues(k, wrist) @ _rodrigues(rest, s * pron)}


def _reach_point(rot: dict, side: int, target: np.ndarray, rng) -> float:
    """Set the arm of ``side`` in ``rot`` so that its palm centre lands on ``target``, clear of the trunk and
    thighs (random search over the arm's angles, refined around the best); the distance left, metres (inf when
    no arm near enough is clear)."""
    tag = "l" if side > 0 else "r"
    skel = _canonical()
    wrist, end = sk.INDEX[f"wrist_{tag}"], sk.INDEX[f"hand_end_{tag}"]
    base = Pose(rotations=rot).local_rotations()

    def palms(draws):
        R = np.broadcast_to(base, (len(draws),) + base.shape).copy()
        for name, m in arm_rotations(side, draws).items():
            R[:, sk.INDEX[name]] = m
        P = sk.forward_kinematics(skel.offsets, R)[..., :3, 3]
        return 0.5 * (P[:, wrist] + P[:, end])

    tried = _arm_draws(rng, TOUCH_CANDIDATES)
    miss = np.linalg.norm(palms(tried) - target, axis=1)
    for spread in TOUCH_REFINE_DEG:
        draws = _arm_draws(rng, TOUCH_CANDIDATES // 3, tried[int(np.argmin(miss))], spread)
        tried = np.vstack([tried, draws])
        miss = np.concatenate([miss, np.linalg.norm(palms(draws) - target, axis=1)])
    # the nearest arms first; the first clear of the body wins (a forearm across the belly can cut the trunk)
    for k in np.argsort(miss)[:TOUCH_CLEAR_TRIES]:
        if miss[k] > TOUCH_TOLERANCE * skel.stature:
            break
        trial = dict(rot)
        d = tried[k]
        set_arm(trial, side, elevation=d[0], azimuth=d[1], twist=d[2], elbow=d[3], wrist=d[4], pronation=d[5])
        if arms_clear_of_body(Pose(rotations=trial), sides=(tag,)):
            rot.update(trial)
            return float(miss[k])
    return float("inf")


def _touch(rng) -> dict:
    """Hands resting on the body (on the hips, the thighs, the belly, across the chest, behind the back, at the
    head) while standing, leaning or crouching: the contacts the other kinds keep away from
    (:func:`arms_clear_of_body` rejects arms that come near the trunk or a thigh)."""
    rot = _SAMPLERS[str(rng.choice(["stand", "lean", "crouch"], p=[0.6, 0.2, 0.2]))](rng)
    skel = _canonical()
    G = sk.forward_kinematics(skel.offsets, Pose(rotations=rot).local_rotations())
    P = G[:, :3, 3]
    contacts = list(TOUCH_WEIGHTS)
    p = np.array([TOUCH_WEIGHTS[c] for c in contacts])
    both_same = rng.random() < 0.5  # both hands on the hips, the arms folded, ...
    first = str(rng.choice(contacts, p=p / p.sum()))
    lead = int(rng.choice([1, -1]))
    for side in (lead, -lead):
        if side != lead and rng.random() < 0.25:
            continue  # one hand only: the other keeps its kind's arm
        contact = first if (side == lead or both_same) else str(rng.choice(contacts, p=p / p.sum()))
        for _ in range(TOUCH_TARGET_TRIES):
            if np.isfinite(_reach_point(rot, side, _touch_target(P, G, side, contact, skel.stature, rng), rng)):
                break
        else:
            _relaxed_arm(rot, rng, side)
    return rot


_LOWER = ("pelvis", "hip_l", "knee_l", "ankle_l", "toe_l", "hip_r", "knee_r", "ankle_r", "toe_r")


def _mix(rng) -> dict:
    lower = _SAMPLERS[str(rng.choice(["stand", "walk", "crouch", "lean"]))](rng)
    upper = _SAMPLERS[str(rng.choice(["reach", "arms_raised", "turn", "stand"]))](rng)
    rot = {k: v for k, v in upper.items() if k not in _LOWER}
    rot.update({k: v for k, v in lower.items() if k in _LOWER})
    return rot


_SAMPLERS = {
    "stand": _stand,
    "walk": _walk,
    "reach": _reach,
    "arms_raised": _arms_raised,
    "crouch": _crouch,
    "turn": _turn,
    "lean": _lean,
    "mix": _mix,
    "touch": _touch,
}


@lru_cache(maxsize=1)
def _canonical() -> sk.Skeleton:
    return sk.rest_skeleton(BodyShape())


def arms_clear_of_body(pose: Pose, skeleton: sk.Skeleton | None = None, sides: tuple[str, ...] = ("l", "r")) -> bool:
    """Cheap self-intersection test: elbows and hands outside the trunk and thighs.

    Parameters
    ----------
    pose : Pose
    skeleton : Skeleton, optional
        Rest skeleton to test with (default: the average body).
    sides : tuple of str
        The arms to test: ``"l"``, ``"r"`` or both.

    Returns
    -------
    bool
        False when an elbow, mid-forearm, wrist or hand tip lies inside the
        keep-out ellipse around the trunk axis or within a thigh.
    """
    skel = skeleton or _canonical()
    H = skel.stature
    G = sk.forward_kinematics(skel.offsets, pose.local_rotations())
    P = G[:, :3, 3]
    pts = []
    for t in sides:
        e, w, h = P[sk.INDEX[f"elbow_{t}"]], P[sk.INDEX[f"wrist_{t}"]], P[sk.INDEX[f"hand_end_{t}"]]
        pts += [e, 0.5 * (e + w), w, 0.5 * (w + h), h]
    pts = np.array(pts)
    trunk = [sk.INDEX[n] for n in ("pelvis", "spine_lower", "spine_upper", "chest")]
    top = P[sk.INDEX["neck_base"]]
    for q in pts:
        j = trunk[int(np.argmin([np.linalg.norm(q - P[k]) for k in trunk]))]
        local = G[j, :3, :3].T @ (q - P[j])
        up = G[sk.INDEX["chest"], :3, :3].T @ (top - P[sk.INDEX["chest"]])
        bottom = G[j, :3, :3].T @ (P[sk.INDEX["pelvis"]] - P[j])
        inside_z = bottom[2] - 0.03 * H < local[2] < up[2] + (P[sk.INDEX["chest"]] - P[j]) @ G[j, :3, 2]
        r = (local[0] / (TORSO_CLEAR_HALF_DEPTH * H)) ** 2 + (local[1] / (TORSO_CLEAR_HALF_WIDTH * H)) ** 2
        if inside_z and r < 1.0:
            return False
        for t in ("l", "r"):
            a, b = P[sk.INDEX[f"hip_{t}"]], P[sk.INDEX[f"knee_{t}"]]
            u = np.clip(np.dot(q - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
            if np.linalg.norm(q - (a + u * (b - a))) < THIGH_CLEAR_RADIUS * H:
                return False
    return True


def sample_pose(rng: np.random.Generator, kind: str | None = None,
                kinds_weights: dict[str, float] | None = None) -> Pose:
    """A random pose within the joint limits of :data:`JOINT_LIMITS_DEG`.

    Parameters
    ----------
    rng : numpy.random.Generator
    kind : str, optional
        One of :data:`POSE_KINDS`; picked at random when None.
    kinds_weights : dict of str to float, optional
        Relative probability of each kind (default :data:`DEFAULT_KIND_WEIGHTS`).

    Returns
    -------
    Pose
        Heading uniform in [-pi, pi), position (0, 0), grounded.
    """
    if kind is None:
        weights = DEFAULT_KIND_WEIGHTS if kinds_weights is None else kinds_weights
        names = [k for k, w in weights.items() if w > 0]
        unknown = [k for k in names if k not in _SAMPLERS]
        if unknown or not names:
            raise ValueError(f"kinds_weights: unknown or empty kinds {unknown}; expected some of {POSE_KINDS}")
        p = np.array([weights[k] for k in names], dtype=np.float64)
        kind = str(rng.choice(names, p=p / p.sum()))
    if kind not in _SAMPLERS:
        raise ValueError(f"kind: {kind!r}; expected one of {', '.join(POSE_KINDS)}")
    heading = float(rng.uniform(-np.pi, np.pi))
    for _ in range(MAX_TRIES):
        pose = Pose(rotations=_SAMPLERS[kind](rng), heading_rad=heading, kind=kind)
        if arms_clear_of_body(pose):
            return pose
    # fall back: keep the sampled body, relax both arms (always clear)
    rot = pose.rotations
    for side in (1, -1):
        set_arm(rot, side, elevation=20.0, azimuth=80.0, elbow=15.0)
    return Pose(rotations=rot, heading_rad=heading, kind=kind)
