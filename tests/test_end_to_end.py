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
# for head, hips and knees; the track skeleton; the background model; the points renderer) plus 2 cm: head 42,
# neck 24, torso 16, shoulders 39/32, elbows 47/56, wrists 53/35, hips 34/40, knees 409/405, ankles 124/106 mm.
# The knees are far off in this recording (the forest labels the trousered lower legs thigh in the points view;
# the surfaces renderer puts them at 39/47 mm here but is worse on the suite, runtime/RUNTIME.md): the bound
# pins that, it does not bless it. The neck rule taking the upper half of the neck blob moved the neck from 17
# to 60 mm here.
JOINT_BOUNDS_M = {
    "head": 0.062, "neck": 0.044, "torso": 0.036, "shoulder_left": 0.059, "shoulder_right": 0.052,
    "elbow_left": 0.067, "elbow_right": 0.076, "wrist_left": 0.073, "wrist_right": 0.055,
    "hip_left": 0.054, "hip_right": 0.06, "knee_left": 0.429, "knee_right": 0.425,
    "ankle_left": 0.144, "ankle_right": 0.126,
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
