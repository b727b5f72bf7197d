"""The shared foundation: tables, camera model, config, rig and skeleton I/O."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pytest

from depthskel import camera, config, joints, parts, rig, skeletons
from depthskel.errors import ConfigError, DataError


def test_part_table_matches_spec():
    assert parts.PART_IDS["head"] == 1
    assert parts.PART_IDS["hand_left"] == 12
    assert parts.PART_IDS["foot_right"] == 24
    assert len(parts.PART_NAMES) == 25
    assert parts.MIRROR[parts.PART_IDS["elbow_left"]] == parts.PART_IDS["elbow_right"]
    assert parts.MIRROR[parts.PART_IDS["neck"]] == parts.PART_IDS["neck"]
    assert parts.MIRROR[parts.IGNORE] == parts.IGNORE
    assert np.array_equal(parts.MIRROR[parts.MIRROR], np.arange(256))
    assert len({tuple(c) for c in parts.PALETTE}) == 25


def test_joint_table_matches_spec():
    assert joints.JOINT_NAMES[0] == "head" and joints.JOINT_NAMES[14] == "ankle_right"
    assert joints.JOINT_NAMES[joints.MIRROR[joints.JOINT_IDS["wrist_left"]]] == "wrist_right"
    assert len(joints.BONES) == 14


def test_backprojection_of_a_wall_is_planar():
    intr = camera.KINECT_V1
    depth = np.full((intr.height, intr.width), 2.5, dtype=np.float32)
    depth[:10] = 0  # no measurement
    pts, pix = camera.points_from_depth(depth, intr)
    assert pts.shape == (intr.width * (intr.height - 10), 3)
    assert np.allclose(pts[:, 2], 2.5)
    # The pixel at the principal point's column edge: u = 0 -> X = -cx z / fx.
    first = pts[0]
    assert first[0] == pytest.approx(-319.5 * 2.5 / 525.0)
    assert first[1] == pytest.approx((10 - 239.5) * 2.5 / 525.0)
    uv = camera.project(pts, intr)
    assert np.allclose(uv[:, 0], pix[:, 1]) and np.allclose(uv[:, 1], pix[:, 0])


def test_look_at_camera_sees_target_at_principal_point():
    intr = camera.KINECT_V1
    world_from_cam = camera.world_from_camera_look_at([3.0, 1.0, 2.5], [0.0, 0.0, 1.0])
    assert camera.rigidity_error(world_from_cam) < 1e-9
    cam_from_world = camera.invert_rigid(world_from_cam)
    target = camera.transform_points(cam_from_world, np.array([[0.0, 0.0, 1.0]]))
    uv = camera.project(target, intr)[0]
    assert uv == pytest.approx([intr.cx, intr.cy])
    # A point above the target appears higher in the image (smaller v).
    above = camera.transform_points(cam_from_world, np.array([[0.0, 0.0, 1.5]]))
    assert camera.project(above, intr)[0, 1] < intr.cy


def test_opengl_flip_is_its_own_inverse_and_keeps_position():
    pose = camera.world_from_camera_look_at([1.0, -2.0, 2.0], [0.0, 0.0, 0.8])
    gl = camera.opengl_from_opencv(pose)
    assert np.allclose(gl[:3, 3], pose[:3, 3])
    assert np.allclose(gl[:3, 2], -pose[:3, 2])  # GL looks down -z
    assert np.allclose(camera.opengl_from_opencv(gl), pose)


@dataclass
class _Inner:
    model: str = config.option("kinect_v1", "noise model", choices=["kinect_v1", "none"])


@dataclass
class _Demo:
    images: int = config.option(10, "number of images", lo=1)
    height_m: list[float] = config.option([0.5, 3.0], "camera height range, metres", lo=0.0, hi=5.0, length=2)
    inner: _Inner = config.option(_Inner(), "nested table")


def test_config_validation_names_file_and_key(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("images = 0\n")
    with pytest.raises(ConfigError, match=r"c.toml:1: key 'images' is 0; expected an integer >= 1"):
        config.load(_Demo, path)
    path.write_text("imagez = 3\n")
    with pytest.raises(ConfigError, match="unknown key 'imagez'"):
        config.load(_Demo, path)
    path.write_text("[inner]\nmodel = 'kinect_v3'\n")
    with pytest.raises(ConfigError, match=r"key 'inner.model' is 'kinect_v3'; expected one of"):
        config.load(_Demo, path)
    path.write_text("height_m = [0.5, 9.0]\n")
    with pytest.raises(ConfigError, match=r"height_m\[1\]"):
        config.load(_Demo, path)
    path.write_text("images = [\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        config.load(_Demo, path)
    with pytest.raises(ConfigError, match="not found"):
        config.load(_Demo, tmp_path / "missing.toml")


def test_config_round_trip(tmp_path):
    cfg = config.load(_Demo, None, {"images": 7, "inner.model": "none"})
    out = config.save(cfg, tmp_path / "resolved.toml")
    again = config.load(_Demo, out)
    assert again == cfg
    assert "# number of images" in out.read_text()


def _rig() -> rig.Rig:
    cams = (
        rig.CameraSpec("cam0", camera.KINECT_V1, camera.world_from_camera_look_at([3, 0, 2.5], [0, 0, 1])),
        rig.CameraSpec("cam1", camera.KINECT_V1, camera.world_from_camera_look_at([0, 3, 2.5], [0, 0, 1])),
    )
    return rig.Rig(cameras=cams, fps=30.0, reference="cam1")


def test_rig_round_trip_and_frames(tmp_path):
    r = _rig()
    rig.write_rig(tmp_path, r)
    depth = np.full((480, 640), 2.0, dtype=np.float32)
    depth[100:200, 100:200] = 0
    rig.write_frame(tmp_path, r.cameras[0], 0, depth)
    rig.write_frame(tmp_path, r.cameras[1], 0, depth)
    rig.write_frame(tmp_path, r.cameras[0], 1, depth)  # cam1 dropped frame 1
    rec = rig.Recording(tmp_path)
    assert rec.rig.reference == "cam1"
    assert np.allclose(rec.rig.cameras[0].world_from_camera, r.cameras[0].world_from_camera)
    assert len(rec) == 2
    f1 = rec.frame(1)
    assert set(f1) == {"cam0"}
    assert np.array_equal(f1["cam0"], depth)


def test_rig_errors_name_file_and_key(tmp_path):
    with pytest.raises(DataError, match="rig.json not found"):
        rig.read_rig(tmp_path)
    obj = _rig().to_json()
    del obj["cameras"][1]["fx"]
    (tmp_path / "rig.json").write_text(json.dumps(obj))
    with pytest.raises(DataError, match=r"cameras\[1\] \(camera 'cam1'\): missing required key 'fx'"):
        rig.read_rig(tmp_path)
    obj = _rig().to_json()
    obj["cameras"][0]["world_from_camera"][0][0] = 2.0
    (tmp_path / "rig.json").write_text(json.dumps(obj))
    with pytest.raises(DataError, match="not a rigid transform"):
        rig.read_rig(tmp_path)


def test_wrong_size_and_8bit_frames_are_errors_and_corrupt_png_is_skipped(tmp_path):
    import cv2

    r = _rig()
    rig.write_rig(tmp_path, r)
    (tmp_path / "cam0").mkdir()
    (tmp_path / "cam1").mkdir()
    cv2.imwrite(str(tmp_path / "cam0" / "000000.png"), np.zeros((240, 320), np.uint16))
    cv2.imwrite(str(tmp_path / "cam1" / "000000.png"), np.zeros((480, 640), np.uint8))
    (tmp_path / "cam0" / "000001.png").write_bytes(b"not a png")
    # format errors are found when the recording is opened (headers only), before any frame is used
    with pytest.raises(DataError, match="expected a 640x480 image"):
        rig.Recording(tmp_path)
    with pytest.raises(DataError, match="16-bit single-channel"):
        rig.Recording(tmp_path, cameras=["cam1"])
    cv2.imwrite(str(tmp_path / "cam0" / "000000.png"), np.zeros((480, 640), np.uint16))
    rec = rig.Recording(tmp_path, cameras=["cam0"])
    assert rec.depth("cam0", 1) is None
    assert rec.frame_counts() == {"cam0": {"dropped": 0, "unreadable": 1}}


def test_skeletons_round_trip_with_null_joints(tmp_path):
    j = np.arange(45, dtype=float).reshape(15, 3) / 10
    j[7] = np.nan
    frames = [skeletons.Frame(0, 0.0, [skeletons.Person(3, j)]), skeletons.Frame(2, 0.066, [])]
    path = skeletons.write_skeletons(tmp_path / "s.jsonl", frames)
    line = json.loads(path.read_text().splitlines()[0])
    assert line["persons"][0]["joints"][7] is None
    assert line["persons"][0]["confidence"][7] == 0.0
    back = skeletons.read_skeletons(path)
    assert [f.frame for f in back] == [0, 2]
    assert np.allclose(back[0].persons[0].joints, j, equal_nan=True)


def test_skeletons_errors_name_line(tmp_path):
    path = tmp_path / "bad.jsonl"
    path.write_text('{"frame": 0, "persons": []}\n{"frame": 0, "persons": []}\n')
    with pytest.raises(DataError, match=r"bad.jsonl:2: key 'frame' is 0; expected a frame after frame 0"):
        skeletons.read_skeletons(path)
    path.write_text('{"frame": 0, "persons": [{"id": 1, "joints": [[0,0,0]]}]}\n')
    with pytest.raises(
        DataError, match=r"bad.jsonl:1 persons\[0\]: key 'joints' is \[\[0, 0, 0\]\]; expected a list of 15 joints"
    ):
        skeletons.read_skeletons(path)
