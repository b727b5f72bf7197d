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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, TextIO

import numpy as np

from depthskel.errors import DataError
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
        for j, c in zip(self.joints, self.confidence):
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


def _parse_person(obj, where: str) -> Person:
    if not isinstance(obj, dict) or "joints" not in obj or "id" not in obj:
        raise DataError(f"{where}: a person needs keys 'id' and 'joints'")
    joints = obj["joints"]
    if not isinstance(joints, list) or len(joints) != N_JOINTS:
        raise DataError(f"{where}: key 'joints' must list {N_JOINTS} joints, got {joints!r:.80}")
    arr = np.full((N_JOINTS, 3), np.nan)
    for k, j in enumerate(joints):
        if j is None:
            continue
        if not isinstance(j, list) or len(j) != 3:
            raise DataError(f"{where}: joints[{k}] is {j!r}; expected [x, y, z] or null")
        arr[k] = j
    conf = obj.get("confidence")
    if conf is not None:
        if not isinstance(conf, list) or len(conf) != N_JOINTS:
            raise DataError(f"{where}: key 'confidence' must list {N_JOINTS} numbers")
        conf = np.array([0.0 if c is None else c for c in conf], dtype=np.float64)
        conf[~np.isfinite(arr).all(axis=1)] = 0.0
    return Person(id=int(obj["id"]), joints=arr, confidence=conf)


def read_skeletons(path: str | os.PathLike) -> list[Frame]:
    """Read a ``skeletons/1`` file; frames must be increasing."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: skeleton file not found")
    frames: list[Frame] = []
    with path.open() as fh:
        for lineno, line in enumerate(fh, 1):
            if not line.strip():
                continue
            where = f"{path}:{lineno}"
            try:
                obj = json.loads(line)
            except json.JSONDecodeError as exc:
                raise DataError(f"{where}: not valid JSON: {exc.msg}") from None
            if not isinstance(obj, dict) or "frame" not in obj or "persons" not in obj:
                raise DataError(f"{where}: a frame needs keys 'frame' and 'persons'")
            index = int(obj["frame"])
            if frames and index <= frames[-1].frame:
                raise DataError(f"{where}: frame {index} after frame {frames[-1].frame}; frames must increase")
            persons = [_parse_person(p, f"{where} persons[{k}]") for k, p in enumerate(obj["persons"])]
            frames.append(Frame(frame=index, time=float(obj.get("time", 0.0)), persons=persons))
    return frames


class SkeletonWriter:
    """Append frames to a ``skeletons/1`` file, written as ``.tmp`` then renamed on close.

    Use as a context manager; an exception leaves the partial file under its
    temporary name and no final file, so nothing complete is ever replaced by
    a partial one.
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


def write_skeletons(path: str | os.PathLike, frames: Iterable[Frame]) -> Path:
    """Write frames to a ``skeletons/1`` file atomically."""
    with SkeletonWriter(path) as w:
        for f in frames:
            w.write(f)
    return Path(path)
