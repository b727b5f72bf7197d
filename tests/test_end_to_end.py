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
MAX_MEAN_ERROR_M = 0.045
# metres: mean error of each joint over the 12 frames, the smaller of (measured + 2 cm) on the ninth round's
# pipeline (the forest retrained with motion capture, shoes and dresses on 32,000 images) and the eighth round's
# bound: measured head 36, neck 30, torso 25, shoulders 23/26, elbows 17/40, wrists 30/49, hips 31/33, knees
# 32/34, ankles 28/26 mm (mean 30.6 mm; the eighth round 35.3 with the knees at 64/66 and ankles 44/37; earlier
# rounds 44, and 97 with the knees at 409/405, the trousered lower legs labelled thigh in the fused view).
JOINT_BOUNDS_M = {
    "head": 0.056, "neck": 0.050, "torso": 0.045, "shoulder_left": 0.041, "shoulder_right": 0.045,
    "elbow_left": 0.035, "elbow_right": 0.057, "wrist_left": 0.044, "wrist_right": 0.059, "hip_left": 0.051,
    "hip_right": 0.048, "knee_left": 0.052, "knee_right": 0.054, "ankle_left": 0.048, "ankle_right": 0.046,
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
