"""``runtime export SKELETONS --format bvh|csv --out FILE``: skeletons/1 in the formats of other tools.

**CSV**: one row per person and frame: ``frame, time, id``, then for each of
the 15 joints (spec order) ``<joint>_x, _y, _z`` (metres, world frame, z up)
and ``<joint>_confidence``; a joint that was not estimated has empty
coordinates and confidence 0.

**BVH**: one file per track (``NAME_id<ID>.bvh``), the 15-joint hierarchy of
:data:`depthskel.joints.JOINT_PARENT` rooted at the torso, in centimetres
and BVH's usual axes (Y up, the rest pose facing +Z, the person's left +X:
``bvh = (x, z, -y)`` of the world). The bone lengths are the track's:
the median over its frames of each bone's length. The rest offsets of the
torso's children (neck, hips) and the neck's (head, shoulders) are the
track's median shape of those triangles; the limbs rest in a T-pose
(arms along X, legs down -Y). Each frame's joint rotations turn the rest
pose onto the measured joints: a least-squares (Kabsch) fit for the torso
and the neck, the smallest swing for the single-child joints. Channels:
root ``Xposition Yposition Zposition Zrotation Xrotation Yrotation``, the
others ``Zrotation Xrotation Yrotation`` (degrees; R = Rz Rx Ry).

A BVH skeleton has fixed bone lengths; skeletons whose bones change length
between frames (any tracker's output) cannot be reproduced exactly: the
export reports the largest distance between the BVH's joints and the
input's. Frames where the track was not seen, or a joint was null, hold the
previous pose of that joint (counted in the summary).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from depthskel.config import option, save
from depthskel.errors import ConfigError, DataError, check_shape
from depthskel.io import atomic_write_text
from depthskel.joints import JOINT_IDS, JOINT_NAMES, JOINT_PARENT, N_JOINTS
from depthskel.progress import bar, summary
from depthskel.skeletons import Frame, read_skeletons

BVH_FROM_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
"""Axes: BVH's (X left, Y up, Z forward of the rest pose) from the world's (z up)."""
CM = 100.0
"""BVH units per metre (centimetres, what mocap tools expect)."""
DEFAULT_FPS = 30.0
J = JOINT_IDS
CHILDREN = {j: [c for c in range(N_JOINTS) if JOINT_PARENT[c] == j] for j in range(N_JOINTS)}
ROOT = J["torso"]
SWING_CHILD = {J["shoulder_left"]: J["elbow_left"], J["shoulder_right"]: J["elbow_right"],
               J["elbow_left"]: J["wrist_left"], J["elbow_right"]: J["wrist_right"],
               J["hip_left"]: J["knee_left"], J["hip_right"]: J["knee_right"],
               J["knee_left"]: J["ankle_left"], J["knee_right"]: J["ankle_right"]}
"""Joints with one child: their rotation is the swing that points the bone at that child."""
REST_DIRECTION = {J["elbow_left"]: (1, 0, 0), J["wrist_left"]: (1, 0, 0), J["elbow_right"]: (-1, 0, 0),
                  J["wrist_right"]: (-1, 0, 0), J["knee_left"]: (0, -1, 0), J["ankle_left"]: (0, -1, 0),
                  J["knee_right"]: (0, -1, 0), J["ankle_right"]: (0, -1, 0)}
"""T-pose direction of each limb bone (BVH axes), by child joint."""
DEFAULT_TRIANGLES = {  # used for a child a track never shows: the mannequin's proportions
    J["neck"]: (0, 1, 0), J["hip_left"]: (0.32, -0.95, 0), J["hip_right"]: (-0.32, -0.95, 0),
    J["head"]: (0, 1, 0), J["shoulder_left"]: (0.99, -0.15, 0), J["shoulder_right"]: (-0.99, -0.15, 0),
}
END_SITES = {J["head"]: (0, 10.0, 0), J["wrist_left"]: (8.0, 0, 0), J["wrist_right"]: (-8.0, 0, 0),
             J["ankle_left"]: (0, 0, 10.0), J["ankle_right"]: (0, 0, 10.0)}
"""cm: end of each leaf's segment (top of the head, hand, toes), for viewers that draw bones."""


@dataclass
class ExportConfig:
    """``runtime export``."""

    skeletons: str = option("", "the skeletons/1 file (skeletons.jsonl or a recording's gt.jsonl)")
    format: str = option("bvh", "output format", choices=("bvh", "csv"))
    out: str = option("", "output file (bvh: one NAME_id<ID>.bvh per track beside it)")
    fps: float = option(0.0, "frames per second of the BVH (0: from the skeletons' times, else 30)", lo=0.0)


