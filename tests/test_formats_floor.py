"""``runtime calibrate-floor``: the floor put back at z = 0 with z up, from depth alone."""

from __future__ import annotations

import json

import numpy as np
import pytest

from depthskel.camera import Intrinsics
from depthskel.config import load
from depthskel.errors import DataError
from depthskel.rig import CameraSpec, Rig, read_rig, write_rig
from runtime.formats.floor import FloorCalibrationConfig, rotation_between
from runtime.formats.floor import main as floor_main
from support.mannequin import Box, Mannequin, Scene, ring_rig, write_recording

INTR = Intrinsics(width=640, height=480, fx=525.0, fy=531.5, cx=318.25, cy=242.75)


def _scenes(n=3):
    # a person walking and a 0.8 m high box whose top is a second, higher horizontal plane
    return [Scene(people=[Mannequin(x=0.2 * i, y=0.1, yaw_deg=20.0)], boxes=[Box(x=-1.0, y=1.0, size=(1.0, 1.0, 0.8))])
            for i in range(n)]


def _up_in_camera(pose):
    return pose[:3, :3].T @ np.array([0.0, 0.0, 1.0])


def _angle_deg(a, b):
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))))


def _run(rec, **kw):
    return floor_main(load(FloorCalibrationConfig, None, {"recording": str(rec), **kw}), progress=False)


def test_uncalibrated_camera_gets_z_up_and_floor_at_zero(tmp_path):
    """One camera 2.5 m up, tilted down ~13.6 deg, written with an identity pose (as an import without poses)."""
    truth = ring_rig(1, intrinsics=INTR)
    rec = write_recording(tmp_path / "rec", truth, _scenes(), noise=True, random_state=1)
    write_rig(rec, Rig(cameras=(CameraSpec("cam0", INTR, np.eye(4)),), fps=30.0))
    result = _run(rec)
    new = read_rig(rec).camera("cam0").world_from_camera
    true = truth.camera("cam0").world_from_camera
    assert _angle_deg(_up_in_camera(new), _up_in_camera(true)) < 0.3
    assert abs(new[2, 3] - 2.5) < 0.01
    assert result["cameras"]["cam0"]["residual_m"] < 0.01  # Kinect v1 noise at 3-5 m is 1-3 cm per pixel
    assert result["cameras"]["cam0"]["correction_tilt_deg"] > 90  # from image-up to z-up
    assert json.loads((rec / "rig.before-calibrate-floor.json").read_text())["cameras"][0]["world_from_camera"] == \
        np.eye(4).tolist()


def test_two_cameras_disagreement_reported_then_fixed(tmp_path):
    """cam1's pose is tilted 3 deg about the world x axis and lifted 5 cm: reported, then both floors at z = 0."""
    truth = ring_rig(2, intrinsics=INTR)
    rec = write_recording(tmp_path / "rec", truth, _scenes(), noise=False)
    tilt = np.eye(4)
    a = np.radians(3.0)
    tilt[:3, :3] = rotation_between(np.array([0.0, 0.0, 1.0]), np.array([0.0, -np.sin(a), np.cos(a)]))
    tilt[2, 3] = 0.05
    cams = (truth.cameras[0], CameraSpec("cam1", INTR, tilt @ truth.cameras[1].world_from_camera))
    write_rig(rec, Rig(cameras=cams, fps=30.0))
    result = _run(rec)
    pair = result["pairs"]["cam0-cam1"]
    assert abs(pair["angle_deg"] - 3.0) < 0.1
    # where they overlap (the middle of the room, y near 0), cam1's floor is ~5 cm up
    assert 0.03 < pair["height_m"] < 0.07
    new = read_rig(rec)
    for cam in truth.cameras:
        pose = new.camera(cam.name).world_from_camera
        assert _angle_deg(_up_in_camera(pose), _up_in_camera(cam.world_from_camera)) < 0.1
        assert abs(pose[2, 3] - 2.5) < 0.005
        assert result["cameras"][cam.name]["residual_m"] < 0.002
    # cam0 was right: it stays (almost) where it was
    np.testing.assert_allclose(new.camera("cam0").world_from_camera, truth.cameras[0].world_from_camera, atol=2e-3)


def test_no_floor_in_view_is_an_error_and_rig_unchanged(tmp_path):
    truth = ring_rig(1, intrinsics=INTR)
    rec = write_recording(tmp_path / "rec", truth, [Scene(people=[Mannequin()], floor=False)], noise=False)
    before = (rec / "rig.json").read_text()
    with pytest.raises(DataError, match="no floor found"):
        _run(rec)
    assert (rec / "rig.json").read_text() == before
    assert not (rec / "rig.before-calibrate-floor.json").exists()


def test_rotation_between_by_hand():
    r = rotation_between(np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
    np.testing.assert_allclose(r, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    r = rotation_between(np.array([0, 0, 1.0]), np.array([0, 0, -1.0]))
    np.testing.assert_allclose(r @ [0, 0, 1.0], [0, 0, -1.0], atol=1e-12)
    assert abs(np.linalg.det(r) - 1) < 1e-12
