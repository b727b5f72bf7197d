"""``runtime import``: bags written here by ``rosbags`` itself, TUM folders, OpenCV YAML calibration.

The source is a small mannequin recording (two Kinect-v1-sized cameras with
fx != fy, three frames, one person). Each import must give back the same
depth units, intrinsics and poses, and track to the same skeletons.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from depthskel.camera import invert_rigid
from depthskel.config import load
from depthskel.errors import DataError
from depthskel.io import read_depth_png, write_depth_png
from depthskel.rig import Recording, frame_path
from depthskel.skeletons import read_skeletons
from runtime.formats.importing import ImportConfig, pair_frames
from runtime.formats.importing import main as import_main
from support.fixtures import SKEWED_KINECT
from support.mannequin import (
    Mannequin,
    Scene,
    SilhouetteClassifier,
    ring_rig,
    write_recording,
)

INTR = SKEWED_KINECT
FPS = 30.0
T0 = 1_700_000_000 * 10**9
"""ns: start time of the test bags (a plausible wall-clock epoch)."""
OPTICAL_FROM_LINK = np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1.0]])
"""REP 103: a camera's optical frame (z forward, x right) from its link frame (x forward, y left, z up)."""


@pytest.fixture(scope="module")
def source(tmp_path_factory) -> Path:
    """A three-frame recording of one mannequin walking past two cameras."""
    rig = ring_rig(2, radius=3.2, intrinsics=INTR)
    scenes = [Scene(people=[Mannequin(x=0.1 * i, y=0.05 * i, yaw_deg=30.0, arm_abduction_deg=25.0)])
              for i in range(3)]
    return write_recording(tmp_path_factory.mktemp("src") / "rec", rig, scenes, noise=True, random_state=3)


# -- bags written by rosbags ------------------------------------------------------------------------
def _typestore(ros1: bool):
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if ros1:  # the ROS 1 store lacks tf2_msgs
        ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    return ts


def _header(ts, ros1, stamp, frame_id):
    T = ts.types
    time = T["builtin_interfaces/msg/Time"](sec=stamp // 10**9, nanosec=stamp % 10**9)
    if ros1:
        return T["std_msgs/msg/Header"](seq=0, stamp=time, frame_id=frame_id)
    return T["std_msgs/msg/Header"](stamp=time, frame_id=frame_id)


def _image(ts, ros1, stamp, frame_id, units, encoding):
    if encoding == "16UC1":
        data = units.astype("<u2")
    else:
        data = (units.astype(np.float32) * np.float32(0.001)).astype("<f4")
        data[units == 0] = np.nan  # float depth marks no measurement with NaN
    h, w = units.shape
    return ts.types["sensor_msgs/msg/Image"](
        header=_header(ts, ros1, stamp, frame_id), height=h, width=w, encoding=encoding, is_bigendian=0,
        step=w * data.itemsize, data=np.frombuffer(data.tobytes(), np.uint8))


def _camera_info(ts, ros1, stamp, frame_id, intr):
    T = ts.types
    k = np.array([intr.fx, 0, intr.cx, 0, intr.fy, intr.cy, 0, 0, 1.0])
    p = np.array([intr.fx, 0, intr.cx, 0, 0, intr.fy, intr.cy, 0, 0, 0, 1.0, 0])
    roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    mats = {"D": np.zeros(5), "K": k, "R": np.eye(3).ravel(), "P": p}
    if not ros1:
        mats = {key.lower(): v for key, v in mats.items()}
    return T["sensor_msgs/msg/CameraInfo"](header=_header(ts, ros1, stamp, frame_id), height=intr.height,
                                           width=intr.width, distortion_model="plumb_bob", binning_x=0,
                                           binning_y=0, roi=roi, **mats)


def _tf(ts, ros1, stamp, links):
    from scipy.spatial.transform import Rotation

    T = ts.types
    out = []
    for parent, child, m in links:
        q = Rotation.from_matrix(m[:3, :3]).as_quat()
        tr = T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=m[0, 3], y=m[1, 3], z=m[2, 3]),
            rotation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]))
        out.append(T["geometry_msgs/msg/TransformStamped"](header=_header(ts, ros1, stamp, parent),
                                                           child_frame_id=child, transform=tr))
    return T["tf2_msgs/msg/TFMessage"](transforms=out)


