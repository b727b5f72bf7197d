"""The ``depthskel-net/1`` messages between nodes and master (see docs/NETWORK.md).

A message is a ZeroMQ multipart message: part 0 is a UTF-8 JSON object (the
header), parts 1.. are array buffers that the header describes (dtype,
shape, codec), little-endian, each optionally byte-shuffled and
zlib-compressed. Nothing is ever unpickled: a receiver parses JSON and
copies bytes into arrays of whitelisted dtypes, after checking every key,
type, size and shape, so a malformed or hostile message is a
:class:`MessageError` and nothing else.

Detections (:class:`runtime.detect.Detection`) travel field by field,
generically: every ndarray field as a buffer, every other field as a JSON
value. The receiver checks the field names against its own ``Detection``
and each array against the shape and dtype that ``Detection``'s docstring
declares (``cloud : (m, 3) float64, ...``; a letter is a size shared by every
field that uses it), so a field added to ``Detection`` (documented in the
project's style) passes through without any change here.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import typing
import zlib
from functools import cache
from typing import NamedTuple

import numpy as np

from depthskel.errors import DataError
from runtime.detect import Detection

FORMAT = "depthskel-net/1"
"""The value of every header's ``format`` key; a receiver rejects any other."""

MAX_HEADER_BYTES = 1 << 20
"""Largest JSON header accepted (1 MiB; a frame of 10 people's detections needs ~10 kB)."""
MAX_ARRAY_BYTES = 64 << 20
"""Largest decompressed array accepted (64 MiB; a full 640x480 float64 cloud is 7 MiB)."""
MAX_MESSAGE_BYTES = 128 << 20
"""ZeroMQ ``MAXMSGSIZE`` of the master's socket: larger messages are refused by ZeroMQ itself."""
MAX_DETECTIONS = 64
"""Most detections of one camera-frame accepted."""
ZLIB_LEVEL = 1
"""zlib level of the compressed buffers: level 1 is ~5x faster than 6 for a few % more bytes."""

DTYPES = ("<f8", "<f4", "<i8", "<i4", "<i2", "|i1", "<u8", "<u4", "<u2", "|u1", "|b1")
"""The array dtypes that may travel (numpy ``dtype.str``): numbers and booleans, never objects."""
CODECS = ("raw", "zlib", "shuffle-zlib")
"""The codecs a buffer may have. ``raw``: the bytes as they are; ``zlib``: zlib-compressed;
``shuffle-zlib``: byte k of every element together (all first bytes, then all second bytes ...)
before zlib. Measured on a 640x480 Kinect detection: shuffling makes the world cloud 10 % and the
pixel list 19 % smaller than zlib alone, the camera-frame points (in raster order) 13 % larger."""
ENCODINGS = CODECS + ("auto",)
"""What a sender may ask for: a codec, or ``auto``: the smaller of ``zlib`` and ``shuffle-zlib``
for each array (twice the compression work, a few % fewer bytes than either)."""

MESSAGE_KEYS: dict[str, dict[str, tuple]] = {
    "hello": {"node": (str,), "camera": (str,), "source": (str,)},
    "welcome": {"camera": (dict,), "fps": (float,), "config": (dict,), "start": (float, type(None))},
    "reject": {"reason": (str,)},
    "start": {"start": (float,)},
    "frame": {"node": (str,), "camera": (str,), "frame": (int,), "time": (float,), "sent": (float,),
              "clock": (str,), "detections": (list,)},
    "end": {"node": (str,), "camera": (str,), "frames": (int,), "reason": (str,)},
    "skeletons": {"frame": (int,), "time": (float,), "persons": (list,), "cameras": (list,)},
    "people": {"for_time": (float,), "time": (float, type(None)), "after": (dict,)},
}
"""Required keys of each message type and their JSON types (an int is accepted for a float)."""
CLOCKS = ("wall", "free")
"""``wall``: frame times are Unix time on the node's clock (checked against the master's);
``free``: times on the session's time base but not paced by a clock (a replay as fast as it runs)."""


class MessageError(DataError):
    """A message that is not a valid ``depthskel-net/1`` message (it is dropped and counted)."""


# -- arrays -------------------------------------------------------------------------------------

