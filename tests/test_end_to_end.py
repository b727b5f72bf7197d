"""End to end: a two-camera synthetic recording through `runtime track` with the shipped model.

The recording is made here from code (procedural body, floor, a wall and a
clutter object, Kinect v1 noise); nothing outside the repository is read.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from depthskel import config
from depthskel.joints import JOINT_NAMES
from depthskel.skeletons import read_skeletons

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "models" / "forest.onnx"
FRAMES = 12
MAX_MEAN_ERROR_M = 0.15
# metres: mean error of each joint over the 12 frames, measured on this round's final pipeline (offset votes
# for head, neck, shoulders, elbows, hips and knees; the mirrored back view; the track skeleton with the limb
# prior; the background model; the points renderer) plus 2 cm: head 47, neck 35, torso 45, shoulders 32/51,
# elbows 37/31, wrists 46/54, hips 80/85, knees 197/189, ankles 197/167 mm (mean 86 mm; last round 97).
# The knees were 409/405 mm here last round (the forest labels the trousered lower legs thigh in the points
# view): the limb prior (anthropometric thigh and shin lengths) halved that and moved hips and ankles by
# 4-7 cm; the bounds pin it, they do not bless it.
JOINT_BOUNDS_M = {
    "head": 0.067, "neck": 0.055, "torso": 0.065, "shoulder_left": 0.052, "shoulder_right": 0.071,
    "elbow_left": 0.057, "elbow_right": 0.051, "wrist_left": 0.066, "wrist_right": 0.074,
    "hip_left": 0.1, "hip_right": 0.105, "knee_left": 0.217, "knee_right": 0.209,
    "ankle_left": 0.217, "ankle_right": 0.187,
}


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    from synth import record

    cfg = config.load(
        record.RecordConfig,
        None,
        {
            "seed": 5_950_000,
            "seed_range": [5_950_000, 5_950_999],
            "frames": FRAMES,
            "fps": 15.0,
            "cameras.count": 2,
            "people.count": 1,
            "people.motions": ["walk", "arms", "still"],
            "people.motion_weights": [1.0, 1.0, 1.0],
            "room.walls": 2,
            "room.clutter": ["plant"],
        },
    )
    out = tmp_path_factory.mktemp("e2e") / "rec"
    record.main(cfg, out, progress=False)
    return out


def test_track_recording_with_shipped_model(recording, tmp_path):
    from runtime import track
    from runtime.config import RuntimeConfig

    assert MODEL.is_file(), "models/forest.onnx is the shipped model; `make model` rebuilds it"
    # Report a person from its first frame so every frame can be checked.
    cfg = config.load(
        RuntimeConfig, None, {"recording": str(recording), "out": str(tmp_path), "track.birth_hits": 1}
    )
    result = track.main(cfg)
    pred = read_skeletons(result["skeletons"])
    gt = read_skeletons(recording / "gt.jsonl")
    assert [f.frame for f in pred] == list(range(FRAMES))
    errors = []
    for p, g in zip(pred, gt, strict=True):
        assert len(p.persons) == 1, f"frame {p.frame}: {len(p.persons)} persons"
        joints = p.persons[0].joints
        assert np.isfinite(joints).all(), f"frame {p.frame}: null joints"
        errors.append(np.linalg.norm(joints - g.persons[0].joints, axis=1))
    mean_error = float(np.mean(errors))
    assert mean_error < MAX_MEAN_ERROR_M, f"mean joint error {mean_error:.3f} m"
    per_joint = np.mean(errors, axis=0)
    over = {n: round(float(e), 3) for n, e in zip(JOINT_NAMES, per_joint, strict=True) if not e < JOINT_BOUNDS_M[n]}
    assert not over, f"mean error per joint over its bound (m): {over}"