def rig_links(rig, world="world"):
    """tf links world -> base -> <cam>_link -> <cam>_depth_optical_frame giving the rig's poses."""
    world_from_base = np.eye(4)
    world_from_base[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    world_from_base[:3, 3] = (0.4, -0.2, 0.0)
    links = [(world, "base", world_from_base)]
    for cam in rig.cameras:
        link_from_optical = invert_rigid(OPTICAL_FROM_LINK)
        base_from_link = invert_rigid(world_from_base) @ cam.world_from_camera @ invert_rigid(link_from_optical)
        links += [("base", f"{cam.name}_link", base_from_link),
                  (f"{cam.name}_link", f"{cam.name}_depth_optical_frame", link_from_optical)]
    return links


def write_bag(path: Path, rec: Recording, *, ros1: bool, encoding: str = "16UC1", storage: str = "sqlite3",
              links=None, info: bool = True, stamps=None, tf_topic: str = "/tf_static", skip=()) -> Path:
    """Write a recording as a ROS bag: /<cam>/depth/image_raw, /<cam>/depth/camera_info, /tf_static.

    ``stamps[cam][i]`` overrides the header stamp (ns) of frame i; ``skip`` lists (cam, i) left out.
    """
    ts = _typestore(ros1)
    links = rig_links(rec.rig) if links is None else links
    if ros1:
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
        ser = ts.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(path, version=9, storage_plugin=plugin)
        ser = ts.serialize_cdr
    with writer:
        conns = {}

        def put(topic, msgtype, msg, stamp):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conns[topic], stamp, ser(msg, msgtype))

        if links:
            put(tf_topic, "tf2_msgs/msg/TFMessage", _tf(ts, ros1, T0, links), T0)
        for i in range(rec.n_frames):
            for cam in rec.rig.cameras:
                if (cam.name, i) in skip:
                    continue
                received = T0 + round(i * 1e9 / FPS) + 1000  # bag time: when it was recorded, increasing
                stamp = stamps[cam.name][i] if stamps else received - 1000  # header stamp: when it was measured
                units = read_depth_png(frame_path(rec.folder, cam.name, i))
                frame_id = f"{cam.name}_depth_optical_frame"
                put(f"/{cam.name}/depth/image_raw", "sensor_msgs/msg/Image",
                    _image(ts, ros1, stamp, frame_id, units, encoding), received)
                if info:
                    put(f"/{cam.name}/depth/camera_info", "sensor_msgs/msg/CameraInfo",
                        _camera_info(ts, ros1, stamp, frame_id, cam.intrinsics), received)
    return path


def run_import(fmt, sources, out, **kw) -> dict:
    overrides = {"format": fmt, "sources": [str(s) for s in sources], "out": str(out), **kw}
    return import_main(load(ImportConfig, None, overrides), progress=False)


def assert_same_recording(a: Path, b: Path, scale_factor: float = 1.0):
    """Same cameras, intrinsics, poses and depth in metres (units may differ by a scale)."""
    ra, rb = Recording(a), Recording(b)
    assert ra.n_frames == rb.n_frames
    assert ra.rig.names == rb.rig.names
    for ca, cb in zip(ra.rig.cameras, rb.rig.cameras, strict=True):
        ia, ib = ca.intrinsics, cb.intrinsics
        assert (ia.width, ia.height, ia.fx, ia.fy, ia.cx, ia.cy) == (ib.width, ib.height, ib.fx, ib.fy, ib.cx, ib.cy)
        np.testing.assert_allclose(cb.world_from_camera, ca.world_from_camera, atol=1e-9)
        for i in range(ra.n_frames):
            ua = read_depth_png(frame_path(a, ca.name, i)).astype(np.int64)
            ub = read_depth_png(frame_path(b, cb.name, i)).astype(np.int64)
            np.testing.assert_array_equal(np.round(ub * scale_factor).astype(np.int64), ua)


def track_skeletons(rec: Path, out: Path):
    from runtime.config import RuntimeConfig
    from runtime.track import main as track_main

    cfg = load(RuntimeConfig, None, {"recording": str(rec), "out": str(out), "camera_threads": 1})
    track_main(cfg, classifier=SilhouetteClassifier())
    return read_skeletons(out / "skeletons.jsonl")


