"""``runtime import FORMAT SOURCE --out REC``: other people's depth data as a ``depth-rig/1`` recording.

Every importer (:mod:`runtime.formats.rosbag`, :mod:`runtime.formats.tum`)
is a *source*: it names its cameras (intrinsics, depth scale, pose when the
data has one) before anything is written, then yields each camera's depth
images with their timestamps, as the integer units they were stored in. The
core here

1. applies a ``--calibration`` file (intrinsics and poses by camera name);
2. writes every image losslessly (same integer units, ``depth_scale`` of the
   source) into a staging folder beside the output;
3. pairs the frames of the cameras by timestamp (:func:`pair_frames`) and
   renames each image to its frame number, so that a camera missing from a
   frame is a missing file (a dropped frame, as the spec says);
4. writes ``rig.json``, ``import.json`` (what was found, timestamps, counts)
   and ``import.toml`` (the resolved config), and renames the staging folder
   to the output only when all of it is complete.

A failure at any point removes the staging folder: nothing half-written is
left under the output's name.
"""

from __future__ import annotations

import logging
import os
import shutil
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from depthskel.camera import Intrinsics
from depthskel.config import option, save
from depthskel.errors import ConfigError, DataError, bad_value
from depthskel.io import atomic_write_json, write_depth_png
from depthskel.progress import bar, summary
from depthskel.rig import FRAME_DIGITS, CameraSpec, Rig, frame_path, write_rig

log = logging.getLogger(__name__)

FORMATS = ("rosbag", "realsense", "tum")
DEFAULT_FPS = 30.0
"""frames per second written when a recording has a single frame (no interval to measure)."""


@dataclass
class ImportConfig:
    """``runtime import``: where the data comes from and how it is read."""

    format: str = option("rosbag", "what SOURCE is", choices=FORMATS)
    sources: list[str] = option([], "ROS 1 .bag files, one ROS 2 bag folder, or TUM folders (one per camera)")
    out: str = option("", "the depth-rig/1 recording folder to write (must not exist or be empty)")
    topics: list[str] = option([], "rosbag: depth image topics to import (empty: every depth topic with a CameraInfo)")
    world_frame: str = option("world", "rosbag: tf frame of the world (z up, floor z = 0)")
    sync_tolerance: float = option(
        0.0, "seconds: frames of different cameras this close in time are one frame (0: half a frame interval)",
        lo=0.0, hi=10.0,
    )
    calibration: str = option("", "OpenCV YAML or OpenPTrack camera_poses.yaml giving intrinsics/poses by camera")
    reference: str = option("", "the reference camera C0 (empty: the first camera)")


@dataclass
class SourceCamera:
    """One camera of a source, as found before any image is read.

    Attributes
    ----------
    name : str
        Folder name in the recording.
    intrinsics : Intrinsics
        With the ``depth_scale`` of the source's integer units.
    world_from_camera : (4, 4) float64 or None
        None when the source has no pose for it (a calibration may give one).
    source : str
        Topic or folder it comes from.
    frame_id : str
        Its optical frame (rosbag), also a name a calibration may use.
    detail : str
        One word on the encoding, for the summary.
    intrinsics_known : bool
        False when ``intrinsics`` are a format's documented defaults, not this camera's.
    """

    name: str
    intrinsics: Intrinsics
    world_from_camera: np.ndarray | None
    source: str
    frame_id: str = ""
    detail: str = ""
    intrinsics_known: bool = True


class Warnings:
    """Counted warnings: the first of each kind is logged, all are counted for the summary."""

    def __init__(self):
        self.counts: Counter = Counter()

    def warn(self, kind: str, message: str) -> None:
        if not self.counts[kind]:
            log.warning("%s", message)
        self.counts[kind] += 1

    def text(self) -> str:
        return ", ".join(f"{k} x{n}" for k, n in self.counts.items()) or "none"


class Source(Protocol):
    """What an importer provides (see the module doc)."""

    cameras: list[SourceCamera]
    n_images: int
    warnings: Warnings

    def images(self) -> Iterator[tuple[str, int, np.ndarray]]:
        """(camera name, timestamp in ns, (h, w) uint16 units) in any order."""
        ...


# -- pairing ---------------------------------------------------------------------------------------
def frame_interval_ns(stamps: dict[str, np.ndarray]) -> float | None:
    """Median frame interval over the cameras (ns), None when no camera has two frames."""
    medians = [float(np.median(np.diff(np.sort(s)))) for s in stamps.values() if len(s) > 1]
    medians = [m for m in medians if m > 0]
    return float(np.median(medians)) if medians else None


