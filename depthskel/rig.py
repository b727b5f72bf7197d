"""Camera rigs and ``depth-rig/1`` recordings (see ``shared/spec/CONVENTIONS.md``).

A recording is a folder with ``rig.json``, one folder of 16-bit depth PNGs per
camera (``<camera>/000000.png`` ...) and an optional ``gt.jsonl``. Frame i of
every camera was captured at the same instant; a missing file is a dropped
frame.
"""

from __future__ import annotations

import json
import logging
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from depthskel import tolerances
from depthskel.camera import Intrinsics, rigidity_error
from depthskel.errors import DataError
from depthskel.io import atomic_write_json, read_depth_png, write_depth_png

FORMAT = "depth-rig/1"
FRAME_DIGITS = 6
log = logging.getLogger(__name__)

_NAME_RE = re.compile(r"^[A-Za-z0-9_.-]+$")


@dataclass(frozen=True)
class CameraSpec:
    """One calibrated depth camera of a rig.

    Attributes
    ----------
    name : str
        Folder name of its frames.
    intrinsics : Intrinsics
    world_from_camera : (4, 4) float64
        Rigid pose; maps camera-frame points to the world frame.
    """

    name: str
    intrinsics: Intrinsics
    world_from_camera: np.ndarray = field(default_factory=lambda: np.eye(4))

    def to_json(self) -> dict:
        i = self.intrinsics
        return {
            "name": self.name,
            "width": i.width,
            "height": i.height,
            "fx": i.fx,
            "fy": i.fy,
            "cx": i.cx,
            "cy": i.cy,
            "depth_scale": i.depth_scale,
            "world_from_camera": [[float(v) for v in row] for row in self.world_from_camera],
        }


@dataclass(frozen=True)
class Rig:
    """A synchronised network of depth cameras.

    Attributes
    ----------
    cameras : tuple of CameraSpec
    fps : float, frames per second
    reference : str
        Name of the reference camera C0 (defines the virtual frontal view).
    """

    cameras: tuple[CameraSpec, ...]
    fps: float = 30.0
    reference: str = ""

    def __post_init__(self):
        if not self.cameras:
            raise DataError("rig: has no cameras")
        if not self.reference:
            object.__setattr__(self, "reference", self.cameras[0].name)

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.cameras]

    def camera(self, name: str) -> CameraSpec:
        for c in self.cameras:
            if c.name == name:
                return c
        raise DataError(f"rig: no camera named '{name}'; cameras are {', '.join(self.names)}")

    @property
    def reference_camera(self) -> CameraSpec:
        return self.camera(self.reference)

    def subset(self, names: list[str]) -> "Rig":
        """The rig restricted to ``names`` (the reference stays if kept)."""
        cams = tuple(self.camera(n) for n in names)
        ref = self.reference if self.reference in names else cams[0].name
        return Rig(cameras=cams, fps=self.fps, reference=ref)

    def to_json(self) -> dict:
        return {
            "format": FORMAT,
            "fps": self.fps,
            "reference": self.reference,
            "cameras": [c.to_json() for c in self.cameras],
        }


def _require(obj: dict, key: str, where: str, kind, expected: str):
    if not isinstance(obj, dict):
        raise DataError(f"{where}: expected an object, got {type(obj).__name__}")
    if key not in obj:
        raise DataError(f"{where}: missing required key '{key}'")
    value = obj[key]
    if kind is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value)
    elif kind is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    else:
        ok = isinstance(value, kind)
    if not ok:
        raise DataError(f"{where}: key '{key}' is {value!r}; expected {expected}")
    return value


def camera_from_json(obj: dict, where: str) -> CameraSpec:
    """Parse and validate one camera entry of ``rig.json``."""
    name = _require(obj, "name", where, str, "a string")
    if not _NAME_RE.match(name):
        raise DataError(f"{where}: key 'name' is {name!r}; expected letters, digits, '_', '-' or '.'")
    where = f"{where} (camera '{name}')"
    width = _require(obj, "width", where, int, "a positive integer")
    height = _require(obj, "height", where, int, "a positive integer")
    values = {k: float(_require(obj, k, where, float, "a number")) for k in ("fx", "fy", "cx", "cy")}
    scale = float(obj.get("depth_scale", 0.001))
    if width <= 0 or height <= 0:
        raise DataError(f"{where}: image size {width}x{height}; expected positive width and height")
    if values["fx"] <= 0 or values["fy"] <= 0:
        raise DataError(f"{where}: focal lengths fx={values['fx']}, fy={values['fy']}; expected > 0")
    if not np.isfinite(scale) or scale <= 0:
        raise DataError(f"{where}: key 'depth_scale' is {scale!r}; expected a number > 0")
    raw = _require(obj, "world_from_camera", where, list, "a 4x4 list of numbers (row-major)")
    try:
        pose = np.array(raw, dtype=np.float64)
    except (TypeError, ValueError):
        pose = np.zeros(0)
    if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
        raise DataError(f"{where}: key 'world_from_camera' expected a 4x4 list of numbers (row-major)")
    err = rigidity_error(pose)
    if err > tolerances.RIGID_TOLERANCE:
        raise DataError(
            f"{where}: key 'world_from_camera' is not a rigid transform "
            f"(rotation not orthonormal with det +1 or last row not 0 0 0 1; error {err:.2g})"
        )
    intr = Intrinsics(width=width, height=height, depth_scale=scale, **values)
    return CameraSpec(name=name, intrinsics=intr, world_from_camera=pose)