def max_skeleton_difference(a, b) -> float:
    assert [f.frame for f in a] == [f.frame for f in b]
    worst = 0.0
    for fa, fb in zip(a, b, strict=True):
        assert [p.id for p in fa.persons] == [p.id for p in fb.persons]
        for pa, pb in zip(fa.persons, fb.persons, strict=True):
            assert np.array_equal(np.isfinite(pa.joints), np.isfinite(pb.joints))
            ok = np.isfinite(pa.joints)
            worst = max(worst, float(np.abs(pa.joints[ok] - pb.joints[ok]).max(initial=0.0)))
    return worst


@pytest.fixture(scope="module")
def source_skeletons(source, tmp_path_factory):
    frames = track_skeletons(source, tmp_path_factory.mktemp("track_src"))
    assert sum(len(f.persons) for f in frames) >= 2  # the person is tracked (birth after 2 hits)
    return frames


CASES = [  # (ROS 1?, encoding, ROS 2 storage)
    (True, "16UC1", None),
    (True, "32FC1", None),
    (False, "16UC1", "sqlite3"),
    (False, "32FC1", "mcap"),
]


@pytest.mark.parametrize("ros1,encoding,storage", CASES, ids=["ros1-16UC1", "ros1-32FC1", "ros2-sqlite3-16UC1",
                                                              "ros2-mcap-32FC1"])
def test_bag_imports_losslessly_and_tracks_the_same(tmp_path, source, source_skeletons, ros1, encoding, storage):
    bag = write_bag(tmp_path / ("in.bag" if ros1 else "in_bag"), Recording(source), ros1=ros1, encoding=encoding,
                    storage=storage or "sqlite3")
    result = run_import("rosbag", [bag], tmp_path / "rec")
    assert result["frames"] == 3 and result["dropped"] == {"cam0": 0, "cam1": 0}
    rig = Recording(tmp_path / "rec").rig
    assert [c.intrinsics.depth_scale for c in rig.cameras] == [0.001, 0.001]  # whole mm: lossless at 1 mm
    assert abs(rig.fps - FPS) < 1e-6
    assert_same_recording(source, tmp_path / "rec")
    meta = json.loads((tmp_path / "rec" / "import.json").read_text())
    assert meta["cameras"]["cam1"]["source"] == "/cam1/depth/image_raw"
    assert meta["cameras"]["cam1"]["frame_id"] == "cam1_depth_optical_frame"
    assert (tmp_path / "rec" / "import.toml").is_file()
    diff = max_skeleton_difference(source_skeletons, track_skeletons(tmp_path / "rec", tmp_path / "trk"))
    assert diff < 1e-3


def test_pairing_by_timestamp_counts_dropped_frames(tmp_path, source):
    """cam1 runs 9 ms late (within half a frame), misses frame 1, and the tolerance decides pairing."""
    late = 9_000_000
    stamps = {"cam0": [T0 + int(i * 1e9 / FPS) for i in range(3)],
              "cam1": [T0 + int(i * 1e9 / FPS) + late for i in range(3)]}
    bag = write_bag(tmp_path / "b.bag", Recording(source), ros1=True, stamps=stamps, skip=[("cam1", 1)])
    result = run_import("rosbag", [bag], tmp_path / "rec")
    assert result["frames"] == 3
    assert result["dropped"] == {"cam0": 0, "cam1": 1}
    assert not frame_path(tmp_path / "rec", "cam1", 1).exists()
    assert frame_path(tmp_path / "rec", "cam1", 2).exists()
    # 5 ms tolerance: cam1's frames are never paired, each becomes a frame of its own
    result = run_import("rosbag", [bag], tmp_path / "rec5", sync_tolerance=0.005)
    assert result["frames"] == 5 and result["dropped"] == {"cam0": 2, "cam1": 3}


def test_pair_frames_by_hand():
    times, group_of = pair_frames({"a": np.array([0, 100, 200]), "b": np.array([10, 150, 205])}, 20)
    # b@150 is 50 after a@100: its own frame
    assert times.tolist() == [0, 100, 150, 200]
    assert group_of["a"].tolist() == [0, 1, 3] and group_of["b"].tolist() == [0, 2, 3]