def encode_array(array: np.ndarray, codec: str = "shuffle-zlib") -> tuple[dict, bytes]:
    """One array as (descriptor, buffer).

    Parameters
    ----------
    array : ndarray of a dtype in :data:`DTYPES` (converted to little-endian)
    codec : one of :data:`ENCODINGS`

    Returns
    -------
    descriptor : dict with ``dtype``, ``shape``, ``codec``
    buffer : bytes
    """
    a = np.asarray(array)
    a = np.ascontiguousarray(a.astype(a.dtype.newbyteorder("<"), copy=False))
    if a.dtype.str not in DTYPES:
        raise TypeError(f"array of dtype {a.dtype} cannot travel; expected one of {', '.join(DTYPES)}")
    if codec == "auto":
        return min((encode_array(a, c) for c in ("zlib", "shuffle-zlib")), key=lambda e: len(e[1]))
    if codec not in CODECS:
        raise ValueError(f"codec {codec!r}: expected one of {', '.join(ENCODINGS)}")
    raw = a.tobytes()
    if codec == "shuffle-zlib" and a.dtype.itemsize > 1:
        raw = np.frombuffer(raw, np.uint8).reshape(-1, a.dtype.itemsize).T.tobytes()
    data = zlib.compress(raw, ZLIB_LEVEL) if codec != "raw" else raw
    return {"dtype": a.dtype.str, "shape": list(a.shape), "codec": codec}, data


def decode_array(desc, buffer: bytes, where: str) -> np.ndarray:
    """The array a descriptor and its buffer hold, after checking both.

    Raises
    ------
    MessageError
        Unknown dtype or codec, bad shape, size over :data:`MAX_ARRAY_BYTES`,
        corrupt compressed data, or a buffer that does not hold exactly the shape.
    """
    if not isinstance(desc, dict) or set(desc) - {"dtype", "shape", "codec", "buffer"}:
        raise MessageError(f"{where}: expected an array descriptor {{dtype, shape, codec, buffer}}, got {desc!r:.120}")
    dtype, shape, codec = desc.get("dtype"), desc.get("shape"), desc.get("codec")
    if dtype not in DTYPES:
        raise MessageError(f"{where}: dtype {dtype!r}; expected one of {', '.join(DTYPES)}")
    if codec not in CODECS:
        raise MessageError(f"{where}: codec {codec!r}; expected one of {', '.join(CODECS)}")
    if (not isinstance(shape, list) or len(shape) > 8
            or not all(isinstance(s, int) and not isinstance(s, bool) and 0 <= s for s in shape)):
        raise MessageError(f"{where}: shape {shape!r:.80}; expected a list of at most 8 sizes >= 0")
    dt = np.dtype(dtype)
    nbytes = math.prod(shape) * dt.itemsize
    if nbytes > MAX_ARRAY_BYTES:
        raise MessageError(f"{where}: {nbytes} bytes for shape {shape}; at most {MAX_ARRAY_BYTES} accepted")
    if codec == "raw":
        raw = bytes(buffer)
    else:
        inflate = zlib.decompressobj()
        try:
            raw = inflate.decompress(buffer, nbytes + 1)  # bounded: a zip bomb stops at nbytes + 1
        except zlib.error as exc:
            raise MessageError(f"{where}: corrupt zlib data ({exc})") from None
        if not inflate.eof or inflate.unused_data:
            raise MessageError(f"{where}: compressed buffer does not hold exactly {nbytes} bytes")
    if len(raw) != nbytes:
        raise MessageError(f"{where}: buffer holds {len(raw)} bytes; shape {shape} {dtype} needs {nbytes}")
    if codec == "shuffle-zlib" and dt.itemsize > 1 and nbytes:
        raw = np.frombuffer(raw, np.uint8).reshape(dt.itemsize, -1).T.tobytes()
    out = np.frombuffer(raw, dt).reshape(shape).astype(dt.newbyteorder("="))
    if out.dtype.kind == "f" and not np.isfinite(out).all():
        raise MessageError(f"{where}: non-finite values in a float array")
    return out


# -- messages -----------------------------------------------------------------------------------

def encode(header: dict, arrays: list[np.ndarray] = (), codec: str = "auto") -> list[bytes]:
    """A message as ZeroMQ parts: the JSON header, then one buffer per array.

    ``header["arrays"]`` is set to the arrays' descriptors (``buffer`` k is part k + 1).
    """
    descs, parts = [], []
    for k, a in enumerate(arrays):
        desc, data = encode_array(a, codec)
        desc["buffer"] = k
        descs.append(desc)
        parts.append(data)
    head = dict(header, format=FORMAT)
    if descs:
        head["arrays"] = descs
    return [json.dumps(head, separators=(",", ":"), allow_nan=True).encode("utf-8")] + parts