def rig_from_json(obj: dict, where: str) -> Rig:
    """Parse and validate the contents of a ``rig.json``."""
    fmt = _require(obj, "format", where, str, f"'{FORMAT}'")
    if fmt != FORMAT:
        raise DataError(f"{where}: key 'format' is {fmt!r}; expected '{FORMAT}'")
    fps = float(obj.get("fps", 30.0))
    if not np.isfinite(fps) or fps <= 0:
        raise DataError(f"{where}: key 'fps' is {obj.get('fps')!r}; expected a number > 0")
    cams = _require(obj, "cameras", where, list, "a non-empty list of cameras")
    if not cams:
        raise DataError(f"{where}: key 'cameras' is empty; expected at least one camera")
    cameras = tuple(camera_from_json(c, f"{where}: cameras[{i}]") for i, c in enumerate(cams))
    names = [c.name for c in cameras]
    if len(set(names)) != len(names):
        raise DataError(f"{where}: camera names must be unique, got {names}")
    reference = obj.get("reference", names[0])
    if reference not in names:
        raise DataError(f"{where}: key 'reference' is {reference!r}; expected one of {names}")
    return Rig(cameras=cameras, fps=fps, reference=reference)


def read_rig(path: str | os.PathLike) -> Rig:
    """Read ``rig.json`` (or a recording folder containing it)."""
    path = Path(path)
    if path.is_dir():
        path = path / "rig.json"
    if not path.is_file():
        raise DataError(f"{path}: rig.json not found (a depth-rig/1 recording needs one)")
    try:
        obj = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: not valid JSON: {exc}") from None
    return rig_from_json(obj, str(path))


def write_rig(folder: str | os.PathLike, rig: Rig) -> Path:
    """Write ``folder/rig.json`` atomically."""
    return atomic_write_json(Path(folder) / "rig.json", rig.to_json())


def frame_path(folder: str | os.PathLike, camera: str, index: int) -> Path:
    return Path(folder) / camera / f"{index:0{FRAME_DIGITS}d}.png"


def depth_to_units(depth: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """Metres to the integer units stored on disk (uint16, 0 = no measurement)."""
    depth = np.nan_to_num(np.asarray(depth, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    units = np.round(depth / intr.depth_scale)
    units[(units < 0) | (units > 65535)] = 0
    return units.astype(np.uint16)


def depth_from_units(units: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """Disk units to metres, (h, w) float32; 0 stays 0."""
    return units.astype(np.float32) * np.float32(intr.depth_scale)


class Recording:
    """Read access to a ``depth-rig/1`` recording folder.

    Parameters
    ----------
    folder : path
        The recording folder (holding ``rig.json``).
    """

    def __init__(self, folder: str | os.PathLike):
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise DataError(f"{self.folder}: recording folder not found")
        self.rig = read_rig(self.folder / "rig.json")
        for cam in self.rig.cameras:
            if not (self.folder / cam.name).is_dir():
                raise DataError(f"{self.folder}: camera folder '{cam.name}/' named in rig.json is missing")
        self.n_frames = self._count_frames()

    def _count_frames(self) -> int:
        last = -1
        for cam in self.rig.cameras:
            for p in (self.folder / cam.name).glob("*.png"):
                if p.stem.isdigit():
                    last = max(last, int(p.stem))
        return last + 1

    @property
    def gt_path(self) -> Path:
        return self.folder / "gt.jsonl"

    def depth(self, camera: str, index: int) -> np.ndarray | None:
        """Depth of one camera at one frame in metres, (h, w) float32.

        Returns None when that camera dropped the frame (no file) or the file
        cannot be read (logged as a warning so the run can go on). A frame of
        the wrong size or bit depth is an error: the recording is inconsistent.
        """
        cam = self.rig.camera(camera)
        path = frame_path(self.folder, camera, index)
        if not path.exists():
            return None
        try:
            units = read_depth_png(path)
        except DataError as exc:
            if "not a readable PNG" in str(exc):
                log.warning("%s; frame skipped for camera %s", exc, camera)
                return None
            raise
        shape = (cam.intrinsics.height, cam.intrinsics.width)
        if units.shape != shape:
            raise DataError(
                f"{path}: expected a {shape[1]}x{shape[0]} image as rig.json says for camera "
                f"'{camera}', got {units.shape[1]}x{units.shape[0]}"
            )
        return depth_from_units(units, cam.intrinsics)

    def frame(self, index: int, cameras: list[str] | None = None) -> dict[str, np.ndarray]:
        """Depth of every (or the named) camera at frame ``index``; dropped ones are absent."""
        out = {}
        for name in cameras or self.rig.names:
            d = self.depth(name, index)
            if d is not None:
                out[name] = d
        return out

    def __iter__(self) -> Iterator[tuple[int, dict[str, np.ndarray]]]:
        for i in range(self.n_frames):
            yield i, self.frame(i)

    def __len__(self) -> int:
        return self.n_frames


def write_frame(folder: str | os.PathLike, camera: CameraSpec, index: int, depth: np.ndarray) -> Path:
    """Write one camera's depth (metres) as frame ``index`` of a recording."""
    return write_depth_png(frame_path(folder, camera.name, index), depth_to_units(depth, camera.intrinsics))