def test_tum_folders_and_opencv_calibration(tmp_path, source, source_skeletons):
    """TUM folders (5000 units per metre) of each camera, poses and intrinsics from an OpenCV YAML file."""
    import cv2

    rec = Recording(source)
    folders = []
    for k, cam in enumerate(rec.rig.cameras):
        folder = tmp_path / cam.name
        lines = ["# depth maps", "# timestamp filename"]
        for i in range(rec.n_frames):
            mm = read_depth_png(frame_path(source, cam.name, i))
            stamp = f"{1305031102 + i // 30}.{(i % 30) * 33333 + k * 1000:06d}"
            write_depth_png(folder / "depth" / f"{stamp}.png", (mm.astype(np.uint32) * 5).astype(np.uint16))
            lines.append(f"{stamp} depth/{stamp}.png")
        (folder / "depth.txt").write_text("\n".join(lines) + "\n")
        folders.append(folder)
    calib = tmp_path / "calib.yaml"
    fs = cv2.FileStorage(str(calib), cv2.FILE_STORAGE_WRITE)
    fs.startWriteStruct("cameras", cv2.FILE_NODE_MAP)
    for k, cam in enumerate(rec.rig.cameras):
        fs.startWriteStruct(cam.name, cv2.FILE_NODE_MAP)
        fs.write("image_width", cam.intrinsics.width)
        fs.write("image_height", cam.intrinsics.height)
        fs.write("camera_matrix", cam.intrinsics.matrix)
        camera_from_world = invert_rigid(cam.world_from_camera)
        if k == 0:  # one camera as a 4x4, the other as OpenCV's rvec/tvec
            fs.write("world_from_camera", cam.world_from_camera)
        else:
            fs.write("rvec", cv2.Rodrigues(camera_from_world[:3, :3])[0])
            fs.write("tvec", camera_from_world[:3, 3].reshape(3, 1))
        fs.endWriteStruct()
    fs.endWriteStruct()
    fs.release()
    result = run_import("tum", folders, tmp_path / "rec", calibration=str(calib))
    assert result["frames"] == 3 and not result["warnings"]
    rig = Recording(tmp_path / "rec").rig
    assert [c.intrinsics.depth_scale for c in rig.cameras] == [0.0002, 0.0002]
    assert_same_recording(source, tmp_path / "rec", scale_factor=0.2)
    diff = max_skeleton_difference(source_skeletons, track_skeletons(tmp_path / "rec", tmp_path / "trk"))
    assert diff < 1e-3


def test_tum_without_calibration_warns_and_uses_defaults(tmp_path, source):
    folder = tmp_path / "kinect"
    units = read_depth_png(frame_path(source, "cam0", 0))
    write_depth_png(folder / "depth" / "1305031102.175304.png", units)
    write_depth_png(folder / "depth" / "1305031102.211214.png", units)
    result = run_import("tum", [folder], tmp_path / "rec")
    assert result["warnings"] == {"default intrinsics": 1, "no pose": 1}
    cam = Recording(tmp_path / "rec").rig.cameras[0]
    assert cam.name == "kinect" and (cam.intrinsics.fx, cam.intrinsics.cx) == (525.0, 319.5)
    assert abs(Recording(tmp_path / "rec").rig.fps - 1 / 0.035910) < 1e-3


# -- bad input --------------------------------------------------------------------------------------
def _nothing_written(tmp_path: Path, out: Path) -> None:
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if ".importing-" in p.name]


def test_bag_without_depth_topics(tmp_path, source):
    rec = Recording(source)
    bag = write_bag(tmp_path / "b.bag", rec, ros1=True, info=False, links=[])
    # rewrite as a bag of camera infos only: no Image topic at all
    bag2 = tmp_path / "info_only.bag"
    ts = _typestore(True)
    from rosbags.rosbag1 import Writer

    with Writer(bag2) as w:
        c = w.add_connection("/cam0/depth/camera_info", "sensor_msgs/msg/CameraInfo", typestore=ts)
        w.write(c, T0, ts.serialize_ros1(_camera_info(ts, True, T0, "cam0", INTR), "sensor_msgs/msg/CameraInfo"))
    with pytest.raises(DataError, match="no depth image topic"):
        run_import("rosbag", [bag2], tmp_path / "out")
    _nothing_written(tmp_path, tmp_path / "out")
    # depth topics without CameraInfo: skipped (counted) by default, so none is left
    with pytest.raises(DataError, match="no depth image topic"):
        run_import("rosbag", [bag], tmp_path / "out")
    _nothing_written(tmp_path, tmp_path / "out")


def test_topic_without_camera_info(tmp_path, source):
    bag = write_bag(tmp_path / "b.bag", Recording(source), ros1=True, info=False)
    with pytest.raises(DataError, match=r"'/cam0/depth/image_raw' has no sensor_msgs/CameraInfo"):
        run_import("rosbag", [bag], tmp_path / "out", topics=["/cam0/depth/image_raw"])
    _nothing_written(tmp_path, tmp_path / "out")


