"""The internal kinematic skeleton of the procedural body.

Body frame
----------
Right-handed, metres, z up, the body faces +x and its own LEFT is +y; the
sagittal plane is y = 0 and the floor is z = 0 in the rest pose (feet flat,
soles on the floor). Every joint's rest frame is aligned with the body frame,
so a joint's local rotation "relative to rest" is simply a rotation expressed
in body-frame axes carried along by its parent.

The tree is richer than the 15 joints of ``skeletons/1`` (spine, clavicles,
toes) and has a few *sites* (leaf points without a bone of their own: the top
of the skull, the chin, the finger tips, the toe tips) that the spec joint
definitions and the mesh need.

Rest pose: an A-pose, arms hanging :data:`REST_ARM_ABDUCTION_DEG` away from
the trunk (easy to skin: arms apart from the torso), legs straight and
:data:`REST_LEG_ABDUCTION_DEG` apart, feet pointing forward.

Proportions are fractions of stature in the style of Drillis & Contini's
segment table (shoulder height 0.818 H, chin 0.870 H, navel ~0.60 H, knee
0.285 H, ankle 0.039 H, upper arm 0.186 H, forearm 0.146 H, hand 0.108 H,
foot 0.152 H, shoulder breadth 0.259 H, hip breadth 0.191 H), shifted by the
shape's limb-length, width and sex parameters.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from depthskel.errors import check_shape
from depthskel.joints import JOINT_NAMES, N_JOINTS
from synth.shape import BodyShape

JOINT_TREE: tuple[tuple[str, str | None], ...] = (
    ("pelvis", None),
    ("spine_lower", "pelvis"),
    ("spine_upper", "spine_lower"),
    ("chest", "spine_upper"),
    ("neck_base", "chest"),
    ("head", "neck_base"),
    ("head_top", "head"),
    ("chin", "head"),
    ("clavicle_l", "chest"),
    ("shoulder_l", "clavicle_l"),
    ("elbow_l", "shoulder_l"),
    ("wrist_l", "elbow_l"),
    ("hand_end_l", "wrist_l"),
    ("clavicle_r", "chest"),
    ("shoulder_r", "clavicle_r"),
    ("elbow_r", "shoulder_r"),
    ("wrist_r", "elbow_r"),
    ("hand_end_r", "wrist_r"),
    ("hip_l", "pelvis"),
    ("knee_l", "hip_l"),
    ("ankle_l", "knee_l"),
    ("toe_l", "ankle_l"),
    ("toe_end_l", "toe_l"),
    ("hip_r", "pelvis"),
    ("knee_r", "hip_r"),
    ("ankle_r", "knee_r"),
    ("toe_r", "ankle_r"),
    ("toe_end_r", "toe_r"),
)
"""(joint, parent) of the internal tree, parents listed before children."""

NAMES: tuple[str, ...] = tuple(n for n, _ in JOINT_TREE)
"""Internal joint names, index order of every (J, ...) array."""

INDEX: dict[str, int] = {n: i for i, n in enumerate(NAMES)}
"""Index of each internal joint name."""

PARENTS: np.ndarray = np.array([-1 if p is None else INDEX[p] for _, p in JOINT_TREE], dtype=np.int64)
"""(J,) int64: parent index of each internal joint, -1 for the root."""

N_INTERNAL = len(NAMES)

SITES: frozenset[str] = frozenset({"head_top", "chin", "hand_end_l", "hand_end_r", "toe_end_l", "toe_end_r"})
"""Leaf points that carry no bone (their rotation is never used)."""

ROTATABLE: tuple[str, ...] = tuple(n for n in NAMES if n not in SITES)
"""Joints whose local rotation a :class:`~synth.pose.Pose` may set."""

REST_ARM_ABDUCTION_DEG = 35.0
"""degrees: angle of the rest-pose upper arm from straight down (A-pose)."""

REST_LEG_ABDUCTION_DEG = 4.0
"""degrees: each rest-pose leg points this far out from straight down, so the
thighs (and trouser legs) of heavier bodies separate above the knees."""

# ---- anthropometric fractions of stature H (Drillis & Contini style) ----
ANKLE_HEIGHT = 0.039
"""Ankle joint centre height above the sole."""
SHIN_LENGTH = 0.246
"""Knee centre to ankle centre."""
THIGH_LENGTH = 0.235
"""Hip joint (femoral head) to knee centre; hip centre sits ~0.52 H."""
HEAD_HEIGHT = 0.130
"""Top of the skull to the chin (0.870 H chin height)."""
NECK_SHARE = 0.052 / 0.350
"""Share of the chin-to-hip span taken by the neck (0.818 H..0.870 H of 0.52 H..0.87 H)."""
UPPER_ARM_LENGTH = 0.175
"""Glenohumeral centre to elbow centre."""
FOREARM_LENGTH = 0.146
HAND_LENGTH = 0.108
FOOT_TOE_JOINT = 0.085
"""Ankle to the metatarsal heads, forward."""
FOOT_TOE_END = 0.037
"""Metatarsal heads to the tip of the toes."""
HEEL_BACK = 0.032
"""Ankle centre to the back of the heel."""
SHOULDER_HALF_SPAN = 0.105
"""Sagittal plane to the glenohumeral centre (shoulder breadth 0.259 H is
between the acromia; the joint centres sit ~2 cm medial of them)."""
HIP_HALF_SPAN = 0.048
"""Sagittal plane to the femoral head centre."""
SEX_SHOULDER_GAIN = 0.08
"""Relative shoulder span change from sex = 0 (female) to 1 (male)."""
SEX_HIP_GAIN = -0.10
"""Relative hip span change from sex = 0 to 1 (female pelvis is wider)."""

TORSO_LEVELS: dict[str, float] = {
    "pelvis": 0.06,
    "navel": 0.27,
    "spine_lower": 0.27,
    "spine_upper": 0.50,
    "chest": 0.73,
    "shoulder": 0.93,
    "clavicle": 0.95,
    "neck_base": 1.0,
}
"""Heights of torso landmarks as fractions of the hip-centre-to-shoulder-top span."""


@dataclass(frozen=True)
class Skeleton:
    """Rest pose of the internal skeleton of one body.

    Attributes
    ----------
    rest_positions : (J, 3) float64, metres, body frame
        Joint centres in the rest pose, rows in :data:`NAMES` order.
    stature : float, metres
    chin_z, shoulder_top_z, navel_z : float, metres
        Rest heights of the chin line, the top of the shoulders (= neck base)
        and the navel: the part borders of the label table.
    """

    rest_positions: np.ndarray
    stature: float
    chin_z: float
    shoulder_top_z: float
    navel_z: float

    def position(self, name: str) -> np.ndarray:
        """(3,) float64, metres: rest position of one internal joint."""
        return self.rest_positions[INDEX[name]]

    @property
    def offsets(self) -> np.ndarray:
        """(J, 3) float64, metres: each joint's rest position relative to its parent."""
        off = self.rest_positions.copy()
        off[1:] -= self.rest_positions[PARENTS[1:]]
        return off


