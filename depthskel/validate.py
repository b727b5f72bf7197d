"""The one validation layer for what the tools read: text, JSON fields, names, PNG headers, frame listings.

Every reader of the project (``rig.json``, ``skeletons/1`` files, TOML
configs, dataset manifests, BVH files, depth frames) goes through these
helpers, so that a bad input gives the project's own error type
(:class:`~depthskel.errors.DataError` or :class:`~depthskel.errors.ConfigError`)
with one wording: the file (and line, when there are lines), the key, the
value and what was expected (:func:`depthskel.errors.bad_value`).

- :func:`read_text`: a file's bytes as UTF-8 text, or an error naming the
  line of the first byte that is not UTF-8 (binary files included);
- :func:`parse_json`: JSON text to Python objects, rejecting ``NaN`` and
  ``Infinity`` (not JSON) and nesting too deep for the parser;
- :func:`number`, :func:`integer`, :func:`string`, :func:`items`,
  :func:`table`: one typed field of a JSON object, with its range;
- :func:`check_name`: a name used as a folder name (cameras): path-safe;
- :func:`parse_png_header` / :func:`read_png_header`: size, bit depth and
  channels of a PNG from its first 33 bytes (the IHDR chunk);
- :func:`list_frames`: the frame files of a camera folder, by frame number.
"""

from __future__ import annotations

import json
import math
import os
import re
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from depthskel.errors import DataError, bad_value

MISSING = object()
"""Default of the field readers: the key is required."""

NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")
"""Path-safe names (camera folders): letters, digits, '_', '-', '.', not starting with '.' or '-'
(so neither '.', '..' nor hidden or option-like names)."""

MAX_NAME_LENGTH = 64
"""Longest camera name (a folder name; file systems allow 255 bytes)."""


# ---------------------------------------------------------------------------
# Text and JSON
# ---------------------------------------------------------------------------


def decode_text(data: bytes, where: str, what: str, error=DataError) -> str:
    """UTF-8 ``data`` as text (a leading byte-order mark is dropped).

    Raises ``error`` naming ``where``, the line and the offset of the first
    byte that is not UTF-8, or of the first NUL byte (binary files).
    """
    nul = data.find(b"\x00")
    if nul >= 0:
        line = data[:nul].count(b"\n") + 1
        raise error(f"{where}:{line}: a binary file (NUL byte at offset {nul}); expected {what} as UTF-8 text")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise error(
            f"{where}:{line}: byte 0x{data[exc.start]:02x} at offset {exc.start} is not UTF-8; "
            f"expected {what} as UTF-8 text"
        ) from None