def pair_frames(stamps: dict[str, np.ndarray], tolerance_ns: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Group the frames of several cameras into synchronised frames by timestamp.

    The frames of all cameras are taken in time order; a frame joins the
    current group when its camera is not in it yet and it is at most
    ``tolerance_ns`` after the group's first frame, otherwise it starts a new
    group. A group without some camera is a dropped frame of that camera.

    Parameters
    ----------
    stamps : dict of camera name to (n_c,) int64, nanoseconds, increasing
    tolerance_ns : float, nanoseconds

    Returns
    -------
    group_times : (n_groups,) int64, nanoseconds
        Time of each group's first frame.
    group_of : dict of camera name to (n_c,) int64
        Group (frame number) of each of the camera's frames.
    """
    events = sorted(
        (int(t), order, k) for order, s in enumerate(stamps.values()) for k, t in enumerate(np.asarray(s))
    )
    names = list(stamps)
    group_of = {n: np.full(len(stamps[n]), -1, np.int64) for n in names}
    times: list[int] = []
    members: set[int] = set()
    for t, order, k in events:
        if not times or order in members or t - times[-1] > tolerance_ns:
            times.append(t)
            members = set()
        members.add(order)
        group_of[names[order]][k] = len(times) - 1
    return np.array(times, dtype=np.int64), group_of


# -- the output folder -----------------------------------------------------------------------------
def check_new_output(out: Path) -> None:
    """Raise DataError unless ``out`` can be created as a new recording."""
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise DataError(f"{out}: already exists and is not an empty folder; choose a new output folder")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DataError(f"{out.parent}: cannot create the output's parent folder ({exc.strerror or exc})") from None
    if not os.access(out.parent, os.W_OK):
        raise DataError(f"{out.parent}: output's parent folder is not writable")


class Staging:
    """A folder beside the output that becomes the output only when complete."""

    def __init__(self, out: Path):
        self.out = out
        self.path = out.parent / f".{out.name}.importing-{os.getpid()}"
        if self.path.exists():
            shutil.rmtree(self.path)
        self.path.mkdir(parents=True)
        self.raw = self.path / ".raw"

    def raw_path(self, camera: str, k: int) -> Path:
        return self.raw / camera / f"{k:0{FRAME_DIGITS}d}.png"

    def commit(self) -> None:
        shutil.rmtree(self.raw, ignore_errors=True)
        if self.out.exists():  # an empty folder (checked before): replace it
            self.out.rmdir()
        os.replace(self.path, self.out)

    def abort(self) -> None:
        shutil.rmtree(self.path, ignore_errors=True)


# -- calibration -----------------------------------------------------------------------------------
def apply_calibration(cameras: list[SourceCamera], path: str, warnings: Warnings) -> list[SourceCamera]:
    """Intrinsics and poses of a calibration file put on the cameras it names (by name or frame id)."""
    from runtime.formats.calibration import read_calibration

    entries = read_calibration(path)
    out = []
    used = set()
    for cam in cameras:
        key = cam.name if cam.name in entries else cam.frame_id if cam.frame_id in entries else None
        if key is None and len(cameras) == 1 and len(entries) == 1:
            key = next(iter(entries))  # one camera, one calibration: no names needed
        if key is None:
            out.append(cam)
            continue
        used.add(key)
        e = entries[key]
        intr, known = cam.intrinsics, cam.intrinsics_known
        if e.intrinsics is not None:
            known = True
            i = e.intrinsics
            if (i.width, i.height) != (intr.width, intr.height):
                raise DataError(
                    f"{path}: camera '{key}' is calibrated at {i.width}x{i.height} but its images are "
                    f"{intr.width}x{intr.height}"
                )
            intr = Intrinsics(width=intr.width, height=intr.height, fx=i.fx, fy=i.fy, cx=i.cx, cy=i.cy,
                              depth_scale=intr.depth_scale)
        pose = e.world_from_camera if e.world_from_camera is not None else cam.world_from_camera
        out.append(SourceCamera(cam.name, intr, pose, cam.source, cam.frame_id, cam.detail, known))
    unused = sorted(set(entries) - used)
    if unused:
        names = ", ".join(f"{c.name} ({c.frame_id})" if c.frame_id else c.name for c in cameras)
        raise DataError(f"{path}: calibration of camera '{unused[0]}' matches no camera; cameras are {names}")
    return out


# -- the job ---------------------------------------------------------------------------------------
def open_source(config: ImportConfig) -> Source:
    """The importer of ``config.format`` opened on ``config.sources`` (nothing is written)."""
    if not config.sources:
        raise ConfigError("sources: no SOURCE given")
    if config.format in ("rosbag", "realsense"):
        from runtime.formats.rosbag import BagSource

        return BagSource(config)
    if config.format == "tum":
        from runtime.formats.tum import TumSource

        return TumSource(config)
    raise ConfigError(bad_value("command line", "format", config.format, "one of " + ", ".join(FORMATS)))


def main(config: ImportConfig, progress: bool = True) -> dict:  # noqa: C901 (one check per import option; split in a later round)
    """Import ``config.sources`` into a new recording ``config.out``.

    Returns
    -------
    dict with ``out`` (Path), ``rig`` (Rig), ``frames``, ``images`` and
    ``dropped`` (per camera), ``warnings`` (Counter)
    """
    if not config.out:
        raise ConfigError("out: no output folder given")
    out = Path(config.out)
    check_new_output(out)
    source = open_source(config)
    warnings = source.warnings
    cameras = source.cameras
    if config.calibration:
        cameras = apply_calibration(cameras, config.calibration, warnings)
    pose_errors = getattr(source, "pose_errors", {})
    for cam in cameras:
        if cam.world_from_camera is None and cam.name in pose_errors:
            raise DataError(pose_errors[cam.name] + f" (and {config.calibration} has no pose for it)")
        if not cam.intrinsics_known:
            i = cam.intrinsics
            warnings.warn("default intrinsics", f"camera '{cam.name}': no intrinsics in the data or calibration; "
                          f"using the format's defaults fx={i.fx} fy={i.fy} cx={i.cx} cy={i.cy}")
        if cam.world_from_camera is None:
            warnings.warn("no pose", f"camera '{cam.name}': no extrinsics in the data or calibration; written as "
                          "the identity (run 'runtime calibrate-floor' on the recording to put the floor at z = 0)")
    names = [c.name for c in cameras]
    if config.reference and config.reference not in names:
        raise ConfigError(bad_value("command line", "reference", config.reference, "one of " + ", ".join(names)))
    by_name = {c.name: c for c in cameras}
    staging = Staging(out)
    try:
        stamps: dict[str, list[int]] = {n: [] for n in names}
        with bar(source.n_images, f"import {config.format}", unit="image", disable=not progress) as pbar:
            for name, stamp, units in source.images():
                cam = by_name[name]
                shape = (cam.intrinsics.height, cam.intrinsics.width)
                if units.shape != shape:
                    raise DataError(
                        f"{cam.source}: image of {units.shape[1]}x{units.shape[0]} at t={stamp * 1e-9:.6f} s; "
                        f"expected {shape[1]}x{shape[0]} as its camera info says"
                    )
                pbar.update(1)
                if stamps[name] and stamp <= stamps[name][-1]:
                    warnings.warn("timestamps backwards", f"{cam.source}: timestamp {stamp * 1e-9:.6f} s is not after "
                                  f"the previous {stamps[name][-1] * 1e-9:.6f} s; that image is dropped")
                    continue
                write_depth_png(staging.raw_path(name, len(stamps[name])), units)
                stamps[name].append(stamp)
        empty = [n for n in names if not stamps[n]]
        if empty:
            raise DataError(f"{by_name[empty[0]].source}: no depth image could be read for camera '{empty[0]}'")
        arrays = {n: np.array(s, dtype=np.int64) for n, s in stamps.items()}
        interval = frame_interval_ns(arrays)
        tolerance = config.sync_tolerance * 1e9 if config.sync_tolerance > 0 else (interval or 0.0) / 2
        times, group_of = pair_frames(arrays, tolerance)
        for n in names:
            for k, g in enumerate(group_of[n]):
                dst = frame_path(staging.path, n, int(g))
                dst.parent.mkdir(parents=True, exist_ok=True)
                os.replace(staging.raw_path(n, k), dst)
        fps = 1e9 / float(np.median(np.diff(times))) if len(times) > 1 else DEFAULT_FPS
        specs = tuple(
            CameraSpec(c.name, c.intrinsics, c.world_from_camera if c.world_from_camera is not None else np.eye(4))
            for c in cameras
        )
        rig = Rig(cameras=specs, fps=round(fps, 6), reference=config.reference or names[0])
        dropped = {n: int(len(times) - len(arrays[n])) for n in names}
        write_rig(staging.path, rig)
        atomic_write_json(staging.path / "import.json", {
            "format": config.format,
            "sources": [str(s) for s in config.sources],
            "frames": len(times),
            "fps": rig.fps,
            "sync_tolerance_s": tolerance * 1e-9,
            "depth_rounding_max_m": float(getattr(source, "max_rounding_m", 0.0)),
            "frame_stamps_ns": [int(t) for t in times],
            "cameras": {
                c.name: {"source": c.source, "frame_id": c.frame_id, "encoding": c.detail,
                         "images": len(arrays[c.name]), "dropped_frames": dropped[c.name],
                         "stamps_ns": [int(t) for t in arrays[c.name]]}
                for c in cameras
            },
            "warnings": dict(warnings.counts),
        })
        save(config, staging.path / "import.toml")
        staging.commit()
    except BaseException:
        staging.abort()
        raise
    cams = ", ".join(f"{c.name} <- {c.source} ({c.detail} {c.intrinsics.width}x{c.intrinsics.height}, "
                     f"{len(arrays[c.name])} images, {dropped[c.name]} dropped)" for c in cameras)
    summary(f"runtime import: {config.format}, {len(cameras)} camera(s): {cams}; {len(times)} frames at "
            f"{rig.fps:.3g} fps, sync tolerance {tolerance * 1e-6:.1f} ms; warnings: {warnings.text()} -> {out}")
    return {"out": out, "rig": rig, "frames": len(times), "images": {n: len(a) for n, a in arrays.items()},
            "dropped": dropped, "warnings": warnings.counts}
