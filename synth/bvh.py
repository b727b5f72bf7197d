"""BVH motion capture files mapped onto the procedural skeleton.

:func:`load_bvh` parses HIERARCHY / MOTION (any channel order, any rotation
channel subset, OFFSETs in any unit), maps the common joint names (CMU,
MotionBuilder / Mixamo, lowercase and underscore variants) onto the internal
joints of :mod:`synth.skeleton` and retargets each frame:

- the world frame of the file is found from its rest skeleton (up = from the
  hips toward the head, left = from the right hip toward the left hip,
  forward = left x up), so Y-up or Z-up files facing any way all map onto
  the body frame (x forward, y left, z up);
- each mapped joint's rotation relative to ITS rest pose, taken in world
  axes, is copied onto our joint relative to our rest pose, after a per-joint
  rest correction that turns our rest bone direction onto the file's (a
  T-pose arm along the file's left axis onto our A-pose arm, ...);
- the root's yaw becomes the pose heading and the root translation, scaled
  by the file skeleton's height, the floor position.

Errors name the file, the line and what was expected (:class:`DataError`).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from depthskel.errors import DataError
from synth import skeleton as sk
from synth.pose import Pose, rot_x, rot_y, rot_z, rotation_between

NOMINAL_HEIGHT_M = 1.70
"""metres: the file skeleton's rest height (lowest to highest point) is scaled to this."""

BVH_SUFFIXES = (".bvh",)

MAX_CHANNELS = 6
"""Channels a BVH joint can have: three positions and three rotations."""

MAX_JOINT_DEPTH = 256
"""Deepest joint nesting accepted (a human skeleton is about 10 deep); deeper is not a skeleton and
would exhaust the parser's stack."""

MAX_COUNT_DIGITS = 12
"""Digits of a count (frames, channels) accepted: Python refuses to convert integers of more than
4300 digits, and a clip of 10^12 frames does not exist."""

MIN_FRAME_TIME_S = 1e-4
"""seconds: shortest frame time accepted (10 kHz; motion capture runs at 30-480 Hz)."""

_ALIASES: dict[str, str] = {
    # side-free names (after removing a left/right marker)
    "hips": "pelvis", "hip": "pelvis", "pelvis": "pelvis", "root": "pelvis",
    "neck": "neck_base", "head": "head",
    "shoulder": "clavicle", "collar": "clavicle", "clavicle": "clavicle",
    "arm": "shoulder", "upperarm": "shoulder", "humerus": "shoulder",
    "forearm": "elbow", "lowerarm": "elbow", "elbow": "elbow", "radius": "elbow",
    "hand": "wrist", "wrist": "wrist",
    "upleg": "hip", "thigh": "hip", "upperleg": "hip", "femur": "hip",
    "leg": "knee", "shin": "knee", "lowerleg": "knee", "knee": "knee", "tibia": "knee", "calf": "knee",
    "foot": "ankle", "ankle": "ankle",
    "toebase": "toe", "toe": "toe", "toes": "toe",
}
"""Normalised BVH joint names (lowercase, no prefix/underscores, side removed) -> internal joint stem."""

_SIDED = {"clavicle", "shoulder", "elbow", "wrist", "hip", "knee", "ankle", "toe"}


def _normalise(name: str) -> str:
    name = name.split(":")[-1]  # "mixamorig:LeftArm" -> "LeftArm"
    if name.lower().startswith("cc_base_"):  # Character Creator / iClone rig: CC_Base_L_Thigh -> L_Thigh
        name = name[len("cc_base_"):]
    return re.sub(r"[^a-z0-9]", "", name.lower())


def map_joint_name(name: str) -> str | None:
    """Internal joint a BVH joint name maps to (spine joints excepted), or None.

    >>> map_joint_name("mixamorig:LeftForeArm")
    'elbow_l'
    >>> map_joint_name("right_up_leg")
    'hip_r'
    """
    n = _normalise(name)
    side = None
    for prefix, s in (("left", "l"), ("right", "r")):
        if n.startswith(prefix):
            side, n = s, n[len(prefix):]
            break
        if n.endswith(prefix):
            side, n = s, n[: -len(prefix)]
            break
    if side is None and len(n) > 2 and n[0] in "lr" and n[1:] in _ALIASES and _ALIASES[n[1:]] in _SIDED:
        side, n = n[0], n[1:]  # CMU ASF style: lhumerus, rfemur
    stem = _ALIASES.get(n)
    if stem is None:
        return None
    if stem in _SIDED:
        return f"{stem}_{side}" if side else None
    return stem if side is None else None


