"""Safe file writing and 16-bit depth PNGs.

Everything the project writes goes through a temporary name in the target
folder and an atomic rename, so an interrupted job never leaves a half-written
file under its final name.
"""

from __future__ import annotations

import io
import json
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from depthskel.errors import DataError

FIXED_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
"""Timestamp of every entry of an ``.npz`` written here (the earliest zip
allows), so the file's bytes depend only on the arrays, not on when."""


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _atomic_write(path: str | os.PathLike, write) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        # mkstemp makes the file 0600; give it the mode a plain open() would.
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file and a rename."""
    return _atomic_write(path, lambda fh: fh.write(data))


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike, obj, indent: int | None = 2) -> Path:
    """Write ``obj`` as JSON to ``path`` atomically."""
    return atomic_write_text(path, json.dumps(obj, indent=indent, sort_keys=False) + "\n")


def npz_bytes(arrays: dict[str, np.ndarray], compress_level: int = 1) -> bytes:
    """The bytes of an ``.npz`` file that depend only on the arrays.

    ``np.savez_compressed`` stamps every zip entry with the current time;
    here every entry gets :data:`FIXED_ZIP_DATE` and fixed attributes, so the
    same arrays always give the same bytes (deterministic datasets).

    Parameters
    ----------
    arrays : dict of str to ndarray
        No object arrays (the file is read with ``allow_pickle=False``).
    compress_level : int, 0..9
        zlib level; 0 stores uncompressed.
    """
    buf = io.BytesIO()
    method = zipfile.ZIP_DEFLATED if compress_level > 0 else zipfile.ZIP_STORED
    with zipfile.ZipFile(buf, "w", compression=method) as zf:
        for name, array in arrays.items():
            member = io.BytesIO()
            np.lib.format.write_array(member, np.ascontiguousarray(array), allow_pickle=False)
            info = zipfile.ZipInfo(name + ".npy", date_time=FIXED_ZIP_DATE)
            info.compress_type = method
            info.external_attr = 0o644 << 16
            info.create_system = 3  # unix, whatever the host
            zf.writestr(info, member.getvalue(), compresslevel=compress_level if compress_level > 0 else None)
    return buf.getvalue()


def atomic_savez(path: str | os.PathLike, compress_level: int = 1, **arrays) -> Path:
    """Write arrays to an ``.npz`` file atomically and deterministically."""
    return atomic_write_bytes(path, npz_bytes(arrays, compress_level))


def check_writable_dir(path: str | os.PathLike, what: str = "output folder") -> Path:
    """Create ``path`` if needed and make sure files can be written in it."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=path, prefix=".write-test-", delete=True)
        probe.close()
    except OSError as exc:
        raise DataError(f"{path}: {what} is not writable ({exc.strerror or exc})") from None
    return path


def write_depth_png(path: str | os.PathLike, depth_units: np.ndarray) -> Path:
    """Write a 16-bit single-channel PNG atomically.

    Parameters
    ----------
    depth_units : (h, w) uint16
        Depth divided by the camera's depth_scale; 0 = no measurement.
    """
    import cv2

    depth_units = np.asarray(depth_units)
    if depth_units.ndim != 2 or depth_units.dtype != np.uint16:
        raise ValueError(
            f"depth_units: expected (h, w) uint16, got {depth_units.shape} {depth_units.dtype}"
        )
    ok, buf = cv2.imencode(".png", depth_units)
    if not ok:
        raise DataError(f"{path}: PNG encoding failed")
    return atomic_write_bytes(path, buf.tobytes())


def read_depth_png(path: str | os.PathLike, shape: tuple[int, int] | None = None) -> np.ndarray:
    """Read a 16-bit single-channel depth PNG.

    Parameters
    ----------
    path : path
    shape : (height, width), optional
        Required image size.

    Returns
    -------
    (h, w) uint16

    Raises
    ------
    DataError
        Unreadable file, not 16-bit single channel, or the wrong size.
    """
    import cv2

    from depthskel.png import decode_gray16

    with open(path, "rb") as fh:
        data = fh.read()
    # the spec's frames by the fast path (ISA-L inflate), any other PNG by OpenCV
    image = decode_gray16(data, str(path)) if data else None
    if image is None and data:
        image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise DataError(f"{path}: not a readable PNG image")
    if image.ndim != 2 or image.dtype != np.uint16:
        kind = f"{image.dtype} with {1 if image.ndim == 2 else image.shape[2]} channel(s)"
        raise DataError(f"{path}: expected a 16-bit single-channel depth PNG, got {kind}")
    if shape is not None and image.shape != tuple(shape):
        raise DataError(
            f"{path}: expected a {shape[1]}x{shape[0]} image (width x height), "
            f"got {image.shape[1]}x{image.shape[0]}"
        )
    return image