def read_text(path: str | os.PathLike, what: str, error=DataError) -> str:
    """The UTF-8 text of a file, or ``error`` naming the file (not found, unreadable, not UTF-8)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise error(f"{path}: {what} not found") from None
    except IsADirectoryError:
        raise error(f"{path}: is a folder; expected {what}") from None
    except OSError as exc:
        raise error(f"{path}: cannot read {what} ({exc.strerror or exc})") from None
    return decode_text(data, str(path), what, error)


def _reject_constant(name: str):
    raise ValueError(f"{name} is not a JSON number")


def parse_json(text: str, where: str, error=DataError) -> Any:
    """JSON text to Python objects; ``error`` naming ``where`` for anything that is not JSON.

    ``NaN`` and ``Infinity`` (not JSON) are rejected, and so is nesting too deep for the parser.
    """
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise error(f"{where}: not valid JSON: {exc.msg} (line {exc.lineno}, column {exc.colno})") from None
    except RecursionError:
        raise error(f"{where}: not valid JSON: nested too deeply to be read") from None
    except ValueError as exc:  # NaN/Infinity, integers of more than 4300 digits
        raise error(f"{where}: not valid JSON: {exc}") from None


# ---------------------------------------------------------------------------
# Typed fields of JSON objects
# ---------------------------------------------------------------------------


def table(value, where: str, what: str = "an object") -> dict:
    """``value`` if it is a JSON object, else a DataError naming ``where``."""
    if not isinstance(value, dict):
        raise DataError(f"{where}: expected {what}, got {_kind(value)}")
    return value


def _kind(value) -> str:
    return {dict: "an object", list: "a list", str: "a string", bool: "a boolean", type(None): "null"}.get(
        type(value), "a number" if isinstance(value, (int, float)) else type(value).__name__
    )


def _get(obj, key: str, where: str, default):
    table(obj, where)
    if key not in obj:
        if default is MISSING:
            raise DataError(f"{where}: missing required key '{key}'")
        return MISSING
    return obj[key]


def _range_text(kind: str, gt=None, ge=None, lt=None, le=None) -> str:
    parts = [kind]
    if gt is not None:
        parts.append(f"> {gt:g}")
    if ge is not None:
        parts.append(f">= {ge:g}")
    if lt is not None:
        parts.append(f"< {lt:g}")
    if le is not None:
        parts.append(f"<= {le:g}")
    return " ".join(parts[:1] + [" and ".join(parts[1:])]) if len(parts) > 1 else kind


def check_number(value, where: str, key: str, *, gt=None, ge=None, lt=None, le=None, kind="a number") -> float:
    """``value`` as a float if it is a finite JSON number within the bounds, else DataError."""
    expected = _range_text(kind, gt, ge, lt, le)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise DataError(bad_value(at(where, key), key, value, expected))
    try:
        v = float(value)
    except OverflowError:  # an integer beyond the float range
        raise DataError(bad_value(at(where, key), key, value, expected)) from None
    if not math.isfinite(v) or (gt is not None and not v > gt) or (ge is not None and not v >= ge) \
            or (lt is not None and not v < lt) or (le is not None and not v <= le):
        raise DataError(bad_value(at(where, key), key, value, expected))
    return v


def number(obj, key: str, where: str, *, default=MISSING, gt=None, ge=None, lt=None, le=None) -> float:
    """The finite number ``obj[key]`` (float) within the bounds; ``default`` when the key is absent."""
    value = _get(obj, key, where, default)
    if value is MISSING:
        return default
    return check_number(value, where, key, gt=gt, ge=ge, lt=lt, le=le)


def check_integer(value, where: str, key: str, *, ge=None, le=None) -> int:
    """``value`` as an int if it is an integer (an integral float like 2.0 included), else DataError.

    2.7 is an error, not 2: a frame number or an id is never rounded.
    """
    expected = _range_text("an integer", ge=ge, le=le)
    if isinstance(value, bool):
        raise DataError(bad_value(at(where, key), key, value, expected))
    if isinstance(value, float):
        if not (math.isfinite(value) and value.is_integer()):
            raise DataError(bad_value(at(where, key), key, value, expected))
        value = int(value)
    if not isinstance(value, int) or (ge is not None and value < ge) or (le is not None and value > le):
        raise DataError(bad_value(at(where, key), key, value, expected))
    return value


def integer(obj, key: str, where: str, *, default=MISSING, ge=None, le=None) -> int:
    """The integer ``obj[key]`` within the bounds; ``default`` when the key is absent."""
    value = _get(obj, key, where, default)
    if value is MISSING:
        return default
    return check_integer(value, where, key, ge=ge, le=le)


def string(obj, key: str, where: str, *, default=MISSING, choices=None) -> str:
    """The string ``obj[key]`` (one of ``choices`` if given); ``default`` when the key is absent."""
    value = _get(obj, key, where, default)
    if value is MISSING:
        return default
    if not isinstance(value, str) or (choices is not None and value not in choices):
        expected = "one of " + ", ".join(repr(c) for c in choices) if choices is not None else "a string"
        raise DataError(bad_value(at(where, key), key, value, expected))
    return value


def items(obj, key: str, where: str, *, default=MISSING, length: int | None = None, min_length: int = 0,
          what: str = "a list") -> list:
    """The list ``obj[key]`` (of ``length`` items, or at least ``min_length``); ``default`` when absent."""
    value = _get(obj, key, where, default)
    if value is MISSING:
        return default
    return check_items(value, where, key, length=length, min_length=min_length, what=what)


def check_items(value, where: str, key: str, *, length: int | None = None, min_length: int = 0,
                what: str = "a list") -> list:
    """``value`` if it is a list of the right length, else DataError."""
    if not isinstance(value, list) or (length is not None and len(value) != length) or len(value) < min_length:
        raise DataError(bad_value(at(where, key), key, value, what))
    return value


def check_name(name, where: str, key: str = "name") -> str:
    """``name`` if it is safe as a folder name (:data:`NAME_RE`), else DataError.

    '.' and '..' would make the frames be read from the recording folder or
    its parent; '/' would reach into other folders.
    """
    if not isinstance(name, str) or not NAME_RE.match(name) or len(name) > MAX_NAME_LENGTH:
        raise DataError(bad_value(
            at(where, key), key, name, f"a folder name of at most {MAX_NAME_LENGTH} letters, digits, '_', '-' or '.', "
            "not starting with '.' or '-' (so not '.' or '..')"))
    return name


# ---------------------------------------------------------------------------
# PNG headers
# ---------------------------------------------------------------------------

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PNG_HEADER_BYTES = 33
"""Signature (8) + IHDR chunk: length (4), type (4), data (13), CRC (4)."""

PNG_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}
"""Channels of each PNG colour type (0 grey, 2 RGB, 3 palette, 4 grey + alpha, 6 RGBA)."""

PNG_BIT_DEPTHS = {0: (1, 2, 4, 8, 16), 2: (8, 16), 3: (1, 2, 4, 8), 4: (8, 16), 6: (8, 16)}
"""Bit depths the PNG standard allows for each colour type."""

PNG_MAX_SIDE = 2**31 - 1
"""Largest width or height the PNG standard allows."""


@dataclass(frozen=True)
class PngHeader:
    """What the IHDR chunk of a PNG says.

    Attributes
    ----------
    width, height : int, pixels
    bit_depth : int, bits per channel
    color_type : int, PNG colour type (0 grey, 2 RGB, 3 palette, 4 grey + alpha, 6 RGBA)
    """

    width: int
    height: int
    bit_depth: int
    color_type: int

    @property
    def channels(self) -> int:
        return PNG_CHANNELS[self.color_type]

    @property
    def is_depth(self) -> bool:
        """16-bit, one grey channel: a depth frame of ``depth-rig/1``."""
        return self.bit_depth == 16 and self.color_type == 0

    def describe(self) -> str:
        kind = "palette" if self.color_type == 3 else f"{self.channels} channel(s)"
        return f"a {self.width}x{self.height} {self.bit_depth}-bit PNG with {kind}"


class PngHeaderError(DataError):
    """The first bytes of a file are not a PNG signature and a well-formed IHDR chunk."""


def parse_png_header(data: bytes, where: str) -> PngHeader:
    """The :class:`PngHeader` of a PNG file's first :data:`PNG_HEADER_BYTES` bytes.

    Raises
    ------
    PngHeaderError
        Too short, not a PNG signature, no IHDR chunk first, a CRC mismatch,
        or values the PNG standard does not allow.
    """
    if len(data) < PNG_HEADER_BYTES:
        raise PngHeaderError(f"{where}: not a readable PNG image ({len(data)} bytes; a PNG header has "
                             f"{PNG_HEADER_BYTES})")
    if data[:8] != PNG_SIGNATURE:
        raise PngHeaderError(f"{where}: not a readable PNG image (no PNG signature)")
    length, kind = struct.unpack(">I4s", data[8:16])
    if kind != b"IHDR" or length != 13:
        raise PngHeaderError(f"{where}: not a readable PNG image (the first chunk is not a 13-byte IHDR)")
    body = data[16:29]
    (crc,) = struct.unpack(">I", data[29:33])
    if zlib.crc32(kind + body) != crc:
        raise PngHeaderError(f"{where}: not a readable PNG image (IHDR checksum mismatch)")
    width, height, bit_depth, color_type, compression, filt, interlace = struct.unpack(">IIBBBBB", body)
    if not (0 < width <= PNG_MAX_SIDE and 0 < height <= PNG_MAX_SIDE) or color_type not in PNG_BIT_DEPTHS \
            or bit_depth not in PNG_BIT_DEPTHS[color_type] or compression != 0 or filt != 0 or interlace > 1:
        raise PngHeaderError(f"{where}: not a readable PNG image (IHDR values outside the PNG standard)")
    return PngHeader(width=width, height=height, bit_depth=bit_depth, color_type=color_type)


def read_png_header(path: str | os.PathLike) -> PngHeader:
    """The :class:`PngHeader` of a PNG file, reading only its first bytes."""
    try:
        with open(path, "rb") as fh:
            data = fh.read(PNG_HEADER_BYTES)
    except OSError as exc:
        raise PngHeaderError(f"{path}: not a readable PNG image ({exc.strerror or exc})") from None
    return parse_png_header(data, str(path))


def check_depth_header(header: PngHeader, shape: tuple[int, int], where: str, context: str = "") -> None:
    """DataError unless ``header`` is a 16-bit single-channel PNG of ``shape`` (h, w)."""
    if not header.is_depth:
        raise DataError(f"{where}: expected a 16-bit single-channel depth PNG, got {header.describe()}")
    if (header.height, header.width) != tuple(shape):
        raise DataError(f"{where}: expected a {shape[1]}x{shape[0]} image{context}, "
                        f"got {header.width}x{header.height}")


# ---------------------------------------------------------------------------
# Frame files
# ---------------------------------------------------------------------------

FRAME_DIGITS = 6
"""Digits of a frame file's name (``000012.png``), zero-padded."""