# -- rotations -------------------------------------------------------------------------------------
def kabsch(rest: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """(3, 3) rotation R minimising sum |R rest_i - observed_i|^2.

    Parameters
    ----------
    rest, observed : (n, 3) float64, n >= 2 not all parallel
    """
    check_shape("rest", rest, (None, 3))
    check_shape("observed", observed, rest.shape)
    u, _, vt = np.linalg.svd(observed.T @ rest)
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    return u @ np.diag([1.0, 1.0, d]) @ vt


def swing(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3, 3) the smallest rotation taking direction ``a`` to direction ``b``."""
    from runtime.formats.floor import rotation_between

    return rotation_between(a, b)


def euler_zxy(rot: np.ndarray) -> np.ndarray:
    """(n, 3) degrees (z, x, y) with R = Rz Rx Ry of (n, 3, 3) rotations."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(rot).as_euler("ZXY", degrees=True)


def body_frame(up: np.ndarray, left: np.ndarray) -> np.ndarray | None:
    """(3, 3) columns (left, up, forward) of a frame from an up and a left vector, None if degenerate."""
    nu = np.linalg.norm(up)
    if nu < 1e-9:
        return None
    u = up / nu
    lft = left - (left @ u) * u
    nl = np.linalg.norm(lft)
    if nl < 1e-9:
        return None
    lft /= nl
    return np.stack([lft, u, np.cross(lft, u)], axis=1)


# -- the track's skeleton --------------------------------------------------------------------------
def track_rest_offsets(joints: np.ndarray) -> np.ndarray:
    """(15, 3) float64, BVH units: rest offset of each joint from its parent (root: zeros).

    Parameters
    ----------
    joints : (n_frames, 15, 3) float64, BVH axes and units, NaN = missing
    """
    check_shape("joints", joints, (None, N_JOINTS, 3))
    offsets = np.zeros((N_JOINTS, 3))
    lengths = np.zeros(N_JOINTS)
    for c, p in enumerate(JOINT_PARENT):
        if p < 0:
            continue
        d = np.linalg.norm(joints[:, c] - joints[:, p], axis=1)
        d = d[np.isfinite(d)]
        lengths[c] = float(np.median(d)) if d.size else 0.0
    for parent in (ROOT, J["neck"]):
        local: dict[int, list] = {k: [] for k in CHILDREN[parent]}
        for f in joints:
            frame = _triangle_frame(f, parent)
            if frame is None:
                continue
            for k in CHILDREN[parent]:
                if np.isfinite(f[k]).all():
                    local[k].append(frame.T @ (f[k] - f[parent]))
        for k, vs in local.items():
            v = np.median(np.array(vs), axis=0) if vs else np.asarray(DEFAULT_TRIANGLES[k], float)
            offsets[k] = v / max(np.linalg.norm(v), 1e-12) * lengths[k]
    for child, direction in REST_DIRECTION.items():
        offsets[child] = np.asarray(direction, float) * lengths[child]
    return offsets


def _triangle_frame(f: np.ndarray, parent: int) -> np.ndarray | None:
    """Body frame (columns left, up, forward; BVH axes) at the torso or the neck of one frame, or None.

    Up: neck minus the hips' centre (torso), head minus neck (neck; neck minus
    torso when the head is missing); left: the left minus the right hip or shoulder.
    """
    if parent == ROOT:
        up = f[J["neck"]] - 0.5 * (f[J["hip_left"]] + f[J["hip_right"]])
        left = f[J["hip_left"]] - f[J["hip_right"]]
    else:
        top = f[J["head"]] - f[J["neck"]]
        up = top if np.isfinite(top).all() else f[J["neck"]] - f[ROOT]
        left = f[J["shoulder_left"]] - f[J["shoulder_right"]]
    if not (np.isfinite(up).all() and np.isfinite(left).all() and np.isfinite(f[parent]).all()):
        return None
    return body_frame(up, left)


def frame_rotations(f: np.ndarray, offsets: np.ndarray, previous_local: np.ndarray) -> tuple[np.ndarray, int]:
    """(15, 3, 3) local rotations of one frame, and how many joints held their previous rotation.

    Parameters
    ----------
    f : (15, 3) float64, the frame's joints, BVH axes and units (NaN = missing)
    offsets : (15, 3) float64, rest offsets
    previous_local : (15, 3, 3) float64, the previous frame's local rotations (held where data is missing)
    """
    glob = np.zeros((N_JOINTS, 3, 3))
    local = previous_local.copy()
    held = 0
    order = _topological()
    for j in order:
        p = JOINT_PARENT[j]
        parent_g = np.eye(3) if p < 0 else glob[p]
        kids = [k for k in CHILDREN[j] if np.isfinite(f[k]).all()] if np.isfinite(f[j]).all() else []
        if j in (ROOT, J["neck"]) and len(kids) >= 2:
            g = kabsch(offsets[kids], f[kids] - f[j])
            local[j] = parent_g.T @ g
        elif j in SWING_CHILD and SWING_CHILD[j] in kids:
            c = SWING_CHILD[j]
            g = swing(parent_g @ offsets[c], f[c] - f[j]) @ parent_g
            local[j] = parent_g.T @ g
        elif CHILDREN[j]:
            held += 1
        else:
            local[j] = np.eye(3)  # leaves: their rotation moves only their end site
        glob[j] = parent_g @ local[j]
    return local, held


def _topological() -> list[int]:
    out, todo = [], [ROOT]
    while todo:
        j = todo.pop(0)
        out.append(j)
        todo += CHILDREN[j]
    return out


def forward_kinematics(root: np.ndarray, local: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(15, 3) joint positions of one pose (BVH axes and units).

    Parameters
    ----------
    root : (3,) root position
    local : (15, 3, 3) local rotations
    offsets : (15, 3) rest offsets
    """
    glob = np.zeros((N_JOINTS, 3, 3))
    pos = np.zeros((N_JOINTS, 3))
    for j in _topological():
        p = JOINT_PARENT[j]
        if p < 0:
            glob[j], pos[j] = local[j], root
        else:
            glob[j] = glob[p] @ local[j]
            pos[j] = pos[p] + glob[p] @ offsets[j]
    return pos


@dataclass
class TrackMotion:
    """One track as a BVH motion."""

    track_id: int
    first_frame: int
    offsets: np.ndarray
    root: np.ndarray
    """(n, 3) root positions, BVH units."""
    local: np.ndarray
    """(n, 15, 3, 3) local rotations."""
    held: int
    """joint-frames that held the previous rotation (missing data)."""
    max_error_m: float
    """largest distance between the BVH's joints and the input's, metres."""


def track_motion(track_id: int, frames: dict[int, np.ndarray]) -> TrackMotion:
    """The BVH motion of one track.

    Parameters
    ----------
    track_id : int
    frames : dict of frame index to (15, 3) float64 joints, metres, world frame (NaN = missing)
    """
    first, last = min(frames), max(frames)
    n = last - first + 1
    joints = np.full((n, N_JOINTS, 3), np.nan)
    for i, jw in frames.items():
        check_shape("joints", jw, (N_JOINTS, 3))
        joints[i - first] = (jw @ BVH_FROM_WORLD.T) * CM
    offsets = track_rest_offsets(joints)
    local = np.zeros((n, N_JOINTS, 3, 3))
    root = np.zeros((n, 3))
    previous = np.tile(np.eye(3), (N_JOINTS, 1, 1))
    last_root = np.nanmean(joints[:, ROOT], axis=0) if np.isfinite(joints[:, ROOT]).any() else np.zeros(3)
    held = 0
    worst = 0.0
    for i in range(n):
        previous, h = frame_rotations(joints[i], offsets, previous)
        held += h
        if np.isfinite(joints[i, ROOT]).all():
            last_root = joints[i, ROOT]
        local[i], root[i] = previous, last_root
        ok = np.isfinite(joints[i]).all(axis=1)
        if ok.any() and (first + i) in frames:
            pos = forward_kinematics(root[i], local[i], offsets)
            worst = max(worst, float(np.linalg.norm(pos[ok] - joints[i][ok], axis=1).max()) / CM)
    return TrackMotion(track_id, first, offsets, root, local, held, worst)


def bvh_text(motion: TrackMotion, fps: float) -> str:
    """The BVH file of a track motion."""
    lines = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        pad = "  " * depth
        kind = "ROOT" if JOINT_PARENT[j] < 0 else "JOINT"
        lines.append(f"{pad}{kind} {JOINT_NAMES[j]}")
        lines.append(f"{pad}{{")
        o = motion.offsets[j]
        lines.append(f"{pad}  OFFSET {o[0]:.6f} {o[1]:.6f} {o[2]:.6f}")
        if kind == "ROOT":
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
        else:
            lines.append(f"{pad}  CHANNELS 3 Zrotation Xrotation Yrotation")
        for c in CHILDREN[j]:
            emit(c, depth + 1)
        if not CHILDREN[j]:
            e = END_SITES[j]
            lines.extend([f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET {e[0]:.6f} {e[1]:.6f} {e[2]:.6f}",
                          f"{pad}  }}"])
        lines.append(f"{pad}}}")

    emit(ROOT, 0)
    order = []

    def walk(j):  # channel order in MOTION: the order joints appear in the hierarchy
        order.append(j)
        for c in CHILDREN[j]:
            walk(c)

    walk(ROOT)
    n = len(motion.root)
    angles = np.stack([euler_zxy(motion.local[:, j]) for j in order], axis=1)  # (n, 15, 3)
    lines += ["MOTION", f"Frames: {n}", f"Frame Time: {1.0 / fps:.8f}"]
    for i in range(n):
        vals = list(motion.root[i]) + list(angles[i].ravel())
        lines.append(" ".join(f"{v:.6f}" for v in vals))
    return "\n".join(lines) + "\n"


def csv_text(frames: list[Frame]) -> str:
    """The CSV of every person-frame (see the module doc)."""
    head = ["frame", "time", "id"] + [f"{n}_{a}" for n in JOINT_NAMES for a in ("x", "y", "z", "confidence")]
    rows = [",".join(head)]
    for fr in frames:
        for p in fr.persons:
            vals = [str(fr.frame), f"{fr.time:.6f}", str(p.id)]
            for j in range(N_JOINTS):
                if np.isfinite(p.joints[j]).all():
                    vals += [f"{v:.5f}" for v in p.joints[j]] + [f"{p.confidence[j]:.4f}"]
                else:
                    vals += ["", "", "", "0"]
            rows.append(",".join(vals))
    return "\n".join(rows) + "\n"


def skeleton_fps(frames: list[Frame]) -> float:
    """Frames per second from the frames' times (median step), else :data:`DEFAULT_FPS`."""
    if len(frames) < 2:
        return DEFAULT_FPS
    idx = np.array([f.frame for f in frames], float)
    t = np.array([f.time for f in frames], float)
    step = np.diff(t) / np.diff(idx)
    step = step[np.isfinite(step) & (step > 0)]
    return float(1.0 / np.median(step)) if step.size else DEFAULT_FPS


def bvh_path(out: Path, track_id: int) -> Path:
    stem = out.name[: -len(".bvh")] if out.name.lower().endswith(".bvh") else out.name
    return out.with_name(f"{stem}_id{track_id}.bvh")


def main(config: ExportConfig, progress: bool = True) -> dict:
    """Export a skeletons/1 file.

    Returns
    -------
    dict with ``files`` (list of Path) and, for BVH, ``tracks`` (TrackMotion by id)
    """
    if not config.skeletons:
        raise ConfigError("skeletons: no skeletons file given")
    if not config.out:
        raise ConfigError("out: no output file given")
    frames = read_skeletons(config.skeletons)
    out = Path(config.out)
    if config.format == "csv":
        path = atomic_write_text(out, csv_text(frames))
        rows = sum(len(f.persons) for f in frames)
        save(config, out.with_name(out.name + ".toml"))
        summary(f"runtime export: {rows} person-frames of {len(frames)} frames -> {path}")
        return {"files": [path]}
    tracks: dict[int, dict[int, np.ndarray]] = {}
    for fr in frames:
        for p in fr.persons:
            tracks.setdefault(p.id, {})[fr.frame] = p.joints
    tracks = {k: v for k, v in tracks.items() if any(np.isfinite(j).all(axis=1).any() for j in v.values())}
    if not tracks:
        raise DataError(f"{config.skeletons}: no person with any joint; nothing to export")
    fps = config.fps or skeleton_fps(frames)
    files, motions = [], {}
    with bar(len(tracks), "export bvh", unit="track", disable=not progress) as pbar:
        for tid, by_frame in sorted(tracks.items()):
            motion = track_motion(tid, by_frame)
            files.append(atomic_write_text(bvh_path(out, tid), bvh_text(motion, fps)))
            motions[tid] = motion
            pbar.update(1)
    save(config, out.with_name(out.name + ".toml"))
    held = sum(m.held for m in motions.values())
    each = ", ".join(f"id {t}: {len(m.root)} frames, {m.max_error_m * 1000:.0f} mm" for t, m in motions.items())
    summary(f"runtime export: {len(files)} BVH file(s) at {fps:.3g} fps ({each}: largest joint difference from the "
            f"input, from fixed bone lengths); {held} joint-frames held -> {files[0].parent}")
    return {"files": files, "tracks": motions}