def decode(parts: list[bytes]) -> tuple[dict, list[np.ndarray]]:  # noqa: C901 (a flat list of message checks; split in a later round)
    """Header and arrays of a message, checked (:data:`MESSAGE_KEYS`).

    Raises
    ------
    MessageError
        Anything malformed: not JSON, wrong format version, unknown type,
        missing or mistyped keys, arrays that do not match their buffers.
    """
    if not parts:
        raise MessageError("message: empty")
    head_bytes = bytes(parts[0])
    if len(head_bytes) > MAX_HEADER_BYTES:
        raise MessageError(f"message: header of {len(head_bytes)} bytes; at most {MAX_HEADER_BYTES} accepted")
    try:
        header = json.loads(head_bytes.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise MessageError(f"message: header is not UTF-8 JSON ({type(exc).__name__})") from None
    if not isinstance(header, dict):
        raise MessageError(f"message: header is a JSON {type(header).__name__}; expected an object")
    if header.get("format") != FORMAT:
        raise MessageError(f"message: key 'format' is {header.get('format')!r:.60}; expected '{FORMAT}'")
    kind = header.get("type")
    if kind not in MESSAGE_KEYS:
        raise MessageError(f"message: key 'type' is {kind!r:.60}; expected one of {', '.join(MESSAGE_KEYS)}")
    where = f"{kind} message"
    for key, types in MESSAGE_KEYS[kind].items():
        if key not in header:
            raise MessageError(f"{where}: missing key '{key}'")
        value = header[key]
        ok = isinstance(value, types) and not isinstance(value, bool)
        if float in types and isinstance(value, int) and not isinstance(value, bool):
            value = header[key] = float(value)
            ok = True
        if ok and isinstance(value, float) and not math.isfinite(value):
            ok = False
        if not ok:
            names = " or ".join("null" if t is type(None) else t.__name__ for t in types)
            raise MessageError(f"{where}: key '{key}' is {value!r:.60}; expected {names}")
    descs = header.get("arrays", [])
    if not isinstance(descs, list) or len(descs) != len(parts) - 1:
        raise MessageError(f"{where}: {len(parts) - 1} buffer(s) but key 'arrays' describes "
                           f"{len(descs) if isinstance(descs, list) else 'none'}")
    arrays = []
    for k, desc in enumerate(descs):
        if not isinstance(desc, dict) or desc.get("buffer") != k:
            raise MessageError(f"{where}: arrays[{k}] must describe buffer {k}")
        arrays.append(decode_array(desc, parts[k + 1], f"{where}: arrays[{k}]"))
    return header, arrays


# -- detections ---------------------------------------------------------------------------------

_SPEC_RE = re.compile(r"^\s{0,8}(\w+)\s*:\s*\(([^)]*)\)\s*([a-z]+[0-9]*)", re.MULTILINE)


@cache
def array_specs(cls=Detection) -> dict[str, tuple[tuple, str]]:
    """Field name to (dims, dtype) of the arrays that a dataclass's docstring declares.

    ``cloud : (m, 3) float64, metres`` gives ``("m", 3), "<f8"``: numbers are
    fixed sizes, letters sizes shared by the fields that use the same letter.
    """
    names = {f.name for f in dataclasses.fields(cls)}
    specs = {}
    for name, dims, dtype in _SPEC_RE.findall(cls.__doc__ or ""):
        if name not in names:
            continue
        try:
            dt = np.dtype(dtype).newbyteorder("<").str
        except TypeError:
            continue
        parsed = tuple(int(d) if d.strip().isdigit() else d.strip() for d in dims.split(",") if d.strip())
        specs[name] = (parsed, dt)
    return specs


def _json_value(value, where: str):
    """A field value as JSON (numpy scalars to Python); arrays nested in other values cannot travel."""
    if isinstance(value, np.generic):
        value = value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, dict):
        return {str(k): _json_value(v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_value(v, f"{where}[]") for v in value]
    raise TypeError(f"{where}: a {type(value).__name__} cannot travel (only top-level array fields "
                    "and JSON values)")


def detections_to_wire(detections: list[Detection]) -> tuple[list[dict], list[np.ndarray]]:
    """Detections as JSON entries and the arrays they reference (by index into the message's arrays).

    Every dataclass field travels: ndarray fields as arrays, the rest as JSON values.
    """
    entries, arrays = [], []
    for det in detections:
        entry: dict = {"fields": {}, "arrays": {}}
        for f in dataclasses.fields(det):
            value = getattr(det, f.name)
            if isinstance(value, np.ndarray):
                entry["arrays"][f.name] = len(arrays)
                arrays.append(value)
            else:
                entry["fields"][f.name] = _json_value(value, f"detection.{f.name}")
        entries.append(entry)
    return entries, arrays


def _check_scalar(value, hint, where: str):  # noqa: C901 (a flat list of message checks; split in a later round)
    """The JSON value of a non-array field, checked against the field's type hint."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin is typing.Union or type(hint).__name__ == "UnionType":
        if value is None and type(None) in args:
            return None
        rest = [a for a in args if a is not type(None)]
        hint = rest[0] if len(rest) == 1 else typing.Any
        origin = typing.get_origin(hint)
    if hint is typing.Any:
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise MessageError(f"{where}: {value!r:.60}; expected a finite number")
        return float(value)
    if hint is int or hint is bool or hint is str:
        if type(value) is not hint:
            raise MessageError(f"{where}: {value!r:.60}; expected {hint.__name__}")
        return value
    base = origin or hint
    if base is dict:
        if not isinstance(value, dict):
            raise MessageError(f"{where}: {value!r:.60}; expected an object")
        for k, v in value.items():
            if not (v is None or isinstance(v, (bool, int, float, str))):
                raise MessageError(f"{where}.{k}: {v!r:.60}; expected a number, string, boolean or null")
        return value
    if base in (list, tuple):
        if not isinstance(value, list):
            raise MessageError(f"{where}: {value!r:.60}; expected a list")
        return value if base is list else tuple(value)
    raise MessageError(f"{where}: field of type {hint} cannot travel")


def _check_array(a: np.ndarray, name: str, spec: tuple[tuple, str], sizes: dict, where: str) -> None:
    """Raise MessageError unless array ``a`` of field ``name`` has the dtype and shape of ``spec`` (an entry of
    :func:`array_specs`), its lettered sizes agreeing with those in ``sizes`` (filled in as fields are checked)."""
    dims, dtype = spec
    if a.dtype.newbyteorder("<").str != dtype or a.ndim != len(dims):
        raise MessageError(f"{where}: field '{name}' is {a.dtype} of shape {a.shape}; "
                           f"expected {np.dtype(dtype)} of shape ({', '.join(map(str, dims))})")
    for d, s in zip(dims, a.shape, strict=True):
        if isinstance(d, int) and d != s:
            raise MessageError(f"{where}: field '{name}' has shape {a.shape}; expected "
                               f"({', '.join(map(str, dims))})")
        if sizes.setdefault(d, s) != s:
            raise MessageError(f"{where}: field '{name}' has shape {a.shape}; size '{d}' should be "
                               f"{sizes[d]} as in the other fields")


def detections_from_wire(entries, arrays: list[np.ndarray], camera: str, where: str) -> list[Detection]:
    """The detections a frame message carries, each field checked.

    Field names must be exactly those of :class:`Detection` (those with a
    default may be missing); each array must match the docstring's shape and
    dtype (:func:`array_specs`), letters of one detection agreeing; each
    other field its type hint; ``camera`` must be the message's camera; an
    array is used by one field only.
    """
    if not isinstance(entries, list) or len(entries) > MAX_DETECTIONS:
        raise MessageError(f"{where}: key 'detections' must be a list of at most {MAX_DETECTIONS}")
    fields = {f.name: f for f in dataclasses.fields(Detection)}
    hints = typing.get_type_hints(Detection)
    specs = array_specs(Detection)
    used: set[int] = set()
    out = []
    for k, entry in enumerate(entries):
        w = f"{where}: detections[{k}]"
        if not isinstance(entry, dict) or set(entry) != {"fields", "arrays"} \
                or not isinstance(entry["fields"], dict) or not isinstance(entry["arrays"], dict):
            raise MessageError(f"{w}: expected {{'fields': {{...}}, 'arrays': {{...}}}}")
        given = set(entry["fields"]) | set(entry["arrays"])
        unknown = sorted(given - set(fields))
        both = sorted(set(entry["fields"]) & set(entry["arrays"]))
        missing = sorted(n for n, f in fields.items() if n not in given
                         and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING)
        if unknown or missing or both:
            raise MessageError(f"{w}: fields differ from this master's Detection (unknown {unknown}, "
                               f"missing {missing}, given twice {both}): node and master versions differ?")
        values, sizes = {}, {}
        for name, index in entry["arrays"].items():
            if not isinstance(index, int) or isinstance(index, bool) or not 0 <= index < len(arrays) or index in used:
                raise MessageError(f"{w}: field '{name}' refers to array {index!r:.20}, not a free array")
            used.add(index)
            a = arrays[index]
            if name in specs:
                _check_array(a, name, specs[name], sizes, w)
            values[name] = a
        for name, value in entry["fields"].items():
            values[name] = _check_scalar(value, hints.get(name, typing.Any), f"{w}.{name}")
        if values.get("camera") != camera:
            raise MessageError(f"{w}: camera {values.get('camera')!r:.40} in a message of camera {camera!r}")
        out.append(Detection(**values))
    return out


# -- the tracks, master to node ---------------------------------------------------------------------

MAX_PEOPLE = 256
"""Most tracks a ``people`` message may carry."""


class PeopleMessage(NamedTuple):
    """A decoded ``people`` message (:func:`people_from_wire`)."""

    for_time: float
    """seconds since the session's start: the frame set whose person stages followed"""
    after: dict
    """camera name to the time of its frame in that set, by its node's clock"""
    snapshot: object
    """runtime.tracker.PeopleSnapshot: the tracks"""


def people_to_wire(snapshot, for_time: float, after: dict[str, float]) -> tuple[dict, list[np.ndarray]]:
    """A ``people`` message: the tracks before the person stages of the frame set at ``for_time`` (seconds since
    the session's start), for the nodes' next frame (:meth:`runtime.tracker.Tracker.camera_stage`).

    Parameters
    ----------
    snapshot : runtime.tracker.PeopleSnapshot
    for_time : float, seconds
    after : dict of camera name to float, seconds: the time each camera's node gave its frame of that set, on
        the node's own clock (a node waits for the set of its last frame by it, whatever its clock's offset)

    Returns
    -------
    header : dict; arrays : [xy (k, 2) float64, velocity (k, 2) float64, seen (k,) bool, sure (k,) bool]
    """
    header = {"type": "people", "for_time": float(for_time), "after": {str(c): float(v) for c, v in after.items()},
              "time": None if snapshot.time is None else float(snapshot.time)}
    arrays = [np.asarray(snapshot.xy, np.float64).reshape(-1, 2),
              np.asarray(snapshot.velocity, np.float64).reshape(-1, 2),
              np.asarray(snapshot.seen, bool).reshape(-1), np.asarray(snapshot.sure, bool).reshape(-1)]
    return header, arrays


def people_from_wire(header: dict, arrays: list[np.ndarray]):
    """The :class:`PeopleMessage` (for_time, after, :class:`runtime.tracker.PeopleSnapshot`) of a decoded
    ``people`` message.

    Raises
    ------
    MessageError
        ``after`` not an object of finite numbers; not four arrays shaped and typed as
        :class:`runtime.tracker.PeopleSnapshot` declares them (:func:`array_specs`), with one k <= MAX_PEOPLE.
    """
    from runtime.tracker import PeopleSnapshot

    where = "people message"
    after = {str(c): _check_scalar(v, float, f"{where}: after[{c!r:.40}]") for c, v in header["after"].items()}
    specs, sizes = array_specs(PeopleSnapshot), {}  # xy, velocity, seen, sure: the order people_to_wire sends
    if len(arrays) != len(specs):
        raise MessageError(f"{where}: {len(arrays)} arrays; expected {len(specs)} ({', '.join(specs)})")
    for name, a in zip(specs, arrays, strict=True):
        _check_array(a, name, specs[name], sizes, where)
    if sizes["k"] > MAX_PEOPLE:
        raise MessageError(f"{where}: {sizes['k']} tracks; at most {MAX_PEOPLE}")
    xy, velocity, seen, sure = arrays
    return PeopleMessage(header["for_time"], after, PeopleSnapshot(xy, velocity, seen, header["time"], sure))