@dataclass
class _Joint:
    name: str
    parent: int
    offset: np.ndarray
    channels: list[str] = field(default_factory=list)
    end_offset: np.ndarray | None = None


class _Tokens:
    """Whitespace tokens with their line numbers, for error messages."""

    def __init__(self, text: str, path: str):
        self.path = path
        self.items: list[tuple[str, int]] = []
        for ln, line in enumerate(text.splitlines(), start=1):
            for tok in line.replace("{", " { ").replace("}", " } ").split():
                self.items.append((tok, ln))
        self.i = 0
        self.last_line = len(text.splitlines())

    def peek(self) -> str | None:
        return self.items[self.i][0] if self.i < len(self.items) else None

    def line(self) -> int:
        return self.items[self.i][1] if self.i < len(self.items) else self.last_line

    def fail(self, expected: str):
        got = repr(self.peek()) if self.peek() is not None else "end of file"
        raise DataError(f"{self.path}: line {self.line()}: expected {expected}, got {got}")

    def take(self, expected: str | None = None) -> str:
        tok = self.peek()
        if tok is None or (expected is not None and tok.upper() != expected.upper()):
            self.fail(repr(expected) if expected else "more data")
        self.i += 1
        return tok

    def number(self, what: str) -> float:
        """The next token as a finite number (NaN and infinities are not values of a clip)."""
        tok = self.peek()
        try:
            value = float(tok)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            self.fail(what)
        if not np.isfinite(value):
            self.fail(f"{what} (a finite number)")
        self.i += 1
        return value

    def integer(self, what: str) -> int:
        tok = self.peek()
        if tok is None or not re.fullmatch(rf"\d{{1,{MAX_COUNT_DIGITS}}}", tok):
            self.fail(f"{what} (an integer of at most {MAX_COUNT_DIGITS} digits)")
        self.i += 1
        return int(tok)

    def remaining(self) -> int:
        """Tokens not read yet."""
        return len(self.items) - self.i


_CHANNELS = {"xposition", "yposition", "zposition", "xrotation", "yrotation", "zrotation"}


def _parse_joint(t: _Tokens, joints: list[_Joint], parent: int, depth: int = 0) -> None:
    if depth > MAX_JOINT_DEPTH:
        t.fail(f"at most {MAX_JOINT_DEPTH} levels of nested JOINTs")
    name = t.take()
    t.take("{")
    t.take("OFFSET")
    offset = np.array([t.number("an OFFSET number") for _ in range(3)])
    index = len(joints)
    joints.append(_Joint(name=name, parent=parent, offset=offset))
    if (t.peek() or "").upper() == "CHANNELS":
        t.take()
        n = t.integer("the number of channels")
        if n > MAX_CHANNELS:
            t.i -= 1
            t.fail(f"a number of channels of at most {MAX_CHANNELS}")
        for _ in range(n):
            ch = t.peek()
            if ch is None or ch.lower() not in _CHANNELS:
                t.fail("a channel name (Xposition ... Zrotation)")
            joints[index].channels.append(t.take().lower())
    while True:
        tok = (t.peek() or "").upper()
        if tok == "JOINT":
            t.take()
            _parse_joint(t, joints, index, depth + 1)
        elif tok == "END":
            t.take()
            t.take("Site")
            t.take("{")
            t.take("OFFSET")
            joints[index].end_offset = np.array([t.number("an OFFSET number") for _ in range(3)])
            t.take("}")
        elif tok == "}":
            t.take()
            return
        else:
            t.fail("JOINT, End Site or '}'")