def rest_arm_direction(side: int) -> np.ndarray:
    """(3,) float64 unit vector of the rest upper arm, ``side`` +1 left, -1 right."""
    a = np.radians(REST_ARM_ABDUCTION_DEG)
    return np.array([0.0, side * np.sin(a), -np.cos(a)])


def rest_leg_direction(side: int) -> np.ndarray:
    """(3,) float64 unit vector hip -> knee -> ankle of the rest leg, ``side`` +1 left, -1 right."""
    a = np.radians(REST_LEG_ABDUCTION_DEG)
    return np.array([0.0, side * np.sin(a), -np.cos(a)])


def rest_skeleton(shape: BodyShape) -> Skeleton:
    """Rest joint centres of a body shape (A-pose, body frame, soles at z = 0).

    Parameters
    ----------
    shape : BodyShape

    Returns
    -------
    Skeleton
    """
    H = float(shape.stature_m)
    leg = float(shape.leg_length)
    arm = float(shape.arm_length)
    sex = float(shape.sex)
    ankle_z = ANKLE_HEIGHT * H
    cos_leg = np.cos(np.radians(REST_LEG_ABDUCTION_DEG))
    knee_z = ankle_z + SHIN_LENGTH * H * leg * cos_leg
    hip_z = knee_z + THIGH_LENGTH * H * leg * cos_leg
    chin_z = H * (1.0 - HEAD_HEIGHT * shape.head_scale)
    span = chin_z - hip_z
    torso_len = span * (1.0 - NECK_SHARE)
    shoulder_top_z = hip_z + torso_len

    def level(key: str) -> float:
        return hip_z + TORSO_LEVELS[key] * torso_len

    sy = SHOULDER_HALF_SPAN * H * shape.shoulder_width * (1.0 + SEX_SHOULDER_GAIN * (sex - 0.5))
    hy = HIP_HALF_SPAN * H * shape.hip_width * (1.0 + SEX_HIP_GAIN * (sex - 0.5))
    head_len = HEAD_HEIGHT * H * shape.head_scale

    p: dict[str, np.ndarray] = {}
    p["pelvis"] = np.array([0.0, 0.0, level("pelvis")])
    p["spine_lower"] = np.array([-0.004 * H, 0.0, level("spine_lower")])
    p["spine_upper"] = np.array([-0.006 * H, 0.0, level("spine_upper")])
    p["chest"] = np.array([-0.006 * H, 0.0, level("chest")])
    p["neck_base"] = np.array([-0.010 * H, 0.0, shoulder_top_z])
    p["head"] = np.array([0.0, 0.0, chin_z + 0.25 * head_len])
    p["head_top"] = np.array([0.0, 0.0, H])
    p["chin"] = np.array([0.40 * head_len, 0.0, chin_z])
    for side, s in (("l", 1.0), ("r", -1.0)):
        shoulder = np.array([-0.005 * H, s * sy, level("shoulder")])
        d = rest_arm_direction(int(s))
        elbow = shoulder + d * UPPER_ARM_LENGTH * H * arm
        wrist = elbow + d * FOREARM_LENGTH * H * arm
        p[f"clavicle_{side}"] = np.array([0.008 * H, s * 0.02 * H, level("clavicle")])
        p[f"shoulder_{side}"] = shoulder
        p[f"elbow_{side}"] = elbow
        p[f"wrist_{side}"] = wrist
        p[f"hand_end_{side}"] = wrist + d * HAND_LENGTH * H * arm
        foot = float(getattr(shape, "foot_length", 1.0))
        hip = np.array([0.0, s * hy, hip_z])
        dl = rest_leg_direction(int(s))
        knee = hip + dl * THIGH_LENGTH * H * leg + np.array([0.004 * H, 0.0, 0.0])
        ankle = knee + dl * SHIN_LENGTH * H * leg + np.array([-0.008 * H, 0.0, 0.0])
        toe = ankle + np.array([FOOT_TOE_JOINT * H * foot, s * 0.004 * H, -0.026 * H])
        p[f"hip_{side}"] = hip
        p[f"knee_{side}"] = knee
        p[f"ankle_{side}"] = ankle
        p[f"toe_{side}"] = toe
        p[f"toe_end_{side}"] = toe + np.array([FOOT_TOE_END * H * foot, 0.0, -0.004 * H])
    rest = np.stack([p[n] for n in NAMES])
    return Skeleton(
        rest_positions=rest,
        stature=H,
        chin_z=chin_z,
        shoulder_top_z=shoulder_top_z,
        navel_z=level("navel"),
    )


