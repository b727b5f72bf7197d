"""Joint rotations of the procedural skeleton fitted to motion-capture joint positions.

:mod:`synth.bvh` copies each BVH joint's rotation relative to the file's rest
pose, which needs a clean rest pose (T- or A-pose with identity rest
rotations). Many conversions of the CMU database do not have one (the
Character Creator rig's rest skeleton has its legs along the file's forward
axis). Positions are convention free, so this module works from them:

1. forward kinematics of the file gives every file joint's position per frame
   (:func:`bvh_joint_positions`);
2. the file joints are named onto ours (:func:`synth.bvh.map_joint_name`, the
   neck base is the first joint above the clavicles' branch point, a hand's
   end is the mean of its children);
3. each of our bones is swung from its parent's fitted frame onto the file's
   bone direction; thighs and upper arms are then twisted about their axis so
   the knee / elbow hinge axis is the one the limb bends about (when the limb
   is bent by more than :data:`HINGE_MIN_DEG`), a straight leg so its foot
   points where the file's foot points; the trunk rotation from the pelvis to
   the chest frame (shoulder line and upper spine) is spread over the three
   spine joints like :func:`synth.pose.set_trunk`;
4. :func:`limit_violations` measures the anatomical angles of
   :data:`synth.pose.JOINT_LIMITS_DEG` that positions determine and a pose
   beyond them (by more than a tolerance) is dropped by the caller.

All rotations are in body-frame axes relative to our rest pose, the
:class:`synth.pose.Pose` convention.
"""

from __future__ import annotations

import numpy as np

from depthskel.errors import DataError
from synth import skeleton as sk
from synth.bvh import _channel_rotations, _snap, map_joint_name, parse_bvh
from synth.pose import JOINT_LIMITS_DEG, rot_z
from synth.shape import BodyShape

HINGE_MIN_DEG = 20.0
"""degrees: a knee / elbow bent less than this gives no reliable hinge axis (the
twist of the thigh / upper arm is then taken from the foot, or left at the swing)."""

TRUNK_SHARES = (0.3, 0.35, 0.35)
"""Share of the pelvis-to-chest rotation given to spine_lower, spine_upper, chest
(the split of :func:`synth.pose.set_trunk`)."""

ELBOW_HINGE_LOCAL = {s: np.cross(sk.rest_arm_direction(s), [1.0, 0.0, 0.0]) for s in (1, -1)}
"""Elbow flexion axis in the upper arm's rest frame (:func:`synth.pose.set_arm`), per side."""

KNEE_HINGE_LOCAL = np.array([0.0, 1.0, 0.0])
"""Knee flexion axis in the thigh's rest frame (:func:`synth.pose.set_leg`: about +y)."""


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12)


def _axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(F, 3, 3): rotations by ``angle`` (F,) radians about unit ``axis`` (F, 3)."""
    k = _unit(axis)
    K = np.zeros(k.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2] = -k[..., 2], k[..., 1]
    K[..., 1, 0], K[..., 1, 2] = k[..., 2], -k[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -k[..., 1], k[..., 0]
    s, c = np.sin(angle)[..., None, None], np.cos(angle)[..., None, None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def _swing(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(F, 3, 3): smallest rotations taking directions u (F, 3) onto v (F, 3)."""
    u, v = _unit(u), _unit(v)
    axis = np.cross(u, v)
    s = np.linalg.norm(axis, axis=-1)
    c = np.clip(np.sum(u * v, axis=-1), -1.0, 1.0)
    # antiparallel: any perpendicular axis
    perp = np.cross(u, [1.0, 0.0, 0.0])
    perp = np.where(np.linalg.norm(perp, axis=-1, keepdims=True) < 1e-6, np.cross(u, [0.0, 1.0, 0.0]), perp)
    axis = np.where((s < 1e-9)[..., None], perp, axis)
    return _axis_angle(axis, np.arctan2(s, c))


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.sum(_unit(a) * _unit(b), axis=-1), -1.0, 1.0)))