def parse_bvh(text: str, path: str = "<bvh>"):
    """Parse BVH text.

    Returns
    -------
    joints : list of _Joint
        In file order (parents first).
    frame_time : float, seconds
    motion : (n_frames, n_channels) float64
        Channel values in the order the channels are declared.

    Raises
    ------
    DataError
        Naming ``path``, the line number and what was expected.
    """
    t = _Tokens(text, path)
    t.take("HIERARCHY")
    t.take("ROOT")
    joints: list[_Joint] = []
    _parse_joint(t, joints, -1)
    while (t.peek() or "").upper() == "ROOT":
        t.fail("MOTION (only one ROOT is supported)")
    t.take("MOTION")
    t.take("Frames:")
    frames_line = t.line()
    n_frames = t.integer("the number of frames")
    if n_frames == 0:
        raise DataError(f"{path}: line {frames_line}: 'Frames: 0'; expected at least one frame of motion")
    t.take("Frame")
    t.take("Time:")
    frame_time = t.number("the frame time in seconds")
    if not frame_time >= MIN_FRAME_TIME_S:
        raise DataError(f"{path}: line {t.items[t.i - 1][1]}: expected a frame time >= {MIN_FRAME_TIME_S:g} s, "
                        f"got {frame_time}")
    n_ch = sum(len(j.channels) for j in joints)
    if n_ch == 0:
        raise DataError(f"{path}: no joint declares CHANNELS; expected motion channels (Xposition ... Zrotation)")
    # never more rows than the file has values for: a header claiming 10^11 frames must not take all
    # memory; the short file then fails below at the line where its values run out
    rows = min(n_frames, t.remaining() // n_ch + 1)
    motion = np.empty((rows, n_ch))
    for f in range(rows):
        start_line = t.line()
        for c in range(n_ch):
            if t.peek() is None:
                raise DataError(f"{path}: line {t.last_line}: expected {n_frames} frames of {n_ch} values, "
                                f"the file ends in frame {f}")
            if t.line() != start_line:
                raise DataError(f"{path}: line {start_line}: expected {n_ch} channel values in frame {f}, got {c}")
            motion[f, c] = t.number(f"a channel value (frame {f}, channel {c})")
    if rows < n_frames:
        raise DataError(f"{path}: line {frames_line}: 'Frames: {n_frames}' of {n_ch} channel values needs "
                        f"{n_frames * n_ch} values; the file has fewer")
    if t.peek() is not None:
        t.fail(f"the end of the file after {n_frames} frames")
    if not np.all(np.isfinite(motion)):
        raise DataError(f"{path}: non-finite channel values in MOTION")
    return joints, frame_time, motion


def _channel_rotations(joint: _Joint, values: np.ndarray) -> np.ndarray:
    """(F, 3, 3): rotation of one joint per frame, channels composed in file order."""
    F = len(values)
    R = np.broadcast_to(np.eye(3), (F, 3, 3)).copy()
    for k, ch in enumerate(joint.channels):
        if not ch.endswith("rotation"):
            continue
        a = np.radians(values[:, k])
        c, s = np.cos(a), np.sin(a)
        M = np.zeros((F, 3, 3))
        axis = "xyz".index(ch[0])
        i, j = [q for q in range(3) if q != axis]
        M[:, axis, axis] = 1.0
        M[:, i, i] = c
        M[:, j, j] = c
        # right-handed rotation about `axis`: (i, j) = (y, z), (x, z) reversed, (x, y)
        sign = -1.0 if axis == 1 else 1.0
        M[:, i, j] = -s * sign
        M[:, j, i] = s * sign
        R = R @ M
    return R


@dataclass
class BvhMotion:
    """A BVH clip mapped onto the internal skeleton.

    Attributes
    ----------
    path : str
    fps : float, frames per second
    n_frames : int
    mapping : dict of str to str
        BVH joint name -> internal joint name.
    rotations : (n_frames, J, 3, 3) float64
        Local rotations of every internal joint relative to our rest pose.
    heading_rad : (n_frames,) float64, radians
    position_xy : (n_frames, 2) float64, metres
    """

    path: str
    fps: float
    n_frames: int
    mapping: dict[str, str]
    rotations: np.ndarray
    heading_rad: np.ndarray
    position_xy: np.ndarray

    def pose(self, i: int) -> Pose:
        """The :class:`Pose` of frame ``i`` (kind "bvh", grounded)."""
        if not 0 <= i < self.n_frames:
            raise IndexError(f"{self.path}: frame {i} out of range 0..{self.n_frames - 1}")
        R = self.rotations[i]
        rot = {n: R[k].copy() for k, n in enumerate(sk.NAMES) if n not in sk.SITES}
        return Pose(rotations=rot, heading_rad=float(self.heading_rad[i]),
                    position_xy=(float(self.position_xy[i, 0]), float(self.position_xy[i, 1])), kind="bvh")


def _snap(v: np.ndarray) -> np.ndarray:
    """(3,) float64: the signed coordinate axis nearest to direction ``v``."""
    out = np.zeros(3)
    k = int(np.argmax(np.abs(v)))
    out[k] = np.sign(v[k])
    return out


def _file_frame(joints: list[_Joint], rest: np.ndarray, mapping: dict[int, str], path: str) -> np.ndarray:
    """(3, 3) body_from_file rotation found from the rest skeleton."""
    by = {v: k for k, v in mapping.items()}
    need = ["pelvis", "head", "hip_l", "hip_r"]
    missing = [n for n in need if n not in by and not (n == "head" and "neck_base" in by)]
    if missing:
        raise DataError(f"{path}: cannot map the skeleton: no joint found for {', '.join(missing)} "
                        f"(joint names: {', '.join(j.name for j in joints)})")
    top = rest[by["head"]] if "head" in by else rest[by["neck_base"]]
    up = top - rest[by["pelvis"]]
    left = rest[by["hip_l"]] - rest[by["hip_r"]]
    if "shoulder_l" in by and "shoulder_r" in by:
        left = left + rest[by["shoulder_l"]] - rest[by["shoulder_r"]]
    # files are authored along their axes: snap to the nearest one so a slightly
    # stooped or asymmetric rest skeleton does not tilt the whole motion
    up = _snap(up)
    left = left - up * np.dot(left, up)
    if np.linalg.norm(left) < 1e-9:
        raise DataError(f"{path}: the left and right hips coincide in the rest pose")
    left = _snap(left)
    forward = np.cross(left, up)
    return np.stack([forward, left, up])


def _map_joints(joints: list[_Joint], path: str) -> dict[int, str]:
    mapping: dict[int, str] = {}
    for k, j in enumerate(joints):
        target = map_joint_name(j.name)
        if target is not None and target not in mapping.values():
            mapping[k] = target
    if 0 not in mapping:
        mapping[0] = "pelvis"  # the root is the hips whatever its name
    # spine: the joints strictly between the hips and the neck, spread over our three
    by = {v: k for k, v in mapping.items()}
    if "neck_base" in by:
        chain = []
        k = joints[by["neck_base"]].parent
        while k > 0 and k != by["pelvis"]:
            chain.append(k)
            k = joints[k].parent
        chain = [c for c in reversed(chain) if c not in mapping]
        if len(chain) == 1:
            picks = {chain[0]: "spine_lower"}
        elif len(chain) == 2:
            picks = {chain[0]: "spine_lower", chain[1]: "chest"}
        elif len(chain) >= 3:
            picks = {chain[0]: "spine_lower", chain[len(chain) // 2]: "spine_upper", chain[-1]: "chest"}
        else:
            picks = {}
        mapping.update(picks)
    return mapping


def _file_rest_and_rotations(joints: list[_Joint], motion: np.ndarray):
    """Rest positions (nb, 3), local rotations (nb, F, 3, 3) and root positions (F, 3) in the file's frame."""
    F = len(motion)
    nb = len(joints)
    rest = np.zeros((nb, 3))
    col = 0
    local = np.empty((nb, F, 3, 3))
    root_pos = np.zeros((F, 3))
    for k, j in enumerate(joints):
        rest[k] = j.offset + (rest[j.parent] if j.parent >= 0 else 0.0)
        vals = motion[:, col:col + len(j.channels)]
        local[k] = _channel_rotations(j, vals)
        if k == 0:
            root_pos[:] = j.offset
            for c, ch in enumerate(j.channels):
                if ch.endswith("position"):
                    root_pos[:, "xyz".index(ch[0])] = vals[:, c]
        col += len(j.channels)
    return rest, local, root_pos


def _retarget(joints: list[_Joint], motion: np.ndarray, path: str):
    F = len(motion)
    rest, local, root_pos = _file_rest_and_rotations(joints, motion)
    ends = [rest[k] + j.end_offset for k, j in enumerate(joints) if j.end_offset is not None]
    mapping = _map_joints(joints, path)
    C = _file_frame(joints, rest, mapping, path)
    pts = np.vstack([rest] + ends) @ C.T
    height = float(pts[:, 2].max() - pts[:, 2].min())
    if not height > 0:
        raise DataError(f"{path}: the rest skeleton has no height")
    scale = NOMINAL_HEIGHT_M / height
    glob = np.empty_like(local)
    for k, j in enumerate(joints):
        glob[k] = local[k] if j.parent < 0 else glob[j.parent] @ local[k]
    D = _body_deltas(glob, rest, mapping, C, F)
    R = np.empty((F, sk.N_INTERNAL, 3, 3))
    for idx in range(sk.N_INTERNAL):
        parent = sk.PARENTS[idx]
        R[:, idx] = D[idx] if parent < 0 else np.einsum("fba,fbc->fac", D[parent], D[idx])
    fwd = D[0][:, :, 0]  # where the body's forward axis points
    heading = np.arctan2(fwd[:, 1], fwd[:, 0])
    for f in range(F):
        R[f, 0] = rot_z(-heading[f]) @ R[f, 0]
    pos = (root_pos @ C.T) * scale
    return R, heading, pos[:, :2], {joints[k].name: v for k, v in mapping.items()}


def _body_deltas(glob: np.ndarray, rest: np.ndarray, mapping: dict, C: np.ndarray, F: int) -> np.ndarray:
    """(J, F, 3, 3) global rotation of each internal joint in body axes, corrected to our rest bones."""
    ours = sk.rest_skeleton(_nominal_shape())
    by = {v: k for k, v in mapping.items()}
    children = {n: [c for c, (_, p) in zip(sk.NAMES, sk.JOINT_TREE, strict=True) if p == n] for n in sk.NAMES}
    D = np.broadcast_to(np.eye(3), (sk.N_INTERNAL, F, 3, 3)).copy()
    Qs = np.broadcast_to(np.eye(3), (sk.N_INTERNAL, 3, 3)).copy()
    for idx, name in enumerate(sk.NAMES):
        parent = sk.PARENTS[idx]
        if name not in by:
            D[idx] = D[parent] if parent >= 0 else np.eye(3)
            Qs[idx] = Qs[parent] if parent >= 0 else np.eye(3)
            continue
        b = by[name]
        dW = np.einsum("ab,fbc,dc->fad", C, glob[b], C)  # body_from_file delta in body axes
        # a joint without a mapped child (hand, head, toe) keeps its parent's rest
        # correction, so it stays in line with the bone before it
        Q = Qs[parent] if parent >= 0 else np.eye(3)
        # the bone direction: toward the main mapped child on both skeletons
        kids = [c for c in children[name] if c in by and c not in sk.SITES]
        if name != "pelvis" and kids:
            ours_dir = ours.position(kids[0]) - ours.position(name)
            file_dir = C @ (rest[by[kids[0]]] - rest[b])
            if np.linalg.norm(file_dir) > 1e-9:
                Q = rotation_between(ours_dir, file_dir)
        Qs[idx] = Q
        D[idx] = dW @ Q
    return D


def _nominal_shape():
    from synth.shape import BodyShape

    return BodyShape()


def load_bvh(path: str | os.PathLike) -> BvhMotion:
    """Load a BVH file and map it onto the internal skeleton.

    Parameters
    ----------
    path : path

    Returns
    -------
    BvhMotion

    Raises
    ------
    DataError
        Unreadable or malformed file (names the file and line), or a skeleton
        without recognisable hips, head and legs.
    """
    path = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise DataError(f"{path}: cannot read BVH file ({exc.strerror or exc})") from None
    joints, frame_time, motion = parse_bvh(text, path)
    with np.errstate(over="ignore", invalid="ignore"):
        R, heading, pos, mapping = _retarget(joints, motion, path)
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(heading)) and np.all(np.isfinite(pos))):
        raise DataError(f"{path}: OFFSET or MOTION values too large to make a skeleton of (non-finite poses)")
    return BvhMotion(path=path, fps=1.0 / frame_time, n_frames=len(motion), mapping=mapping,
                     rotations=R, heading_rad=heading, position_xy=pos)


def load_bvh_dir(folder: str | os.PathLike) -> list[BvhMotion]:
    """Load every ``*.bvh`` file in a folder (sorted by name, not recursive).

    Raises
    ------
    DataError
        The folder does not exist, holds no BVH file, or a file in it is malformed.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(f"{folder}: BVH folder not found")
    paths = [p for p in sorted(folder.iterdir()) if p.suffix.lower() in BVH_SUFFIXES and p.is_file()]
    if not paths:
        raise DataError(f"{folder}: no BVH file in the folder (expected *.bvh files)")
    return [load_bvh(p) for p in paths]


# keep the axis helpers importable from here for tests that build rotations
__all__ = ["BvhMotion", "load_bvh", "load_bvh_dir", "map_joint_name", "parse_bvh", "NOMINAL_HEIGHT_M",
           "rot_x", "rot_y", "rot_z"]