def forward_kinematics(
    offsets: np.ndarray,
    local_rotations: np.ndarray,
    root_position: np.ndarray | None = None,
    root_rotation: np.ndarray | None = None,
) -> np.ndarray:
    """Global joint transforms of a posed skeleton (batched over leading axes).

    Rest frames are aligned with the body frame, so a joint's global transform
    maps its rest-aligned local frame to the output frame.

    Parameters
    ----------
    offsets : (J, 3) float64, metres
        Rest position of each joint relative to its parent (root: absolute).
    local_rotations : (..., J, 3, 3) float64
        Rotation of each joint relative to its rest orientation, in its
        parent's frame.
    root_position : (..., 3) float64, metres, optional
        Root joint position (default: its rest position ``offsets[0]``).
    root_rotation : (..., 3, 3) float64, optional
        Extra rotation applied to the whole body about the root (heading).

    Returns
    -------
    out_from_joint : (..., J, 4, 4) float64
        Global transforms; ``[..., j, :3, 3]`` are the joint positions.
    """
    check_shape("offsets", offsets, (N_INTERNAL, 3))
    R = np.asarray(local_rotations, dtype=np.float64)
    if R.shape[-3:] != (N_INTERNAL, 3, 3):
        raise ValueError(f"local_rotations: expected shape (..., {N_INTERNAL}, 3, 3), got {R.shape}")
    batch = R.shape[:-3]
    G = np.zeros(batch + (N_INTERNAL, 4, 4))
    G[..., 3, 3] = 1.0
    root_R = R[..., 0, :, :]
    if root_rotation is not None:
        root_R = np.asarray(root_rotation) @ root_R
    G[..., 0, :3, :3] = root_R
    G[..., 0, :3, 3] = offsets[0] if root_position is None else root_position
    for j in range(1, N_INTERNAL):
        pj = PARENTS[j]
        Rp = G[..., pj, :3, :3]
        G[..., j, :3, :3] = Rp @ R[..., j, :, :]
        G[..., j, :3, 3] = G[..., pj, :3, 3] + Rp @ offsets[j]
    return G


