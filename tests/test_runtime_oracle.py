"""The error floor of frontalization, virtual view and joint extraction, with ground-truth part labels.

:mod:`runtime.evaluation.oracle` labels the virtual view's pixels with the true part of
the body surface they show, so what is left of the joint error is the
pipeline's own (detection, fusion, frontalization, virtual view, joint rules).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from depthskel.joints import MIRROR, TABLE1_GROUPS
from depthskel.rig import Recording
from depthskel.skeletons import read_skeletons

pytest.importorskip("pyrender")

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "configs" / "record" / "tiny.toml"

# Measured on the tiny recording (seed 5900000, 4 frames, 160x120, 2 cameras,
# every pixel used; mean error of the raw per-frame joints of the view nearest
# the true person), in mm: head 56, neck 46, shoulder 84, elbow 87, wrist 73,
# hip 71, knee 49, ankle 110, torso 40, overall 73, 100 % of joints estimated.
# (Before the floor-spill removal and the carried heading: head 115, elbow 41,
# wrist 158, ankle 53, overall 69: with four tiny frames a shift of the
# person's centre by a few centimetres moves single joints by 5 cm.)
# The recording and the pipeline are deterministic, so the bounds pin those
# figures: measured + 15 mm (a change of the floor by more is a change to explain).
GROUP_BOUND_MM = {
    "head": 71.0, "neck": 61.0, "shoulder": 100.0, "elbow": 102.0, "wrist": 88.0,
    "hip": 86.0, "knee": 64.0, "ankle": 125.0, "torso": 55.0,
}
OVERALL_BOUND_MM = 88.0
MIN_ESTIMATED = 0.95
"""Fraction of joints estimated (measured 1.0 on this recording)."""


@pytest.fixture(scope="module")
def tiny_recording(tmp_path_factory):
    from synth.record import main as record

    return record(str(TINY), tmp_path_factory.mktemp("tiny") / "rec", progress=False)


def test_oracle_floor_on_tiny_recording(tiny_recording):
    from depthskel.config import load
    from runtime.config import RuntimeConfig
    from runtime.evaluation.oracle import OracleClassifier, oracle_tracker

    rec = Recording(tiny_recording)
    # 160x120 images: every pixel, or the person is too sparse to detect (the cameras' own views too: 0 is
    # classify.stride); the virtual view at the cameras' own resolution (true labels need no training view's
    # focal length, and at its 640x480 the tiny cameras' points would lie 4 px apart)
    cfg = load(RuntimeConfig, None, {"cloud.pixel_stride": 1, "classify.stride": 1, "fuse.camera_views_stride": 0,
                                     "virtual.intrinsics": "reference"})
    tracker = oracle_tracker(rec.rig, tiny_recording, cfg)
    assert isinstance(tracker.classifier, OracleClassifier)
    gt = {f.frame: f for f in read_skeletons(Path(tiny_recording) / "gt.jsonl")}
    errors = []
    for i in range(len(rec)):
        tracker.process(rec.frame(i, tracker.cameras), i, i / rec.rig.fps)
        truth = np.asarray(gt[i].persons[0].joints, dtype=np.float64)
        views = [v for v in tracker.last_views if np.isfinite(v.joints).any()]
        assert views, f"frame {i}: no person seen"
        best = min(views, key=lambda v: np.linalg.norm(np.nanmean(v.joints[:, :2], axis=0) - truth[2, :2]))
        errors.append(np.linalg.norm(best.joints - truth, axis=1))
        # True labels keep the person's own left and right: each side joint is far nearer its
        # own true joint than the mirrored one (measured 62-95 mm against 416-437 mm per frame).
        side = np.arange(3, 15)
        own = np.nanmean(np.linalg.norm(best.joints[side] - truth[side], axis=1))
        mirrored = np.nanmean(np.linalg.norm(best.joints[side] - truth[MIRROR[side]], axis=1))
        assert own < mirrored / 3, f"frame {i}: sides {own * 1000:.0f} mm, mirrored {mirrored * 1000:.0f} mm"
    err = np.array(errors) * 1000
    assert np.isfinite(err).mean() >= MIN_ESTIMATED, "too many joints missing with true labels"
    for group, idx in TABLE1_GROUPS.items():
        e = err[:, list(idx)]
        assert np.nanmean(e) < GROUP_BOUND_MM[group], f"{group}: {np.nanmean(e):.0f} mm"
    assert np.nanmean(err) < OVERALL_BOUND_MM


def test_oracle_labels_are_the_true_parts():
    """A hand-made 'body' of two labelled faces: pixels take the part of the nearest face."""
    from types import SimpleNamespace

    from depthskel.camera import KINECT_V1, world_from_camera_look_at
    from runtime.evaluation.oracle import OracleClassifier

    verts = np.array([[2.0, -0.2, 1.0], [2.0, 0.0, 1.2], [2.0, 0.0, 0.8],   # face 0 at y < 0
                      [2.0, 0.2, 1.0], [2.0, 0.0, 1.2], [2.0, 0.0, 0.8]])  # face 1 at y > 0
    body = SimpleNamespace(
        vertices=verts, faces=np.array([[0, 1, 2], [3, 4, 5]]), face_parts=np.array([5, 6], np.uint8)
    )
    oracle = OracleClassifier(KINECT_V1)
    oracle.set_bodies([body])
    oracle.world_from_view = world_from_camera_look_at(np.array([0.0, 0.0, 1.0]), np.array([2.0, 0.0, 1.0]))
    depth = np.full((KINECT_V1.height, KINECT_V1.width), 2.0, np.float32)
    # camera looks along +x: world -y (face 0) is image right, +y (face 1) image left
    pixels = np.array([[240, 380], [240, 260]])
    labels, probs = oracle.predict(depth, pixels)
    assert labels.tolist() == [5, 6]
    assert probs.shape == (2, 24) and np.allclose(probs.sum(axis=1), 1.0)


@pytest.mark.parametrize("mirrored", [False, True])
def test_oracle_votes_land_on_the_joints_of_the_body_a_pixel_shows(mirrored):
    """``votes``: each pixel on a body votes the true offset from its surface point to that body's joints, in the
    image's camera frame, so that point plus offset, taken to the world, is the joint, for a view seen straight
    or mirrored (a back view); a point 5 cm off the surface lands its votes 5 cm off; pixels far from every body
    vote with weight 0."""
    from types import SimpleNamespace

    from depthskel.camera import KINECT_V1, points_from_pixels, transform_points, world_from_camera_look_at
    from runtime.classify import classify_with_votes
    from runtime.evaluation.oracle import OracleClassifier

    # two bodies: a small square of faces 2 m ahead of the camera, another 1 m to its side
    def body(y, shift):
        verts = np.array([[2.0, y - 0.1, 0.9], [2.0, y + 0.1, 0.9], [2.0, y + 0.1, 1.1], [2.0, y - 0.1, 1.1]])
        joints = np.zeros((15, 3)) + np.array([2.1, y, 1.0]) + np.arange(15)[:, None] * np.array([0, 0, shift])
        return SimpleNamespace(vertices=verts, faces=np.array([[0, 1, 2], [0, 2, 3]]),
                               face_parts=np.array([2, 2], np.uint8), joints=joints)

    bodies = [body(0.0, 0.01), body(1.0, -0.02)]
    oracle = OracleClassifier(KINECT_V1, votes=True)
    assert oracle.has_votes and not OracleClassifier(KINECT_V1).has_votes
    oracle.set_bodies(bodies)
    world_from_view = world_from_camera_look_at(np.array([0.0, 0.0, 1.0]), np.array([2.0, 0.0, 1.0]))
    if mirrored:  # a back view: x of the image flipped, as runtime.frontalize mirrors one
        world_from_view = world_from_view @ np.diag([-1.0, 1.0, 1.0, 1.0])
    view_from_world = np.linalg.inv(world_from_view)

    def pixel_of(world_point):
        x, y, z = transform_points(view_from_world, np.asarray(world_point, dtype=np.float64)[None])[0]
        return [int(round(KINECT_V1.fy * y / z + KINECT_V1.cy)), int(round(KINECT_V1.fx * x / z + KINECT_V1.cx))]

    # on the first body; 5 cm behind the second's plane; on a wall 2 m behind the first
    pixels = np.array([pixel_of([2.0, 0.0, 1.0]), pixel_of([2.05, 1.0, 1.0]), pixel_of([4.0, 0.3, 1.0])])
    depth = np.zeros((KINECT_V1.height, KINECT_V1.width), np.float32)
    depth[tuple(pixels.T)] = [2.0, 2.05, 4.0]
    labels, probs, votes = classify_with_votes(oracle, depth, pixels, world_from_view, KINECT_V1)
    assert votes.offsets.shape == (3, 1, 15, 3) and votes.joints.shape == (3, 1, 15)
    points = transform_points(world_from_view, points_from_pixels(depth, pixels, KINECT_V1))
    landed = np.stack([transform_points(world_from_view, points_from_pixels(depth, pixels, KINECT_V1)[i]
                                        + votes.offsets[i, 0]) for i in range(3)])
    nearest = oracle._centres[oracle._last_nearest]
    for i, b in enumerate(bodies):
        assert np.allclose(landed[i], b.joints + (points[i] - nearest[i]), atol=1e-5)
    assert np.abs(landed[0] - bodies[0].joints).max() < 0.1  # within a face's size of the joints
    assert np.allclose(landed[1, :, 0] - bodies[1].joints[:, 0], 0.05, atol=1e-4)  # 5 cm off, as the point is
    assert votes.weights[:2].min() == 1.0 and votes.weights[2].max() == 0.0
    assert votes.joints[0, 0].tolist() == list(range(15))


def test_oracle_command_writes_both_floors(tiny_recording, tmp_path, capsys):
    """``runtime oracle``: the floor with true labels and with true votes too, per recording and method
    (multi-fused, and multi-skeleton: every camera's chain with the oracle, then the skeletons fused), in
    oracle.md and oracle.json with its config; bad input is named before anything is written."""
    import json

    from runtime import cli

    out = tmp_path / "oracle"
    args = ["oracle", str(tiny_recording), "--out", str(out), "--frames", "4",
            "--methods", "multi-fused,multi-skeleton"]
    overrides = {"cloud.pixel_stride": 1, "classify.stride": 1, "fuse.camera_views_stride": 0,
                 "virtual.intrinsics": "reference"}
    config = tmp_path / "oracle.toml"
    config.write_text("[runtime]\n" + "".join(
        f"{k.split('.')[0]}.{k.split('.')[1]} = {json.dumps(v)}\n" for k, v in overrides.items()))
    assert cli.main(args + ["--config", str(config)]) == 0
    report = json.loads((out / "oracle.json").read_text())
    rows = report["recordings"][Path(tiny_recording).name]
    assert set(rows) == {"multi-fused", "multi-skeleton"} and report["methods"] == list(rows)
    for method, row in rows.items():
        assert set(row) == {"labels", "votes"} and row["labels"]["frames"] == 4
        # the true votes leave only the geometry's error: far below the blob rules' on true labels
        assert row["votes"]["overall_error_mm"] < 0.6 * row["labels"]["overall_error_mm"], method
    assert rows["multi-skeleton"]["votes"] != rows["multi-fused"]["votes"]  # two pipelines, not one run twice
    md = (out / "oracle.md").read_text()
    assert "multi-skeleton votes, mm" in md and md.count("|") > 12 and (out / "config.toml").is_file()
    capsys.readouterr()
    assert cli.main(["oracle", "--out", str(tmp_path / "none")]) != 0
    assert "'recordings' is empty" in capsys.readouterr().err
    assert cli.main(["oracle", str(tmp_path), "--out", str(tmp_path / "none")]) != 0
    assert f"{tmp_path}: no gt.jsonl" in capsys.readouterr().err
    assert not (tmp_path / "none").exists()
