"""``skeletons/1`` JSON Lines: skeleton outputs and ground truth.

One object per frame, frames increasing::

    {"frame": 12, "time": 0.4, "persons": [
      {"id": 3, "joints": [[x, y, z], ... 15 ...], "confidence": [c0, ... c14]}]}

Joints are world frame, metres, in the order of :mod:`depthskel.joints`; a
joint that could not be estimated is ``null`` with confidence 0.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np

from depthskel import validate
from depthskel.errors import DataError, bad_value
from depthskel.joints import N_JOINTS


@dataclass
class Person:
    """One person's skeleton in one frame.

    Attributes
    ----------
    id : int
        Track identity, stable while the person is tracked.
    joints : (15, 3) float64, metres, world frame
        NaN rows are joints that could not be estimated.
    confidence : (15,) float64 in [0, 1]
    """

    id: int
    joints: np.ndarray
    confidence: np.ndarray = field(default=None)

    def __post_init__(self):
        self.joints = np.asarray(self.joints, dtype=np.float64).reshape(N_JOINTS, 3)
        if self.confidence is None:
            self.confidence = np.where(np.isfinite(self.joints).all(axis=1), 1.0, 0.0)
        self.confidence = np.asarray(self.confidence, dtype=np.float64).reshape(N_JOINTS)

    def to_json(self) -> dict:
        joints = []
        conf = []
        for j, c in zip(self.joints, self.confidence, strict=True):
            if np.all(np.isfinite(j)):
                joints.append([round(float(v), 5) for v in j])
                conf.append(round(float(np.clip(c, 0.0, 1.0)), 4))
            else:
                joints.append(None)
                conf.append(0.0)
        return {"id": int(self.id), "joints": joints, "confidence": conf}


@dataclass
class Frame:
    """Every person of one frame."""

    frame: int
    time: float
    persons: list[Person] = field(default_factory=list)

    def to_json(self) -> dict:
        return {
            "frame": int(self.frame),
            "time": round(float(self.time), 6),
            "persons": [p.to_json() for p in self.persons],
        }


def _parse_joints(obj: dict, where: str) -> np.ndarray:
    """(15, 3) float64 of a person's ``joints`` (NaN rows for null)."""
    joints = validate.items(obj, "joints", where, length=N_JOINTS, what=f"a list of {N_JOINTS} joints")
    arr = np.full((N_JOINTS, 3), np.nan)
    for k, j in enumerate(joints):
        if j is None:
            continue
        key = f"joints[{k}]"
        validate.check_items(j, where, key, length=3, what="[x, y, z] (metres) or null")
        arr[k] = [validate.check_number(v, where, f"{key}[{c}]") for c, v in enumerate(j)]
    return arr


def _parse_confidence(obj: dict, where: str, joints: np.ndarray) -> np.ndarray | None:
    """(15,) float64 in [0, 1] of a person's ``confidence`` (0 for null and for null joints), or None."""
    conf = obj.get("confidence")
    if conf is None:
        return None
    validate.check_items(conf, where, "confidence", length=N_JOINTS, what=f"a list of {N_JOINTS} numbers in [0, 1]")
    out = np.array([0.0 if c is None else validate.check_number(c, where, f"confidence[{k}]", ge=0.0, le=1.0)
                    for k, c in enumerate(conf)], dtype=np.float64)
    out[~np.isfinite(joints).all(axis=1)] = 0.0
    return out


def _parse_person(obj, where: str) -> Person:
    validate.table(obj, where, "a person object with keys 'id' and 'joints'")
    person_id = validate.integer(obj, "id", where)
    joints = _parse_joints(obj, where)
    return Person(id=person_id, joints=joints, confidence=_parse_confidence(obj, where, joints))


def parse_frame(line: str, where: str) -> Frame:
    """One ``skeletons/1`` line (a JSON object) as a :class:`Frame`, every field typed and ranged.

    ``frame`` is an integer >= 0 (2.0 is 2; 2.7 is an error, never rounded),
    ``time`` a finite number of seconds (0 when absent), ``persons`` a list
    of persons with integer ids, unique within the frame.
    """
    obj = validate.table(validate.parse_json(line, where), where, "a frame object")
    index = validate.integer(obj, "frame", where, ge=0)
    time = validate.number(obj, "time", where, default=0.0)
    persons_json = validate.items(obj, "persons", where, what="a list of persons")
    persons = [_parse_person(p, f"{where} persons[{k}]") for k, p in enumerate(persons_json)]
    ids = [p.id for p in persons]
    if len(set(ids)) != len(ids):
        raise DataError(bad_value(where, "persons", ids, "each person id at most once in a frame"))
    return Frame(frame=index, time=time, persons=persons)


def read_skeletons(path: str | os.PathLike, allow_empty: bool = False) -> list[Frame]:
    """Read a ``skeletons/1`` file; frames must be increasing.

    Parameters
    ----------
    path : path
    allow_empty : bool
        Accept a file without frames (otherwise an error: a run of n frames
        writes n lines, so an empty file is a broken one).

    Raises
    ------
    DataError
        Naming the file, the line and the key: not UTF-8 text, not JSON, a
        field of the wrong type or range, frames not increasing, no frames.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: skeleton file not found")
    text = validate.read_text(path, "a skeletons/1 file")
    frames: list[Frame] = []
    for lineno, line in enumerate(text.split("\n"), 1):  # not splitlines(): U+2028 may sit inside a string
        if not line.strip():
            continue
        where = f"{path}:{lineno}"
        frame = parse_frame(line, where)
        if frames and frame.frame <= frames[-1].frame:
            raise DataError(bad_value(where, "frame", frame.frame,
                                      f"a frame after frame {frames[-1].frame} (frames must increase)"))
        frames.append(frame)
    if not frames and not allow_empty:
        raise DataError(f"{path}: no frames (an empty skeletons/1 file); expected one JSON object per frame")
    return frames


class SkeletonWriter:
    """Append frames to a ``skeletons/1`` file, written as ``.tmp`` then renamed on close.

    Use as a context manager; an exception removes the partial temporary
    file and writes no final one, so nothing complete is ever replaced by a
    partial one and no ``.tmp`` is left behind.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(self.path.name + ".tmp")
        self._fh: TextIO = self._tmp.open("w")

    def write(self, frame: Frame) -> None:
        self._fh.write(json.dumps(frame.to_json(), separators=(",", ":")) + "\n")

    def close(self) -> None:
        self._fh.close()
        os.replace(self._tmp, self.path)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self._fh.close()
            self._tmp.unlink(missing_ok=True)


def write_skeletons(path: str | os.PathLike, frames: Iterable[Frame]) -> Path:
    """Write frames to a ``skeletons/1`` file atomically."""
    with SkeletonWriter(path) as w:
        for f in frames:
            w.write(f)
    return Path(path)