def spec_joints(positions: np.ndarray) -> np.ndarray:
    """The 15 ``skeletons/1`` joints from internal joint positions.

    head = midpoint of skull top and chin; neck = neck base (spine level with
    the top of the shoulders); torso = midpoint of neck and the hip-centre
    midpoint; the limb joints are the internal joint centres.

    Parameters
    ----------
    positions : (..., J, 3) float64, metres

    Returns
    -------
    joints : (..., 15, 3) float64, metres, in depthskel.joints.JOINT_NAMES order
    """
    positions = np.asarray(positions, dtype=np.float64)
    if positions.shape[-2:] != (N_INTERNAL, 3):
        raise ValueError(f"positions: expected shape (..., {N_INTERNAL}, 3), got {positions.shape}")
    P = lambda n: positions[..., INDEX[n], :]  # noqa: E731
    out = np.empty(positions.shape[:-2] + (N_JOINTS, 3))
    neck = P("neck_base")
    hips = 0.5 * (P("hip_l") + P("hip_r"))
    table = {
        "head": 0.5 * (P("head_top") + P("chin")),
        "neck": neck,
        "torso": 0.5 * (neck + hips),
        "shoulder_left": P("shoulder_l"),
        "shoulder_right": P("shoulder_r"),
        "elbow_left": P("elbow_l"),
        "elbow_right": P("elbow_r"),
        "wrist_left": P("wrist_l"),
        "wrist_right": P("wrist_r"),
        "hip_left": P("hip_l"),
        "hip_right": P("hip_r"),
        "knee_left": P("knee_l"),
        "knee_right": P("knee_r"),
        "ankle_left": P("ankle_l"),
        "ankle_right": P("ankle_r"),
    }
    for i, name in enumerate(JOINT_NAMES):
        out[..., i, :] = table[name]
    return out