_FRAME_RE = re.compile(r"^\d+\.png$")


def list_frames(folder: str | os.PathLike) -> dict[int, Path]:
    """The frame files of one camera folder: frame number -> path, in order.

    Hidden files (``.tmp`` files of a writer) and files not ending in
    ``.png`` are ignored; a ``.png`` whose name is not a zero-padded frame
    number (``000012.png``) is an error naming it, as it would otherwise be
    silently skipped or counted as the wrong frame.
    """
    folder = Path(folder)
    frames: dict[int, Path] = {}
    try:
        entries = sorted(os.scandir(folder), key=lambda e: e.name)
    except OSError as exc:
        raise DataError(f"{folder}: cannot list the frame folder ({exc.strerror or exc})") from None
    for entry in entries:
        name = entry.name
        if name.startswith(".") or not name.lower().endswith(".png"):
            continue
        stem = name[:-4]
        if not _FRAME_RE.match(name) or f"{int(stem):0{FRAME_DIGITS}d}" != stem:
            raise DataError(f"{folder / name}: not a frame file name; expected the frame number with "
                            f"{FRAME_DIGITS} digits ({0:0{FRAME_DIGITS}d}.png, {12:0{FRAME_DIGITS}d}.png, ...)")
        frames[int(stem)] = folder / name
    return frames


