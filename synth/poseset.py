"""Pose sets: motion-capture poses stored as joint rotations of the procedural skeleton.

A pose set is an ``.npz`` file (written by :func:`derive` / ``synth derive-poses``)
with

- ``joints`` (J,) str: the joints of :data:`synth.skeleton.ROTATABLE` whose
  rotations are stored, in order;
- ``quaternions`` (N, J, 4) float16: local rotation of each joint relative to
  the rest pose, body axes, (w, x, y, z), root without its heading;
- ``clip`` (N,) int32: index into ``clips`` (str, the source file of each pose);
- ``mirrored`` (N,) bool: the left-right mirror image of a source frame;
- ``source`` () str: where the motions come from and their licence.

:func:`load_pose_set` validates the file (names the file and key on error) and
:func:`PoseSet.pose` builds a :class:`synth.pose.Pose`. Poses beyond the joint
limits of :mod:`synth.pose` (by more than the tolerance of
:func:`synth.posefit.limit_violations`) are dropped when the set is derived.
"""

from __future__ import annotations

import io
import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from depthskel.errors import DataError
from depthskel.io import atomic_write_bytes
from depthskel.progress import bar, summary
from synth import posefit
from synth import skeleton as sk
from synth.pose import Pose, quaternion_from_matrix

CMU_SOURCE = (
    "CMU Graphics Lab Motion Capture Database, http://mocap.cs.cmu.edu/ (created with funding from NSF "
    "EIA-0196217). Free for research and commercial use; the database asks to be credited as above. "
    "Frames read from public BVH conversions of the original AMC files, retargeted onto the synth skeleton "
    "by joint positions (synth/posefit.py)."
)
"""Source and licence note stored in the derived pose sets."""

_SUBJECT = re.compile(r"^0*(\d+)_")


def subject_of(path: str | Path) -> int | None:
    """CMU subject number of a file named like ``131_03.bvh`` or ``002_01.bvh``, else None."""
    m = _SUBJECT.match(Path(path).name)
    return int(m.group(1)) if m else None


def _mirror(R: np.ndarray) -> np.ndarray:
    """(F, J, 3, 3): the left-right mirror image of local rotations R (F, J, 3, 3).

    Mirroring the body frame through y = 0 maps a rotation R to M R M (M = diag(1, -1, 1))
    and swaps each _l joint with its _r joint.
    """
    M = np.diag([1.0, -1.0, 1.0])
    out = M @ R @ M
    swapped = out.copy()
    for n in sk.NAMES:
        if n.endswith("_l"):
            a, b = sk.INDEX[n], sk.INDEX[n[:-2] + "_r"]
            swapped[:, a], swapped[:, b] = out[:, b], out[:, a]
    return swapped


@dataclass
class PoseSet:
    """Poses loaded from a pose-set file.

    Attributes
    ----------
    path : str
    joints : tuple of str
    rotations : (N, J, 3, 3) float64
        Local rotations, rows in ``joints`` order.
    clip : (N,) int32
    clips : tuple of str
    mirrored : (N,) bool
    source : str
    """

    path: str
    joints: tuple[str, ...]
    rotations: np.ndarray
    clip: np.ndarray
    clips: tuple[str, ...]
    mirrored: np.ndarray
    source: str

    def __len__(self) -> int:
        return len(self.rotations)

    def pose(self, i: int) -> Pose:
        """Pose ``i`` (kind "mocap", facing +x, at the origin, grounded)."""
        rot = {n: self.rotations[i, k].copy() for k, n in enumerate(self.joints)}
        return Pose(rotations=rot, heading_rad=0.0, position_xy=(0.0, 0.0), kind="mocap")

    def label(self, i: int) -> str:
        """Metadata text of pose ``i``: its clip, and whether it is mirrored."""
        return f"mocap:{self.clips[int(self.clip[i])]}#{i}{'m' if self.mirrored[i] else ''}"


