"""TUM RGB-D style folders: one folder per camera.

A folder holds ``depth.txt`` (lines ``timestamp filename``, ``#`` comments)
or a ``depth/`` folder (or is one) of 16-bit PNGs named by their timestamp
in seconds (``1305031102.160407.png``). Depth is 5000 units per metre
(TUM RGB-D's convention); the units are copied unchanged with
``depth_scale`` 0.0002. The folders carry no intrinsics or poses: give them
with ``--calibration`` (the camera's name is its folder's name); without one
the dataset's recommended defaults for its depth images (fx = fy = 525,
cx = 319.5, cy = 239.5) are used, with a warning.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from decimal import Decimal, InvalidOperation
from pathlib import Path

import numpy as np

from depthskel.camera import Intrinsics
from depthskel.errors import DataError
from depthskel.io import read_depth_png
from runtime.formats.importing import ImportConfig, SourceCamera, Warnings

TUM_DEPTH_SCALE = 1.0 / 5000.0
"""metres per unit of TUM RGB-D depth PNGs (5000 per metre)."""
TUM_DEFAULT = Intrinsics(width=640, height=480, fx=525.0, fy=525.0, cx=319.5, cy=239.5, depth_scale=TUM_DEPTH_SCALE)
"""The intrinsics TUM RGB-D recommends for its (factory-registered) depth images."""
_NAME_BAD = re.compile(r"[^A-Za-z0-9_.-]+")


def seconds_to_ns(text: str, where: str) -> int:
    """A decimal timestamp in seconds to integer nanoseconds (exactly, no float rounding)."""
    try:
        value = Decimal(text)
    except InvalidOperation:
        raise DataError(f"{where}: timestamp {text!r}; expected seconds such as 1305031102.160407") from None
    if not value.is_finite() or value < 0:
        raise DataError(f"{where}: timestamp {text!r}; expected seconds >= 0")
    return int(value * 1_000_000_000)


def list_depth_frames(folder: Path) -> list[tuple[int, Path]]:
    """(timestamp ns, PNG path) of a TUM camera folder, in file order."""
    if not folder.is_dir():
        raise DataError(f"{folder}: TUM folder not found")
    listing = folder / "depth.txt"
    out = []
    if listing.is_file():
        for lineno, line in enumerate(listing.read_text().splitlines(), 1):
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            parts = line.split()
            where = f"{listing}:{lineno}"
            if len(parts) != 2:
                raise DataError(f"{where}: line {line!r}; expected 'timestamp filename'")
            path = folder / parts[1]
            if not path.is_file():
                raise DataError(f"{where}: depth image '{parts[1]}' not found")
            out.append((seconds_to_ns(parts[0], where), path))
    else:
        images = folder / "depth" if (folder / "depth").is_dir() else folder
        for path in sorted(images.glob("*.png")):
            out.append((seconds_to_ns(path.stem, str(path)), path))
        out.sort(key=lambda x: x[0])
    if not out:
        raise DataError(f"{folder}: no depth images (expected depth.txt, or depth/ with PNGs named by timestamp)")
    return out


class TumSource:
    """Depth cameras of TUM RGB-D style folders (see the module doc)."""

    def __init__(self, config: ImportConfig):
        self.warnings = Warnings()
        self.frames: dict[str, list[tuple[int, Path]]] = {}
        self.cameras: list[SourceCamera] = []
        for k, src in enumerate(config.sources):
            folder = Path(src)
            frames = list_depth_frames(folder)
            base = _NAME_BAD.sub("_", folder.resolve().name).strip("_") or f"cam{k}"
            name = base if base not in self.frames else f"{base}_{k}"
            first = read_depth_png(frames[0][1])
            h, w = first.shape
            intr = Intrinsics(width=w, height=h, fx=TUM_DEFAULT.fx, fy=TUM_DEFAULT.fy,
                              cx=(w - 1) / 2.0, cy=(h - 1) / 2.0, depth_scale=TUM_DEPTH_SCALE)
            self.frames[name] = frames
            self.cameras.append(SourceCamera(name, intr, None, str(folder), detail="png 5000/m",
                                             intrinsics_known=False))
        self.n_images = sum(len(f) for f in self.frames.values())

    def images(self) -> Iterator[tuple[str, int, np.ndarray]]:
        for name, frames in self.frames.items():
            for stamp, path in frames:
                yield name, stamp, read_depth_png(path)