def test_missing_transform_and_unknown_frames(tmp_path, source):
    rec = Recording(source)
    no_tf = write_bag(tmp_path / "no_tf.bag", rec, ros1=True, links=[])
    with pytest.raises(DataError, match=r"no /tf_static or /tf transforms.*--calibration"):
        run_import("rosbag", [no_tf], tmp_path / "out")
    links = [link for link in rig_links(rec.rig) if link[1] != "cam1_link"]  # cam1 hangs off nothing
    broken = write_bag(tmp_path / "broken.bag", rec, ros1=True, links=links)
    with pytest.raises(DataError, match=r"no chain of transforms between 'world' and 'cam1_depth_optical_frame'"):
        run_import("rosbag", [broken], tmp_path / "out")
    links = [link for link in rig_links(rec.rig) if "cam1" not in link[1]]  # cam1's frame is in no transform
    unknown = write_bag(tmp_path / "unknown.bag", rec, ros1=True, links=links)
    with pytest.raises(DataError, match=r"frame id 'cam1_depth_optical_frame' is not in the tf tree"):
        run_import("rosbag", [unknown], tmp_path / "out")
    with pytest.raises(DataError, match=r"world frame 'map' is not in the tf tree"):
        run_import("rosbag", [write_bag(tmp_path / "ok.bag", rec, ros1=True)], tmp_path / "out", world_frame="map")
    _nothing_written(tmp_path, tmp_path / "out")


def test_timestamps_going_backwards_are_counted(tmp_path, source):
    step = int(1e9 / FPS)
    stamps = {"cam0": [T0, T0 + step, T0 + 2 * step], "cam1": [T0, T0 + 2 * step, T0 + step]}
    bag = write_bag(tmp_path / "b.bag", Recording(source), ros1=True, stamps=stamps)
    result = run_import("rosbag", [bag], tmp_path / "rec")
    assert result["warnings"]["timestamps backwards"] == 1
    assert result["images"] == {"cam0": 3, "cam1": 2} and result["dropped"] == {"cam0": 0, "cam1": 1}
    # the image that went back in time (source frame 2 of cam1, stamped as frame 1) is dropped
    assert not frame_path(tmp_path / "rec", "cam1", 1).exists()


def test_failure_midway_leaves_nothing(tmp_path, source):
    """A camera info that disagrees with its images: found while writing, and the staging folder goes."""
    rec = Recording(source)
    bag = write_bag(tmp_path / "b.bag", rec, ros1=True)
    calib = tmp_path / "c.yaml"
    calib.write_text("%YAML:1.0\n---\ncameras:\n  cam0:\n    image_width: 320\n    image_height: 240\n"
                     "    camera_matrix: !!opencv-matrix\n      rows: 3\n      cols: 3\n      dt: d\n"
                     "      data: [262.5, 0., 159.5, 0., 262.5, 119.5, 0., 0., 1.]\n")
    with pytest.raises(DataError, match="calibrated at 320x240 but its images are 640x480"):
        run_import("rosbag", [bag], tmp_path / "out", calibration=str(calib))
    _nothing_written(tmp_path, tmp_path / "out")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_text("mine")
    with pytest.raises(DataError, match="not an empty folder"):
        run_import("rosbag", [bag], tmp_path / "full")
    assert (tmp_path / "full" / "keep.txt").read_text() == "mine"