def check_gaps(indices, where_of, max_gap: int) -> None:
    """DataError if more than ``max_gap`` frames in a row are missing before a frame.

    Parameters
    ----------
    indices : iterable of int
        Frame numbers present (in any camera).
    where_of : callable int -> str
        The file that names a frame (for the message).
    max_gap : int >= 0
    """
    prev = -1
    for i in sorted(indices):
        gap = i - prev - 1
        if gap > max_gap:
            before = f"frame {prev}" if prev >= 0 else "the start of the recording"
            raise DataError(
                f"{where_of(i)}: frame {i} comes {gap} frames after {before}, with no camera's frame between; "
                f"expected gaps of at most {max_gap} frames (max_frame_gap): a stray or misnamed file, or a "
                "broken recording")
        prev = i


# ---------------------------------------------------------------------------
# Line numbers of JSON keys
# ---------------------------------------------------------------------------

_JSON_TOKEN = re.compile(r'"(?:[^"\\]|\\.)*"|[{}\[\]:,]|[^\s{}\[\]:,"]+', re.S)


def json_lines(text: str) -> dict[tuple, int]:
    """Line (1-based) where each value of a JSON document starts, by its path of keys and indices.

    >>> json_lines('{"a": [1,\\n 2]}')[("a", 1)]
    2

    Meant for text that :func:`parse_json` accepted; on anything else it
    returns the lines found so far.
    """
    lines: dict[tuple, int] = {}
    stack: list[list] = []  # [container, key or index, expecting a key]
    line, last = 1, 0
    try:
        for m in _JSON_TOKEN.finditer(text):
            line += text.count("\n", last, m.start())
            last = m.start()
            tok = m.group()
            top = stack[-1] if stack else None
            if tok in ",:":
                if tok == "," and top is not None:
                    if top[0] == "[":
                        top[1] += 1
                    else:
                        top[2] = True
                continue
            if tok in "}]":
                stack.pop()
                continue
            if top is not None and top[0] == "{" and top[2]:
                top[1], top[2] = json.loads(tok), False  # a key
                continue
            path = tuple(entry[1] for entry in stack)
            lines.setdefault(path, line)
            if tok in "{[":
                stack.append([tok, 0 if tok == "[" else None, tok == "{"])
    except (IndexError, ValueError):
        pass
    return lines


class JsonSource:
    """Where a JSON value came from, for messages: the file, the value's path in it, its line.

    ``str(source)`` is ``file:line`` of the value (plus a label such as
    `` cameras[1] (camera 'cam1')``); :meth:`at` gives the line of one of its
    keys. The field readers of this module call :meth:`at` when a message
    needs it, so the lines are only worked out for an error.

    Parameters
    ----------
    file : str
    text : str, optional
        The document's text (no line numbers without it).
    path : tuple of str and int
        Keys and indices from the document's root to the value.
    label : str
        Said after ``file:line`` (which part of the file this is).
    """

    def __init__(self, file: str, text: str | None = None, path: tuple = (), label: str = "", _lines=None):
        self.file, self.text, self.path, self.label = file, text, path, label
        self._lines = _lines if _lines is not None else {}

    def child(self, key, label: str | None = None) -> JsonSource:
        return JsonSource(self.file, self.text, self.path + (key,), self.label if label is None else label,
                          self._lines)

    def line(self, key=None) -> int | None:
        if self.text is None:
            return None
        if "map" not in self._lines:
            self._lines["map"] = json_lines(self.text)
        lines = self._lines["map"]
        return lines.get(self.path + (key,)) if key is not None and self.path + (key,) in lines \
            else lines.get(self.path)

    def at(self, key=None) -> str:
        line = self.line(key)
        return f"{self.file}{'' if line is None else f':{line}'}{self.label}"

    def __str__(self) -> str:
        return self.at()


def at(where, key=None) -> str:
    """``where.at(key)`` for a :class:`JsonSource`, else ``str(where)``."""
    return where.at(key) if isinstance(where, JsonSource) else str(where)