def _twist_onto(W: np.ndarray, bone: np.ndarray, local_axis: np.ndarray, target: np.ndarray,
                use: np.ndarray) -> np.ndarray:
    """Twist frames W (F, 3, 3) about their bone (F, 3) so W @ local_axis points as
    close to ``target`` (F, 3) as a twist allows, where ``use`` (F,) bool."""
    a = _unit(bone)
    cur = W @ local_axis
    cur = _unit(cur - a * np.sum(cur * a, axis=-1, keepdims=True))
    tgt = target - a * np.sum(target * a, axis=-1, keepdims=True)
    ok = use & (np.linalg.norm(tgt, axis=-1) > 1e-6)
    tgt = _unit(tgt)
    phi = np.arctan2(np.sum(np.cross(cur, tgt) * a, axis=-1), np.sum(cur * tgt, axis=-1))
    phi = np.where(ok, phi, 0.0)
    return _axis_angle(a, phi) @ W


def _power(R: np.ndarray, t: float) -> np.ndarray:
    """(F, 3, 3): rotations R (F, 3, 3) raised to the fraction t (same axis, t x angle)."""
    cos = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    ang = np.arccos(cos)
    axis = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    small = np.linalg.norm(axis, axis=-1) < 1e-9
    axis = np.where(small[..., None], [1.0, 0.0, 0.0], axis)
    return _axis_angle(axis, np.where(small, 0.0, ang * t))