def test_realsense_bag_layout_and_depth_units(tmp_path, source):
    """A RealSense-style ROS 1 bag: its topic names, 0.1 mm depth units; the pose from an OpenPTrack file."""
    from rosbags.rosbag1 import Writer
    from scipy.spatial.transform import Rotation

    rec = Recording(source)
    cam = rec.rig.camera("cam0")
    ts = _typestore(True)
    base = "/device_0/sensor_0"
    with Writer(tmp_path / "rs.bag") as w:
        conns = {}

        def put(topic, msgtype, msg, stamp):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=ts)
            w.write(conns[topic], stamp, ts.serialize_ros1(msg, msgtype))

        put(f"{base}/option/Depth Units/value", "std_msgs/msg/Float32", ts.types["std_msgs/msg/Float32"](data=0.0001),
            T0)
        for i in range(rec.n_frames):
            stamp = T0 + round(i * 1e9 / FPS)
            units = read_depth_png(frame_path(source, "cam0", i)) * np.uint16(10)  # mm -> 0.1 mm
            put(f"{base}/Depth_0/image/data", "sensor_msgs/msg/Image",
                _image(ts, True, stamp, "0", units, "16UC1"), stamp)
            put(f"{base}/Depth_0/info/camera_info", "sensor_msgs/msg/CameraInfo",
                _camera_info(ts, True, stamp, "0", cam.intrinsics), stamp)
    pose = cam.world_from_camera
    q = Rotation.from_matrix(pose[:3, :3]).as_quat().tolist()
    t = pose[:3, 3].tolist()
    calib = tmp_path / "camera_poses.yaml"
    calib.write_text("# OpenPTrack opt_calibration\ncalibration_id: 0\nposes:\n  device_0:\n"
                     f"    translation: {{x: {t[0]!r}, y: {t[1]!r}, z: {t[2]!r}}}\n"
                     f"    rotation: {{x: {q[0]!r}, y: {q[1]!r}, z: {q[2]!r}, w: {q[3]!r}}}\n")
    result = run_import("realsense", [tmp_path / "rs.bag"], tmp_path / "rec", calibration=str(calib))
    assert result["frames"] == 3 and not result["warnings"]
    got = Recording(tmp_path / "rec").rig.camera("device_0")
    assert got.intrinsics.depth_scale == 0.0001
    np.testing.assert_allclose(got.world_from_camera, pose, atol=1e-9)
    for i in range(3):
        np.testing.assert_array_equal(read_depth_png(frame_path(tmp_path / "rec", "device_0", i)),
                                      read_depth_png(frame_path(source, "cam0", i)) * np.uint16(10))
    # without the calibration: no pose, a counted warning, the identity written
    result = run_import("realsense", [tmp_path / "rs.bag"], tmp_path / "rec2")
    assert result["warnings"] == {"no pose": 1}


def test_opencv_yaml_bad_entries(tmp_path, source):
    bag = write_bag(tmp_path / "b.bag", Recording(source), ros1=True)
    calib = tmp_path / "c.yaml"
    calib.write_text("%YAML:1.0\n---\ncameras:\n  cam7:\n    world_from_camera: !!opencv-matrix\n      rows: 4\n"
                     "      cols: 4\n      dt: d\n"
                     "      data: [1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1.]\n")
    match = r"camera 'cam7' matches no camera; cameras are cam0 \(cam0_depth_optical_frame\)"
    with pytest.raises(DataError, match=match):
        run_import("rosbag", [bag], tmp_path / "out", calibration=str(calib))
    calib.write_text(calib.read_text().replace("cam7", "cam0").replace("[1., 0.", "[2., 0."))
    with pytest.raises(DataError, match=r"cameras.cam0.world_from_camera: not a rigid transform"):
        run_import("rosbag", [bag], tmp_path / "out", calibration=str(calib))
    _nothing_written(tmp_path, tmp_path / "out")


def test_float_depth_scale_and_rounding_by_hand():
    from runtime.formats.rosbag import choose_float_scale, metres_to_units

    whole_mm = np.array([[1.234, 2.5], [np.nan, 0.0]], np.float32)
    assert choose_float_scale(whole_mm) == 0.001
    fine = np.array([[1.23456, 2.5], [6.0, 0.0]], np.float32)
    assert choose_float_scale(fine) == 0.0001
    units, err, over = metres_to_units(np.array([[1.23456, np.nan], [7.0, -1.0]], np.float32), 0.0001)
    # 1.23456 m -> 12346 units (0.04 mm off); NaN and negative -> 0; 7 m is beyond 65535 x 0.1 mm -> 0, counted
    assert units.tolist() == [[12346, 0], [0, 0]] and over == 1
    assert abs(err - 0.00004) < 1e-6


def test_poses_from_dynamic_tf(tmp_path, source):
    """Transforms on /tf (not /tf_static) give the same poses."""
    bag = write_bag(tmp_path / "in_bag", Recording(source), ros1=False, tf_topic="/tf")
    run_import("rosbag", [bag], tmp_path / "rec")
    for a, b in zip(Recording(source).rig.cameras, Recording(tmp_path / "rec").rig.cameras, strict=True):
        np.testing.assert_allclose(b.world_from_camera, a.world_from_camera, atol=1e-9)
