"""Property-based fuzzing of every reader: any input gives a valid result or the project's own error.

Readers: ``rig.json`` (:func:`depthskel.rig.read_rig`), ``skeletons/1`` /
``gt.jsonl`` (:func:`depthskel.skeletons.read_skeletons`), TOML configs
(:func:`depthskel.config.load`), BVH (:func:`synth.bvh.load_bvh`), PNG
headers (:func:`depthskel.validate.parse_png_header`) and depth PNGs
(:func:`depthskel.io.read_depth_png`). Inputs are valid files with values
swapped for arbitrary JSON / TOML values, tokens deleted, duplicated or
replaced, and plain random bytes. Derandomized (the same examples every
run, so ``make test`` cannot flake); ``HYPOTHESIS_PROFILE=explore`` draws
new ones. The whole file runs in well under a minute.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import cv2
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from depthskel import validate
from depthskel.config import load
from depthskel.errors import ConfigError, DataError
from depthskel.io import read_depth_png
from depthskel.rig import Rig, read_rig, write_rig
from depthskel.skeletons import Frame, Person, read_skeletons
from runtime.config import RuntimeConfig
from support.fixtures import BVH_HIERARCHY
from support.mannequin import Mannequin, ring_rig

settings.register_profile("ci", derandomize=True, deadline=None, database=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("explore", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

WORK = Path(tempfile.mkdtemp(prefix="fuzz-readers-"))
"""One scratch folder for the files the examples write (hypothesis runs many examples per test)."""

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10**20, 10**20) | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=12),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=8), inner, max_size=5),
    max_leaves=20,
)


def _write(name: str, data: bytes) -> Path:
    path = WORK / name
    path.write_bytes(data)
    return path


def _paths(obj, prefix=()):
    """Every (path, value) inside a JSON document."""
    yield prefix, obj
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, prefix + (i,))


def _replace(obj, path, value):
    if not path:
        return value
    obj = json.loads(json.dumps(obj))
    node = obj
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return obj


@st.composite
def mutated_json(draw, document):
    """``document`` with one to three values (anywhere in it) replaced by arbitrary JSON values."""
    doc = document
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p, _ in _paths(doc)]
        doc = _replace(doc, draw(st.sampled_from(paths)), draw(json_values))
    return doc


@st.composite
def mutated_text(draw, text: str):
    """``text`` with a few tokens deleted, duplicated, or replaced by random ones."""
    tokens = text.split(" ")
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(tokens) - 1))
        kind = draw(st.sampled_from(["delete", "duplicate", "replace"]))
        if kind == "delete" and len(tokens) > 1:
            del tokens[i]
        elif kind == "duplicate":
            tokens.insert(i, tokens[i])
        else:
            tokens[i] = draw(st.sampled_from(["", "{", "}", "[", "]", "0", "-1", "1e999", "nan", "x", "\n", "9" * 30,
                                              "CHANNELS", "JOINT", "End", "Frames:", "=", '"', "'", "[[a]]"]))
    return " ".join(tokens)


# ---------------------------------------------------------------------------
# rig.json
# ---------------------------------------------------------------------------

RIG_JSON = ring_rig(2).to_json()


def _read_rig_bytes(data: bytes):
    folder = WORK / "rig"
    folder.mkdir(exist_ok=True)
    (folder / "rig.json").write_bytes(data)
    try:
        assert isinstance(read_rig(folder), Rig)
    except DataError:
        pass


def test_valid_rig_reads():
    write_rig(WORK, ring_rig(2))
    assert read_rig(WORK).names == ["cam0", "cam1"]


@given(mutated_json(RIG_JSON))
@settings(max_examples=300)
def test_rig_json_with_any_values(doc):
    text = json.dumps(doc, indent=2)  # NaN and Infinity come out as the non-JSON words, which must be refused
    _read_rig_bytes(text.encode())


@given(st.binary(max_size=300) | st.text(max_size=200).map(str.encode))
@settings(max_examples=150)
def test_rig_json_of_any_bytes(data):
    _read_rig_bytes(data)


# ---------------------------------------------------------------------------
# skeletons/1 and gt.jsonl
# ---------------------------------------------------------------------------

FRAME_JSON = Frame(3, 0.1, [Person(1, Mannequin(0.0, 0.0, 0.0).joints())]).to_json()


def _read_skeletons_bytes(data: bytes):
    path = _write("s.jsonl", data)
    try:
        frames = read_skeletons(path)
        assert frames and all(isinstance(f, Frame) for f in frames)
    except DataError:
        pass


@given(st.lists(mutated_json(FRAME_JSON), min_size=1, max_size=3))
@settings(max_examples=250)
def test_skeleton_lines_with_any_values(lines):
    _read_skeletons_bytes("\n".join(json.dumps(line) for line in lines).encode())


@given(st.binary(max_size=300) | st.text(max_size=200).map(str.encode))
@settings(max_examples=150)
def test_skeleton_file_of_any_bytes(data):
    _read_skeletons_bytes(data)


def test_valid_skeletons_read():
    path = _write("ok.jsonl", (json.dumps(FRAME_JSON) + "\n").encode())
    assert read_skeletons(path)[0].frame == 3


# ---------------------------------------------------------------------------
# TOML configs
# ---------------------------------------------------------------------------

DEFAULT_TOML = (Path(__file__).resolve().parents[1] / "configs" / "runtime" / "default.toml").read_text()


def _load_toml_bytes(data: bytes):
    path = _write("c.toml", data)
    try:
        assert isinstance(load(RuntimeConfig, path), RuntimeConfig)
    except ConfigError:
        pass


toml_scalars = (st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=True, allow_infinity=True)
                | st.text(alphabet="abc01 .-", max_size=6))


def _toml_literal(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if v != v else ("inf" if v == float("inf") else "-inf" if v == float("-inf") else repr(v))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_literal(x) for x in v) + "]"
    return repr(v)


@given(st.data())
@settings(max_examples=250)
def test_runtime_config_with_any_values(data):
    lines = DEFAULT_TOML.split("\n")
    keyed = [i for i, line in enumerate(lines) if " = " in line and not line.startswith("#")]
    for _ in range(data.draw(st.integers(1, 3))):
        i = data.draw(st.sampled_from(keyed))
        value = data.draw(toml_scalars | st.lists(toml_scalars, max_size=3))
        lines[i] = lines[i].split(" = ")[0] + " = " + _toml_literal(value)
    _load_toml_bytes("\n".join(lines).encode())


@given(mutated_text(DEFAULT_TOML))
@settings(max_examples=150)
def test_runtime_config_text_damaged(text):
    _load_toml_bytes(text.encode())


@given(st.binary(max_size=200))
@settings(max_examples=100)
def test_runtime_config_of_any_bytes(data):
    _load_toml_bytes(data)


def test_default_config_loads():
    assert load(RuntimeConfig, _write("d.toml", DEFAULT_TOML.encode())) == RuntimeConfig()


# ---------------------------------------------------------------------------
# BVH
# ---------------------------------------------------------------------------

BVH_TEXT = BVH_HIERARCHY + """Frames: 2
Frame Time: 0.033333
""" + "\n".join(" ".join(str((7 * i + 3 * f) % 40 - 20) for i in range(27)) for f in range(2)) + "\n"


def _load_bvh_text(text: str):
    from synth.bvh import BvhMotion, load_bvh

    path = _write("m.bvh", text.encode("utf-8", errors="surrogatepass"))
    try:
        motion = load_bvh(path)
        assert isinstance(motion, BvhMotion) and motion.n_frames >= 1
        assert np.all(np.isfinite(motion.rotations)) and np.all(np.isfinite(motion.position_xy))
    except DataError:
        pass


def test_valid_bvh_loads():
    from synth.bvh import load_bvh

    assert load_bvh(_write("v.bvh", BVH_TEXT.encode())).n_frames == 2


@given(mutated_text(BVH_TEXT))
@settings(max_examples=250)
def test_bvh_text_damaged(text):
    _load_bvh_text(text)


@given(st.lists(st.floats(allow_nan=True, allow_infinity=True) | st.integers(-10**30, 10**30), min_size=27,
                max_size=27))
@settings(max_examples=100)
def test_bvh_any_channel_values(values):
    head = BVH_TEXT.split("Frame Time: 0.033333\n")[0]
    _load_bvh_text(head.replace("Frames: 2", "Frames: 1") + "Frame Time: 0.033333\n"
                   + " ".join(repr(v) for v in values) + "\n")


@given(st.binary(max_size=300))
@settings(max_examples=100)
def test_bvh_of_any_bytes(data):
    _load_bvh_text(data.decode("utf-8", errors="replace"))


# ---------------------------------------------------------------------------
# PNG headers and depth PNGs
# ---------------------------------------------------------------------------

PNG_BYTES = cv2.imencode(".png", (np.arange(48 * 64).reshape(48, 64) * 13 % 4000).astype(np.uint16))[1].tobytes()


@st.composite
def mutated_bytes(draw, data: bytes, span: int):
    """``data`` with a few of its first ``span`` bytes changed, or cut short."""
    b = bytearray(data)
    for _ in range(draw(st.integers(1, 4))):
        b[draw(st.integers(0, span - 1))] = draw(st.integers(0, 255))
    if draw(st.booleans()):
        b = b[: draw(st.integers(0, len(b)))]
    return bytes(b)


def test_valid_png_header():
    h = validate.parse_png_header(PNG_BYTES, "x.png")
    assert (h.width, h.height, h.bit_depth, h.channels, h.is_depth) == (64, 48, 16, 1, True)


@given(mutated_bytes(PNG_BYTES, validate.PNG_HEADER_BYTES) | st.binary(max_size=64))
@settings(max_examples=300)
def test_png_header_of_any_bytes(data):
    try:
        h = validate.parse_png_header(data, "x.png")
        assert h.width > 0 and h.height > 0 and h.channels in (1, 2, 3, 4)
    except validate.PngHeaderError:
        pass


@given(mutated_bytes(PNG_BYTES, len(PNG_BYTES)))
@settings(max_examples=100)
def test_depth_png_of_damaged_bytes(data):
    path = _write("d.png", data)
    try:
        image = read_depth_png(path)
        assert image.dtype == np.uint16 and image.ndim == 2
    except DataError:
        pass