def _frame(left: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(F, 3, 3): world_from_body rotation whose y is ``left`` and z is ``up`` (orthonormalised on up)."""
    z = _unit(up)
    y = _unit(left - z * np.sum(left * z, axis=-1, keepdims=True))
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=-1)


# --------------------------------------------------------------- file side


def bvh_joint_positions(text: str, path: str = "<bvh>", step: int = 1):
    """Positions of every joint of a BVH file per frame (file units and axes).

    Parameters
    ----------
    text : str
        The file's text.
    path : str
        Named in errors.
    step : int
        Every step-th frame is evaluated (from frame 0).

    Returns
    -------
    names : list of str
        File joint names; end sites are ``"<parent>/end"``.
    parents : (n,) int64
        Parent index per entry (-1 for the root).
    positions : (k, n, 3) float64, file units
    fps : float, frames per second
    """
    joints, frame_time, motion = parse_bvh(text, path)
    motion = motion[::max(int(step), 1)]
    F = len(motion)
    names, parents, pos = [], [], []
    G: list[np.ndarray] = []
    col = 0
    for j in joints:
        vals = motion[:, col:col + len(j.channels)]
        col += len(j.channels)
        L = _channel_rotations(j, vals)
        if j.parent < 0:
            p = np.broadcast_to(j.offset, (F, 3)).copy()
            for c, ch in enumerate(j.channels):
                if ch.endswith("position"):
                    p[:, "xyz".index(ch[0])] = vals[:, c]
            G.append(L)
        else:
            p = pos[j.parent] + np.einsum("fab,b->fa", G[j.parent], j.offset)
            G.append(G[j.parent] @ L)
        names.append(j.name)
        parents.append(j.parent)
        pos.append(p)
    for k, j in enumerate(joints):
        if j.end_offset is not None:
            names.append(f"{j.name}/end")
            parents.append(k)
            pos.append(pos[k] + np.einsum("fab,b->fa", G[k], j.end_offset))
    return names, np.array(parents, dtype=np.int64), np.stack(pos, axis=1), 1.0 / frame_time


_NEEDED = ("pelvis", "hip_l", "hip_r", "knee_l", "knee_r", "ankle_l", "ankle_r", "toe_l", "toe_r",
           "shoulder_l", "shoulder_r", "elbow_l", "elbow_r", "wrist_l", "wrist_r", "clavicle_l", "head")


def map_positions(names: list[str], parents: np.ndarray, positions: np.ndarray, path: str = "<bvh>"):  # noqa: C901
    """Our joints' positions from a file's joint positions, in the body axes (z up).

    Returns
    -------
    points : dict of str to (F, 3) float64, metres-free (file units), z up
        pelvis, hips, knees, ankles, toes, clavicle_l, shoulders, elbows,
        wrists, hand_end_l/r, neck_base, head, (head_top if the head has an
        end site), spine_low (first spine point above the pelvis), spine_high
        (the last below the neck base).

    Raises
    ------
    DataError
        A joint of :data:`_NEEDED` has no file joint.
    """
    index: dict[str, int] = {}
    for k, n in enumerate(names):
        if n.endswith("/end"):
            continue
        target = map_joint_name(n.split("/")[0])
        if target is not None and target not in index:
            index[target] = k
    if "pelvis" not in index:
        index["pelvis"] = 0
    missing = [n for n in _NEEDED if n not in index]
    if missing:
        raise DataError(f"{path}: cannot map the skeleton: no joint found for {', '.join(missing)}")
    children = {k: [c for c in range(len(names)) if parents[c] == k] for k in range(len(names))}

    def ancestors(k):
        out = []
        while k >= 0:
            out.append(k)
            k = int(parents[k])
        return out

    # neck base: the joint just above the branch point of the clavicles on the way to the head
    branch = int(parents[index["clavicle_l"]])
    head_chain = ancestors(index["head"])
    if branch not in head_chain:
        raise DataError(f"{path}: the clavicles do not branch off the head's chain")
    neck = head_chain[head_chain.index(branch) - 1] if head_chain.index(branch) > 0 else index["head"]
    spine = [k for k in reversed(ancestors(branch)) if k not in ancestors(index["pelvis"])]
    P = {n: positions[:, k] for n, k in index.items() if n in _NEEDED}
    P["neck_base"] = positions[:, neck]
    pel = P["pelvis"]
    spine_pts = [positions[:, k] for k in spine + [neck]]
    # distinct points only: zero-offset joints (LowerBack, Neck in some conversions) sit on their parent
    far: list[np.ndarray] = []
    for q in spine_pts:
        if np.median(np.linalg.norm(q - (far[-1] if far else pel), axis=-1)) > 1e-6:
            far.append(q)
    if len(far) < 2:
        raise DataError(f"{path}: no spine joints between the hips and the neck")
    P["spine_low"] = far[0]
    P["spine_high"] = far[-2]
    head_kids = [c for c in children[index["head"]] if names[c].endswith("/end")]
    if head_kids:
        P["head_top"] = positions[:, head_kids[0]]
    for side in "lr":
        w = index[f"wrist_{side}"]
        kids = children[w]
        if kids:
            P[f"hand_end_{side}"] = positions[:, kids].mean(axis=1)
    # body axes from the median posture: up = hips to neck, left = right hip to left hip
    up = _snap(np.median(P["neck_base"] - pel, axis=0))
    left = np.median(P["hip_l"] - P["hip_r"] + P["shoulder_l"] - P["shoulder_r"], axis=0)
    left = _snap(left - up * np.dot(left, up))
    if np.dot(left, up) != 0 or not left.any():
        raise DataError(f"{path}: cannot tell left from up in the file's axes")
    C = np.stack([np.cross(left, up), left, up])  # body_from_file
    return {n: p @ C.T for n, p in P.items()}


# --------------------------------------------------------------- fitting


def fit_rotations(P: dict[str, np.ndarray], rest: sk.Skeleton | None = None, calibrate_feet: bool = True):
    """Local rotations of our skeleton that put its bones along the file's.

    Parameters
    ----------
    P : dict of str to (F, 3) float64
        :func:`map_positions` output (any unit, body axes, z up).
    rest : Skeleton, optional
        Our rest skeleton (default: the nominal body).
    calibrate_feet : bool
        Turn the file's feet so their median angle to the shin over the clip is our rest angle
        (each rig puts its toe joint elsewhere; without this a whole clip walks on tiptoe).

    Returns
    -------
    rotations : (F, J, 3, 3) float64
        Local rotations relative to the rest pose (:data:`synth.skeleton.NAMES` order),
        root without its heading.
    heading_rad : (F,) float64, radians
        Yaw of the pelvis' forward axis about z.
    """
    rest = rest if rest is not None else sk.rest_skeleton(BodyShape())
    F = len(P["pelvis"])
    r = rest.position
    W = {}
    # pelvis up along the whole trunk (pelvis to neck base): where the first spine joint sits
    # relative to the hips differs between rigs and would tilt every pose by a rig constant
    # the pelvis' z is taken along the trunk axis; our rest trunk axis leans back by ~2 deg (neck base
    # 1.8 cm behind the pelvis), so a fitted pelvis is pitched by that much more than the file's and the
    # hips (1 mm at the knee) and spine make up for it - the pose sets were derived this way
    W["pelvis"] = _frame(P["hip_l"] - P["hip_r"], P["neck_base"] - P["pelvis"])
    chest = _frame(P["shoulder_l"] - P["shoulder_r"], P["neck_base"] - P["spine_high"])
    T = np.swapaxes(W["pelvis"], -1, -2) @ chest
    acc = W["pelvis"]
    for name, share in zip(("spine_lower", "spine_upper", "chest"), TRUNK_SHARES, strict=True):
        acc = acc @ _power(T, share)
        W[name] = acc

    def swing(name, parent, child, file_from, file_to):
        Wp = W[parent]
        d_rest = np.broadcast_to(r(child) - r(name), (F, 3))
        W[name] = _swing(np.einsum("fab,fb->fa", Wp, d_rest), file_to - file_from) @ Wp

    swing("neck_base", "chest", "head", P["neck_base"], P["head"])
    if "head_top" in P:
        swing("head", "neck_base", "head_top", P["head"], P["head_top"])
    else:
        W["head"] = W["neck_base"]
    for s, tag in ((1, "l"), (-1, "r")):
        W[f"clavicle_{tag}"] = W["chest"]
        swing(f"shoulder_{tag}", f"clavicle_{tag}", f"elbow_{tag}", P[f"shoulder_{tag}"], P[f"elbow_{tag}"])
        upper = P[f"elbow_{tag}"] - P[f"shoulder_{tag}"]
        fore = P[f"wrist_{tag}"] - P[f"elbow_{tag}"]
        bent = _angle_deg(upper, fore) > HINGE_MIN_DEG
        W[f"shoulder_{tag}"] = _twist_onto(W[f"shoulder_{tag}"], upper, ELBOW_HINGE_LOCAL[s],
                                           np.cross(upper, fore), bent)
        swing(f"elbow_{tag}", f"shoulder_{tag}", f"wrist_{tag}", P[f"elbow_{tag}"], P[f"wrist_{tag}"])
        if f"hand_end_{tag}" in P:
            swing(f"wrist_{tag}", f"elbow_{tag}", f"hand_end_{tag}", P[f"wrist_{tag}"], P[f"hand_end_{tag}"])
        else:
            W[f"wrist_{tag}"] = W[f"elbow_{tag}"]
        swing(f"hip_{tag}", "pelvis", f"knee_{tag}", P[f"hip_{tag}"], P[f"knee_{tag}"])
        thigh = P[f"knee_{tag}"] - P[f"hip_{tag}"]
        shin = P[f"ankle_{tag}"] - P[f"knee_{tag}"]
        foot = P[f"toe_{tag}"] - P[f"ankle_{tag}"]
        bent = _angle_deg(thigh, shin) > HINGE_MIN_DEG
        Wh = _twist_onto(W[f"hip_{tag}"], thigh, KNEE_HINGE_LOCAL, np.cross(thigh, shin), bent)
        # a straight leg: twist so the thigh's forward axis follows the foot
        W[f"hip_{tag}"] = _twist_onto(Wh, thigh, np.array([1.0, 0.0, 0.0]), foot, ~bent)
        swing(f"knee_{tag}", f"hip_{tag}", f"ankle_{tag}", P[f"knee_{tag}"], P[f"ankle_{tag}"])
        # rigs place the toe joint at their own angle below the ankle: calibrate the clip's median
        # foot-to-shin angle onto ours (a foot flat in stance stays flat) by a turn about the shin's hinge
        rest_foot = _angle_deg(r(f"toe_{tag}") - r(f"ankle_{tag}"), r(f"ankle_{tag}") - r(f"knee_{tag}"))
        offset = float(np.median(rest_foot - _angle_deg(foot, shin))) if calibrate_feet else 0.0
        hinge = W[f"knee_{tag}"] @ np.array([0.0, 1.0, 0.0])
        foot_fixed = np.einsum("fab,fb->fa", _axis_angle(hinge, np.full(F, -np.radians(offset))), foot)
        swing(f"ankle_{tag}", f"knee_{tag}", f"toe_{tag}", P[f"ankle_{tag}"], P[f"ankle_{tag}"] + foot_fixed)
        W[f"toe_{tag}"] = W[f"ankle_{tag}"]
    R = np.broadcast_to(np.eye(3), (F, sk.N_INTERNAL, 3, 3)).copy()
    for idx, name in enumerate(sk.NAMES):
        if name in sk.SITES or name not in W:
            continue
        parent = sk.PARENTS[idx]
        R[:, idx] = W[name] if parent < 0 else np.swapaxes(W[sk.NAMES[parent]], -1, -2) @ W[name]
    fwd = W["pelvis"][:, :, 0]
    heading = np.arctan2(fwd[:, 1], fwd[:, 0])
    R[:, 0] = np.stack([rot_z(-h) for h in heading]) @ R[:, 0]
    return R, heading


def limit_violations(R: np.ndarray, rest: sk.Skeleton | None = None, tolerance_deg: float = 10.0) -> np.ndarray:
    """Which fitted poses exceed the joint limits (:data:`synth.pose.JOINT_LIMITS_DEG`).

    Checked from the posed skeleton: knee and elbow flexion (angle between the
    bones), hip flexion and abduction of each thigh in the pelvis frame, trunk
    flexion / lateral bend of the chest in the pelvis frame, neck flexion /
    lateral bend of the head in the chest frame, and ankle dorsiflexion from the
    foot's angle to the shin relative to the rest pose.

    Parameters
    ----------
    R : (F, J, 3, 3) float64
        Local rotations (:func:`fit_rotations`).
    rest : Skeleton, optional
    tolerance_deg : float, degrees
        Allowed excursion beyond a limit (retargeting onto other proportions).

    Returns
    -------
    bad : (F,) bool
    """
    rest = rest if rest is not None else sk.rest_skeleton(BodyShape())
    G = sk.forward_kinematics(rest.offsets, R)
    p = G[..., :3, 3]
    rot = G[..., :3, :3]
    ix = sk.INDEX
    lim = JOINT_LIMITS_DEG
    tol = tolerance_deg
    bad = np.zeros(len(R), dtype=bool)

    def local(vec, frame_joint):
        return np.einsum("fba,fb->fa", rot[:, ix[frame_joint]], vec)

    def outside(value, key):
        lo, hi = lim[key]
        return (value < lo - tol) | (value > hi + tol)

    rest_foot = _angle_deg(rest.position("toe_l") - rest.position("ankle_l"),
                           rest.position("ankle_l") - rest.position("knee_l"))
    for tag in "lr":
        s = 1.0 if tag == "l" else -1.0
        thigh = p[:, ix[f"knee_{tag}"]] - p[:, ix[f"hip_{tag}"]]
        shin = p[:, ix[f"ankle_{tag}"]] - p[:, ix[f"knee_{tag}"]]
        foot = p[:, ix[f"toe_{tag}"]] - p[:, ix[f"ankle_{tag}"]]
        bad |= outside(_angle_deg(thigh, shin), "knee_flexion")
        t = _unit(local(thigh, "pelvis"))
        bad |= outside(np.degrees(np.arctan2(t[:, 0], -t[:, 2])), "hip_flexion")
        # abduction: the thigh's angle out of the pelvis' sagittal plane (stable at any flexion)
        bad |= outside(np.degrees(np.arcsin(np.clip(s * t[:, 1], -1, 1))) - sk.REST_LEG_ABDUCTION_DEG,
                       "hip_abduction")
        # dorsiflexion: the foot-to-shin angle shrinks as the toes come up
        bad |= outside(rest_foot - _angle_deg(foot, shin), "ankle_dorsiflexion")
        upper = p[:, ix[f"elbow_{tag}"]] - p[:, ix[f"shoulder_{tag}"]]
        fore = p[:, ix[f"wrist_{tag}"]] - p[:, ix[f"elbow_{tag}"]]
        bad |= outside(_angle_deg(upper, fore), "elbow_flexion")
    up = _unit(local(p[:, ix["neck_base"]] - p[:, ix["spine_upper"]], "pelvis"))
    bad |= outside(np.degrees(np.arctan2(up[:, 0], up[:, 2])), "trunk_flexion")
    bad |= outside(np.degrees(np.arctan2(-up[:, 1], up[:, 2])), "trunk_lateral")
    neck = _unit(local(p[:, ix["head"]] - p[:, ix["neck_base"]], "chest"))
    bad |= outside(np.degrees(np.arctan2(neck[:, 0], neck[:, 2])), "neck_flexion")
    bad |= outside(np.degrees(np.arctan2(-neck[:, 1], neck[:, 2])), "neck_lateral")
    return bad