def _quats_to_matrices(q: np.ndarray) -> np.ndarray:
    q = q.astype(np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


@lru_cache(maxsize=4)
def load_pose_set(path: str) -> PoseSet:
    """Load and validate a pose-set file (cached per path).

    Raises
    ------
    DataError
        Missing or unreadable file, a missing key, wrong shapes, unknown joint
        names or non-unit quaternions; the message names the file and key.
    """
    p = Path(path)
    if not p.is_file():
        raise DataError(f"{p}: pose set not found")
    try:
        with np.load(p, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise DataError(f"{p}: cannot read the pose set ({exc})") from None
    for key in ("joints", "quaternions", "clip", "clips", "mirrored", "source"):
        if key not in data:
            raise DataError(f"{p}: key '{key}' missing (expected a pose set written by synth derive-poses)")
    joints = tuple(str(j) for j in data["joints"])
    unknown = [j for j in joints if j not in sk.ROTATABLE]
    if unknown:
        raise DataError(f"{p}: key 'joints': unknown joints {unknown}; expected names of synth.skeleton.ROTATABLE")
    q = data["quaternions"]
    n = len(q)
    if q.ndim != 3 or q.shape[1:] != (len(joints), 4) or n == 0:
        raise DataError(f"{p}: key 'quaternions': expected shape (N > 0, {len(joints)}, 4), got {q.shape}")
    norms = np.linalg.norm(q.astype(np.float64), axis=-1)
    if not np.all(np.isfinite(norms)) or np.abs(norms - 1.0).max() > 0.01:
        raise DataError(f"{p}: key 'quaternions': expected unit quaternions (|q| = 1 within 0.01)")
    clip, mirrored, clips = data["clip"], data["mirrored"], tuple(str(c) for c in data["clips"])
    if clip.shape != (n,) or mirrored.shape != (n,):
        raise DataError(f"{p}: keys 'clip' and 'mirrored': expected shape ({n},), got {clip.shape}, {mirrored.shape}")
    if n and (clip.min() < 0 or clip.max() >= len(clips)):
        raise DataError(f"{p}: key 'clip': expected indices into the {len(clips)} clips")
    return PoseSet(path=str(p), joints=joints, rotations=_quats_to_matrices(q), clip=clip.astype(np.int32),
                   clips=clips, mirrored=mirrored.astype(bool), source=str(data["source"]))


# ----------------------------------------------------------------- deriving


def poses_from_bvh(text: str, path: str, step: int, tolerance_deg: float = 10.0):
    """Fitted local rotations of every ``step``-th frame of a BVH file, within the joint limits.

    Returns
    -------
    rotations : (K, J, 3, 3) float64
        Kept frames (internal joint order).
    dropped : int
        Frames beyond the joint limits.
    """
    names, parents, positions, _ = posefit.bvh_joint_positions(text, path, step=step)
    P = posefit.map_positions(names, parents, positions, path)
    R, _ = posefit.fit_rotations(P)
    bad = posefit.limit_violations(R, tolerance_deg=tolerance_deg)
    return R[~bad], int(bad.sum())


def _pack(R: np.ndarray) -> np.ndarray:
    """(N, J_rot, 4) float16 quaternions of the rotatable joints of R (N, J, 3, 3)."""
    idx = [sk.INDEX[n] for n in sk.ROTATABLE]
    q = np.array([[quaternion_from_matrix(R[i, j]) for j in idx] for i in range(len(R))])
    q = np.where(q[..., :1] < 0, -q, q)  # w >= 0: one sign per rotation
    return q.astype(np.float16)


def derive(files: list[Path], out: Path, step: int, mirror: bool = True, max_poses: int = 0,
           seed: int = 0, progress: bool = True) -> dict:
    """Write a pose set from BVH files.

    Parameters
    ----------
    files : list of Path
        BVH files (any rig :func:`synth.posefit.map_positions` can name).
    out : Path
        The ``.npz`` to write (atomically).
    step : int
        Every step-th frame of each file.
    mirror : bool
        Add the left-right mirror image of every pose.
    max_poses : int
        Keep at most this many source frames (a seeded random subset; 0 = all).
    seed : int
        Seed of that subset.

    Returns
    -------
    dict
        Counts: files, frames read, dropped beyond limits, poses written.
    """
    rots, clip, clips, dropped, read = [], [], [], 0, 0
    pb = bar(len(files), "derive-poses", unit="file", disable=not progress)
    for f in files:
        pb.update(1)
        text = Path(f).read_text(encoding="utf-8", errors="replace")
        R, bad = poses_from_bvh(text, str(f), step)
        read += len(R) + bad
        dropped += bad
        rots.append(R)
        clip.append(np.full(len(R), len(clips), dtype=np.int32))
        clips.append(Path(f).name)
    pb.close()
    if not rots or sum(len(r) for r in rots) == 0:
        raise DataError(f"{out}: no poses within the joint limits in {len(files)} files")
    R = np.concatenate(rots)
    c = np.concatenate(clip)
    if max_poses and len(R) > max_poses:
        keep = np.sort(np.random.default_rng(seed).choice(len(R), max_poses, replace=False))
        R, c = R[keep], c[keep]
    mirrored = np.zeros(len(R), dtype=bool)
    if mirror:
        R = np.concatenate([R, _mirror(R)])
        c = np.concatenate([c, c])
        mirrored = np.concatenate([mirrored, np.ones(len(mirrored), dtype=bool)])
    buf = io.BytesIO()
    np.savez_compressed(buf, joints=np.array(sk.ROTATABLE), quaternions=_pack(R), clip=c, clips=np.array(clips),
                        mirrored=mirrored, source=np.array(CMU_SOURCE))
    atomic_write_bytes(out, buf.getvalue())
    load_pose_set.cache_clear()
    counts = {"files": len(files), "frames_read": read, "dropped_beyond_limits": dropped, "poses": len(R),
              "bytes": len(buf.getvalue())}
    summary(f"synth derive-poses: {out}: {counts['poses']} poses from {len(files)} files "
            f"({read} frames read, {dropped} beyond the joint limits dropped), {counts['bytes'] / 1e6:.2f} MB")
    return counts


def select_files(folder: str | Path, exclude_subjects=(), only_subjects=()) -> list[Path]:
    """BVH files under ``folder`` (recursive, sorted), filtered by CMU subject number.

    Raises
    ------
    DataError
        The folder does not exist or no file is left after the filter.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(f"{folder}: BVH folder not found")
    files = sorted(p for p in folder.rglob("*") if p.suffix.lower() == ".bvh")
    ex, only = set(exclude_subjects), set(only_subjects)
    files = [f for f in files if subject_of(f) not in ex and (not only or subject_of(f) in only)]
    if not files:
        raise DataError(f"{folder}: no BVH files left (exclude {sorted(ex)}, only {sorted(only)})")
    return files


__all__ = ["CMU_SOURCE", "PoseSet", "derive", "load_pose_set", "poses_from_bvh", "select_files", "subject_of"]
