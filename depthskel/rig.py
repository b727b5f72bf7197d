"""Camera rigs and ``depth-rig/1`` recordings (see ``shared/spec/CONVENTIONS.md``).

A recording is a folder with ``rig.json``, one folder of 16-bit depth PNGs per
camera (``<camera>/000000.png`` ...) and an optional ``gt.jsonl``. Frame i of
every camera was captured at the same instant; a missing file is a dropped
frame.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from depthskel import tolerances, validate
from depthskel.camera import Intrinsics, rigidity_error
from depthskel.errors import DataError, bad_value
from depthskel.io import atomic_write_json, read_depth_png, write_depth_png
from depthskel.validate import FRAME_DIGITS, JsonSource

FORMAT = "depth-rig/1"
log = logging.getLogger(__name__)

DEFAULT_MAX_GAP = 30
"""frames: longest run of frames missing from every camera accepted in a recording (1 s at 30 fps); a
longer one is an error (a stray ``cam0/999999.png`` would otherwise mean a million empty frames)."""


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

    def subset(self, names: list[str]) -> Rig:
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


MAX_IMAGE_SIDE = 16384
"""pixels: largest width or height of a camera image accepted in rig.json (depth sensors give at most 1920)."""

MAX_FPS = 1000.0
"""frames per second: highest rig frame rate accepted (depth sensors run at 5-90)."""

PRINCIPAL_POINT_MARGIN = 0.5
"""The principal point may lie outside the image by at most this fraction of its width (cx) or height (cy):
cropped sensors put it off-centre, never farther out."""


def _principal_point(value: float, size: int, where, key: str) -> float:
    lo, hi = -PRINCIPAL_POINT_MARGIN * size, (1.0 + PRINCIPAL_POINT_MARGIN) * size
    if not lo <= value <= hi:
        side = "width" if key == "cx" else "height"
        raise DataError(bad_value(validate.at(where, key), key, value,
                                  f"a principal point inside or near the image: in [{lo:g}, {hi:g}] "
                                  f"(image {side} {size} pixels, margin {PRINCIPAL_POINT_MARGIN:g} of it)"))
    return value


def _pose(obj, where) -> np.ndarray:
    expected = "a 4x4 list of numbers (row-major)"
    rows = validate.items(obj, "world_from_camera", where, length=4, what=expected)
    pose = np.zeros((4, 4))
    for r, row in enumerate(rows):
        row = validate.check_items(row, where, f"world_from_camera[{r}]", length=4, what="a list of 4 numbers")
        for c, v in enumerate(row):
            pose[r, c] = validate.check_number(v, where, f"world_from_camera[{r}][{c}]")
    err = rigidity_error(pose)
    if not err <= tolerances.RIGID_TOLERANCE:
        raise DataError(
            f"{validate.at(where, 'world_from_camera')}: key 'world_from_camera' is not a rigid transform "
            f"(rotation not orthonormal with det +1 or last row not 0 0 0 1; error {err:.2g})"
        )
    return pose


def camera_from_json(obj: dict, where) -> CameraSpec:
    """Parse and validate one camera entry of ``rig.json``.

    Parameters
    ----------
    obj : dict, the camera's JSON object
    where : str or depthskel.validate.JsonSource
        Where it came from (file, line and path, for messages).
    """
    validate.table(obj, where, "a camera object")
    name = validate.check_name(validate.string(obj, "name", where), where)
    if isinstance(where, validate.JsonSource):
        where = JsonSource(where.file, where.text, where.path, f"{where.label} (camera '{name}')", where._lines)
    else:
        where = f"{where} (camera '{name}')"
    width = validate.integer(obj, "width", where, ge=1, le=MAX_IMAGE_SIDE)
    height = validate.integer(obj, "height", where, ge=1, le=MAX_IMAGE_SIDE)
    fx = validate.number(obj, "fx", where, gt=0)
    fy = validate.number(obj, "fy", where, gt=0)
    cx = _principal_point(validate.number(obj, "cx", where), width, where, "cx")
    cy = _principal_point(validate.number(obj, "cy", where), height, where, "cy")
    scale = validate.number(obj, "depth_scale", where, default=0.001, gt=0, le=1.0)
    pose = _pose(obj, where)
    intr = Intrinsics(width=width, height=height, fx=fx, fy=fy, cx=cx, cy=cy, depth_scale=scale)
    return CameraSpec(name=name, intrinsics=intr, world_from_camera=pose)


def rig_from_json(obj: dict, where) -> Rig:
    """Parse and validate the contents of a ``rig.json``.

    Every field's type and range is checked (unknown keys are ignored, as
    the spec says); errors name the file, the line when known, and the key.

    Parameters
    ----------
    obj : the parsed JSON document
    where : str or depthskel.validate.JsonSource
    """
    validate.table(obj, where, "a rig.json object")
    fmt = validate.string(obj, "format", where)
    if fmt != FORMAT:
        raise DataError(bad_value(validate.at(where, "format"), "format", fmt, f"'{FORMAT}'"))
    fps = validate.number(obj, "fps", where, default=30.0, gt=0, le=MAX_FPS)
    cams = validate.items(obj, "cameras", where, min_length=1, what="a non-empty list of cameras")
    child = where.child if isinstance(where, validate.JsonSource) else None
    cameras = tuple(
        camera_from_json(c, child("cameras").child(i, f" cameras[{i}]") if child else f"{where}: cameras[{i}]")
        for i, c in enumerate(cams)
    )
    names = [c.name for c in cameras]
    if len(set(names)) != len(names):
        raise DataError(bad_value(validate.at(where, "cameras"), "cameras", names, "unique camera names"))
    reference = validate.string(obj, "reference", where, default=names[0], choices=names)
    return Rig(cameras=cameras, fps=fps, reference=reference)


def read_rig(path: str | os.PathLike) -> Rig:
    """Read ``rig.json`` (or a recording folder containing it)."""
    path = Path(path)
    if path.is_dir():
        path = path / "rig.json"
    if not path.is_file():
        raise DataError(f"{path}: rig.json not found (a depth-rig/1 recording needs one)")
    text = validate.read_text(path, "rig.json")
    obj = validate.parse_json(text, str(path))
    return rig_from_json(obj, JsonSource(str(path), text))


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


def metres_from_units(units: np.ndarray, depth_scale: float) -> np.ndarray:
    """Disk units to metres, float32, correctly rounded; 0 stays 0.

    The product is taken in float64 and rounded once, so the same depth
    stored in other units (a TUM file's 5000 per metre against millimetres)
    gives the same float32 metres.

    Examples
    --------
    >>> mm = np.array([1234], np.uint16)
    >>> bool(metres_from_units(mm, 0.001)[0] == metres_from_units(mm * 5, 0.0002)[0])
    True
    """
    return (np.asarray(units, dtype=np.float64) * float(depth_scale)).astype(np.float32)


def depth_from_units(units: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """Disk units to metres, (h, w) float32; 0 stays 0 (:func:`metres_from_units` with the camera's scale)."""
    return metres_from_units(units, intr.depth_scale)


class Recording:
    """Read access to a ``depth-rig/1`` recording folder, checked when opened.

    Opening reads ``rig.json`` (every field typed and ranged), lists every
    camera's frame files (names must be frame numbers), checks that no more
    than ``max_gap`` frames in a row are missing from every camera, and reads
    the PNG header of every frame file to be used: a frame of the wrong size,
    bit depth or channel count is an error here, before any output is
    written. A file whose header cannot be read at all is an unreadable
    frame: skipped with a warning and counted, like a file whose image data
    turns out unreadable when the frame is read, and like a dropped frame (no
    file), counted per camera (:meth:`frame_counts`).

    Parameters
    ----------
    folder : path
        The recording folder (holding ``rig.json``).
    cameras : list of str, optional
        Cameras whose frame headers are checked and whose frames are read (default: all of the rig).
    max_gap : int >= 0
        Longest run of frames missing from every camera accepted (:data:`DEFAULT_MAX_GAP`).
    frames : int, optional
        Check the headers of the first this many frames only (a run that stops early).

    Attributes
    ----------
    rig : Rig
    cameras : list of str
    n_frames : int, frames 0 .. n_frames - 1 (the last frame any camera has, plus one)
    unreadable : dict of camera name to set of int, frames whose file could not be read
    """

    def __init__(self, folder: str | os.PathLike, cameras: list[str] | None = None,
                 max_gap: int = DEFAULT_MAX_GAP, frames: int | None = None):
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise DataError(f"{self.folder}: recording folder not found")
        self.rig = read_rig(self.folder / "rig.json")
        self.cameras = [self.rig.camera(n).name for n in (cameras or self.rig.names)]
        for cam in self.rig.cameras:
            if not (self.folder / cam.name).is_dir():
                raise DataError(f"{self.folder}: camera folder '{cam.name}/' named in rig.json is missing")
        # every camera's listing: the recording's length and gaps do not depend on the cameras used
        self._files = {name: validate.list_frames(self.folder / name) for name in self.rig.names}
        present = set().union(*(f.keys() for f in self._files.values()))
        if not present:
            raise DataError(f"{self.folder}: recording has no frame files (expected "
                            f"{self.rig.names[0]}/{0:0{FRAME_DIGITS}d}.png ...)")
        validate.check_gaps(present, self._file_of, max_gap)
        self.n_frames = max(present) + 1
        self.unreadable: dict[str, set[int]] = {name: set() for name in self.cameras}
        self._check_headers(self.n_frames if frames is None else min(self.n_frames, frames))

    def _file_of(self, index: int) -> Path:
        for name in self.rig.names:
            if index in self._files[name]:
                return self._files[name][index]
        return frame_path(self.folder, self.cameras[0], index)

    def _check_headers(self, n: int) -> None:
        """Read the header of every frame file below ``n``: format errors raise, unreadable files are counted."""
        for name in self.cameras:
            cam = self.rig.camera(name)
            shape = (cam.intrinsics.height, cam.intrinsics.width)
            context = f" as rig.json says for camera '{name}'"
            first = None
            for index, path in self._files[name].items():
                if index >= n:
                    break
                try:
                    header = validate.read_png_header(path)
                except validate.PngHeaderError as exc:
                    self.unreadable[name].add(index)
                    first = first or str(exc)
                    continue
                validate.check_depth_header(header, shape, str(path), context)
            if self.unreadable[name]:
                log.warning("camera %s: %d frame file(s) unreadable, skipped (first: %s)",
                            name, len(self.unreadable[name]), first)
        readable = sum(1 for name in self.cameras for i in self._files[name] if i < n) \
            - sum(len(u) for u in self.unreadable.values())
        if n > 0 and readable == 0:
            raise DataError(f"{self.folder}: no frame file of cameras {', '.join(self.cameras)} is readable")

    @property
    def gt_path(self) -> Path:
        return self.folder / "gt.jsonl"

    def frame_counts(self, n: int | None = None) -> dict[str, dict[str, int]]:
        """Per camera, of frames 0 .. n - 1 (default all): ``dropped`` (no file) and ``unreadable``."""
        n = self.n_frames if n is None else n
        return {name: {"dropped": n - sum(1 for i in self._files[name] if i < n),
                       "unreadable": sum(1 for i in self.unreadable[name] if i < n)}
                for name in self.cameras}

    def frame_report(self, n: int | None = None) -> str:
        """One phrase for a summary: ``dropped frames cam0 0, cam1 2; unreadable cam0 0, cam1 1``."""
        counts = self.frame_counts(n)
        return ("dropped frames " + ", ".join(f"{c} {v['dropped']}" for c, v in counts.items())
                + "; unreadable " + ", ".join(f"{c} {v['unreadable']}" for c, v in counts.items()))

    def depth(self, camera: str, index: int) -> np.ndarray | None:
        """Depth of one camera at one frame in metres, (h, w) float32.

        Returns None when that camera dropped the frame (no file) or the file
        cannot be read (logged as a warning and counted, so the run can go
        on). A frame of the wrong size or bit depth is an error: the
        recording is inconsistent (found when the recording is opened).
        """
        cam = self.rig.camera(camera)
        bad = self.unreadable.setdefault(camera, set())
        if index in bad:
            return None
        files = self._files.get(camera)
        path = files.get(index) if files is not None else frame_path(self.folder, camera, index)
        if path is None or not path.exists():
            return None
        shape = (cam.intrinsics.height, cam.intrinsics.width)
        try:
            units = read_depth_png(path, shape)
        except DataError as exc:
            if "not a readable PNG" in str(exc):
                bad.add(index)
                log.warning("%s; frame skipped for camera %s", exc, camera)
                return None
            raise
        return depth_from_units(units, cam.intrinsics)

    def frame(self, index: int, cameras: list[str] | None = None) -> dict[str, np.ndarray]:
        """Depth of every (or the named) camera at frame ``index``; dropped ones are absent."""
        out = {}
        for name in cameras or self.cameras:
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
