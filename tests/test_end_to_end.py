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
MAX_MEAN_ERROR_M = 0.055
# metres: mean error of each joint over the 12 frames, measured on this round's final pipeline (offset votes
# for head, neck, shoulders, elbows, hips, knees and ankles, with tables for mirrored back views; the fused view
# combined with each camera's own; the track skeleton with the limb prior; the background model; the points
# renderer; ankles kept above the floor) plus 2 cm: head 41, neck 32, torso 26, shoulders 21/25, elbows 15/37,
# wrists 24/39, hips 31/28, knees 64/66, ankles 44/37 mm (mean 35.3 mm; last round 44 with the ankles from the
# blobs at 102/100; the round before 97 with the knees at 409/405: the forest labels the trousered lower legs
# thigh in the fused view, and the cameras' own views outvote it).
JOINT_BOUNDS_M = {
    "head": 0.061, "neck": 0.052, "torso": 0.046, "shoulder_left": 0.041, "shoulder_right": 0.045,
    "elbow_left": 0.035, "elbow_right": 0.057, "wrist_left": 0.044, "wrist_right": 0.059, "hip_left": 0.051,
    "hip_right": 0.048, "knee_left": 0.084, "knee_right": 0.086, "ankle_left": 0.064, "ankle_right": 0.057,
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
