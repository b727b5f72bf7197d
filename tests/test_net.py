"""The camera network's parts without sockets: the Tracker split, the wire format, pairing, sources, configs."""

import dataclasses
import pickle
import zlib
from dataclasses import dataclass

import numpy as np
import pytest

from depthskel.camera import Intrinsics
from depthskel.config import load
from depthskel.errors import ConfigError, DataError
from depthskel.rig import Rig
from runtime.config import RuntimeConfig
from runtime.detect import Detection
from runtime.net import wire
from runtime.net.config import MasterConfig, NodeConfig
from runtime.net.sources import RealSenseSource, import_pyrealsense2
from runtime.net.sync import FrameSync
from runtime.tracker import Tracker
from support.mannequin import Mannequin, Scene, SilhouetteClassifier, render, ring_rig

HALF_KINECT = Intrinsics(width=320, height=240, fx=262.5, fy=261.0, cx=159.5, cy=119.5)
"""A Kinect v1 at half resolution (fx != fy, as a real calibration gives)."""


def _rig(n=2, fps=10.0):
    ring = ring_rig(n, intrinsics=HALF_KINECT)
    return Rig(cameras=ring.cameras, fps=fps, reference="cam0")


def _frames(rig, k):
    scene = Scene(people=[Mannequin(-0.3 + 0.05 * k, 0.1, -90.0 + 5 * k)])
    return {c.name: render(scene, c, noise=True, random_state=k)[0] for c in rig.cameras}


@pytest.fixture(scope="module")
def detections():
    rig = _rig()
    tracker = Tracker(rig, None)
    return tracker.camera_stage("cam0", _frames(rig, 0)["cam0"])


# -- the Tracker split -----------------------------------------------------------------------------

def test_process_is_camera_stage_then_process_detections():
    """Two trackers, one through process(), one through the public halves: identical persons, every frame."""
    rig = _rig()
    whole, halves = Tracker(rig, SilhouetteClassifier()), Tracker(rig, SilhouetteClassifier())
    node = {c: Tracker(rig.subset([c]), None) for c in rig.names}  # a node's tracker: one camera, no classifier
    seen = 0
    for k in range(5):
        depth = _frames(rig, k)
        a = whole.process(depth, k, k / rig.fps)
        b = halves.process_detections({c: node[c].camera_stage(c, d) for c, d in depth.items()}, k, k / rig.fps)
        assert [p.id for p in a] == [p.id for p in b]
        for p, q in zip(a, b, strict=True):
            np.testing.assert_array_equal(p.joints, q.joints)
            seen += 1
    assert seen == 5  # the stand-in classifier is sure of the body: reported from the first frame


def test_nodes_told_the_masters_tracks_give_what_process_gives():
    """A person kept through a pose the object tests reject (the detect config swapped from frame 3 on, as in
    tests/test_detect_tracked.py): nodes that get the master's tracks of before the previous frame's person
    stages detect what process() does, frame by frame; nodes told nothing lose the person."""
    rig = _rig()
    narrow = dataclasses.replace(load(RuntimeConfig, None).detect, head_width_range=(0.02, 0.05))
    whole, halves = Tracker(rig, SilhouetteClassifier()), Tracker(rig, SilhouetteClassifier())
    told = {c: Tracker(rig.subset([c]), None) for c in rig.names}
    untold = {c: Tracker(rig.subset([c]), None) for c in rig.names}
    snapshot, lost = None, 0
    for k in range(8):
        if k == 3:
            for t in [whole, *told.values(), *untold.values()]:
                t.config.detect = narrow
        depth, t = _frames(rig, k), k / rig.fps
        a = whole.process(depth, k, t)
        dets = {c: told[c].camera_stage(c, d, snapshot, t) for c, d in depth.items()}
        lost += not any(untold[c].camera_stage(c, d) for c, d in depth.items())
        snapshot = halves.people_snapshot()  # before this frame's person stages: the nodes' next frame's
        b = halves.process_detections(dets, k, t)
        assert [p.id for p in a] == [p.id for p in b] and len(a) == 1, k
        np.testing.assert_array_equal(a[0].joints, b[0].joints)
    assert lost == 5
    with pytest.raises(ConfigError, match="frame's time"):
        told["cam0"].camera_stage("cam0", depth["cam0"], snapshot)


def test_people_messages_round_trip_and_bad_ones_are_message_errors():
    from runtime.tracker import PeopleSnapshot

    snap = PeopleSnapshot(np.array([[0.5, -1.25], [2.0, 0.0]]), np.array([[0.1, 0.0], [0.0, 0.0]]),
                          np.array([True, False]), 1.5, np.array([True, True]))
    header, arrays = wire.people_to_wire(snap, 1.6, {"cam0": 1002.5, "cam1": 1002.49})
    for_time, after, got = wire.people_from_wire(*wire.decode(wire.encode(header, arrays)))
    assert for_time == 1.6 and got.time == 1.5 and after == {"cam0": 1002.5, "cam1": 1002.49}
    for a, b in zip((got.xy, got.velocity, got.seen, got.sure), (snap.xy, snap.velocity, snap.seen, snap.sure),
                    strict=True):
        np.testing.assert_array_equal(a, b)
    _, _, none = wire.people_from_wire(*wire.decode(wire.encode(*wire.people_to_wire(PeopleSnapshot.empty(), 0.0,
                                                                                        {}))))
    assert none.time is None and none.xy.shape == (0, 2)
    with pytest.raises(wire.MessageError, match="after"):
        wire.people_from_wire(dict(header, after={"cam0": "soon"}), arrays)
    with pytest.raises(wire.MessageError, match="sure"):
        wire.people_from_wire(*wire.decode(wire.encode(header, arrays[:3] + [np.array([True])])))
    with pytest.raises(wire.MessageError, match="4"):
        wire.people_from_wire(*wire.decode(wire.encode(header, arrays[:2])))
    with pytest.raises(wire.MessageError, match="for_time"):
        wire.decode(wire.encode({"type": "people", "time": None, "after": {}}, arrays))


def test_process_detections_needs_a_classifier_and_known_cameras(detections):
    rig = _rig()
    with pytest.raises(ConfigError, match="needs a classifier"):
        Tracker(rig, None).process_detections({"cam0": detections}, 0, 0.0)
    with pytest.raises(DataError, match="camX"):
        Tracker(rig, SilhouetteClassifier()).process_detections({"camX": detections}, 0, 0.0)


# -- wire format -----------------------------------------------------------------------------------

def _frame_parts(dets, camera="cam0", codec="auto", **extra):
    entries, arrays = wire.detections_to_wire(dets)
    header = {"type": "frame", "node": "n1", "camera": camera, "frame": 7, "time": 12.5, "sent": 12.51,
              "clock": "wall", "detections": entries, **extra}
    return wire.encode(header, arrays, codec)


@pytest.mark.parametrize("codec", wire.ENCODINGS)
def test_detections_round_trip_bit_exact(detections, codec):
    assert len(detections) == 1 and len(detections[0].cloud) > 100
    parts = _frame_parts(detections, codec=codec)
    header, arrays = wire.decode(parts)
    back = wire.detections_from_wire(header["detections"], arrays, "cam0", "test")
    assert (header["frame"], header["time"]) == (7, 12.5)
    for f in dataclasses.fields(Detection):
        a, b = getattr(detections[0], f.name), getattr(back[0], f.name)
        if isinstance(a, np.ndarray):
            assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b), f.name
        else:
            assert a == b, f.name
    size = sum(len(p) for p in parts)
    raw_depth = HALF_KINECT.width * HALF_KINECT.height * 2  # the uint16 image the sensor gives
    if codec != "raw":
        assert size < raw_depth / 4


def test_auto_codec_takes_the_smaller_compression_of_each_array(detections):
    cloud = detections[0].cloud
    sizes = {c: len(wire.encode_array(cloud, c)[1]) for c in wire.ENCODINGS}
    assert sizes["auto"] == min(sizes["zlib"], sizes["shuffle-zlib"]) < sizes["raw"] == cloud.nbytes
    totals = {c: sum(len(p) for p in _frame_parts(detections, codec=c)) for c in wire.ENCODINGS}
    assert totals["auto"] <= min(totals["zlib"], totals["shuffle-zlib"])


def test_array_specs_come_from_the_detection_docstring():
    specs = wire.array_specs(Detection)
    assert specs["cloud"] == (("m", 3), "<f8")
    assert specs["points_cam"] == (("k", 3), "<f8")
    assert specs["pixels"] == (("k", 2), "<i8")
    assert specs["centroid"] == ((3,), "<f8")
    arrays = {f.name for f in dataclasses.fields(Detection) if f.type in ("np.ndarray", np.ndarray)}
    assert arrays <= set(specs), f"undocumented array fields of Detection: {arrays - set(specs)}"


def test_a_new_detection_field_travels_without_changes(detections, monkeypatch):
    """A field added to Detection (documented in the project's style) passes, and is checked, generically."""

    @dataclass
    class Wider(Detection):
        """Detection with one more field.

        Attributes
        ----------
        cloud : (m, 3) float64, metres, world frame
        points_cam : (k, 3) float64, metres, camera frame
        pixels : (k, 2) int64
        centroid : (3,) float64, metres, world frame
        pixel_depth : (k,) float32, metres
        """

        pixel_depth: np.ndarray = None
        label: str = "person"

    d = detections[0]
    wide = Wider(**{f.name: getattr(d, f.name) for f in dataclasses.fields(Detection)},
                 pixel_depth=d.points_cam[:, 2].astype(np.float32))
    monkeypatch.setattr(wire, "Detection", Wider)
    header, arrays = wire.decode(_frame_parts([wide]))
    (back,) = wire.detections_from_wire(header["detections"], arrays, "cam0", "test")
    assert back.pixel_depth.dtype == np.float32 and np.array_equal(back.pixel_depth, wide.pixel_depth)
    assert back.label == "person"
    wrong = dataclasses.replace(wide, pixel_depth=wide.pixel_depth[:-1])  # k differs from pixels' k
    header, arrays = wire.decode(_frame_parts([wrong]))
    with pytest.raises(wire.MessageError, match="size 'k'"):
        wire.detections_from_wire(header["detections"], arrays, "cam0", "test")


class _Boom:
    """Unpickling this would run os.system: it must never be unpickled."""

    def __reduce__(self):
        import os

        return (os.system, ("touch /tmp/depthskel-net-pwned",))


def _malformed(dets):
    """Messages that must each be a MessageError, with what they break."""
    good = _frame_parts(dets)
    head = wire.json.loads(good[0])

    def with_head(**changes):
        h = dict(head, **changes)
        return [wire.json.dumps(h).encode()] + good[1:]

    arrays = head["arrays"]
    bomb = zlib.compress(b"\0" * (8 << 20))
    return {
        "empty": [],
        "not JSON": [b"\xff\xfe garbage"],
        "a pickle": [pickle.dumps(_Boom())],
        "a pickle as buffer": [good[0]] + [pickle.dumps(_Boom())] + good[2:],
        "JSON list": [b"[1, 2]"],
        "other version": with_head(format="depthskel-net/0"),
        "unknown type": with_head(type="exec"),
        "missing key": [wire.json.dumps({k: v for k, v in head.items() if k != "time"}).encode()] + good[1:],
        "string frame": with_head(frame="7"),
        "NaN time": [good[0].replace(b'"time":12.5', b'"time":NaN')] + good[1:],
        "object dtype": with_head(arrays=[dict(arrays[0], dtype="|O")] + arrays[1:]),
        "big-endian": with_head(arrays=[dict(arrays[0], dtype=">f8")] + arrays[1:]),
        "wrong shape": with_head(arrays=[dict(arrays[0], shape=[arrays[0]["shape"][0] + 1, 3])] + arrays[1:]),
        "negative shape": with_head(arrays=[dict(arrays[0], shape=[-1, 3])] + arrays[1:]),
        "huge shape": with_head(arrays=[dict(arrays[0], shape=[1 << 40, 3])] + arrays[1:]),
        "zip bomb": [wire.json.dumps(dict(head, arrays=[dict(arrays[0], shape=[10, 3])] + arrays[1:])).encode(),
                     bomb] + good[2:],
        "corrupt zlib": [good[0], good[1][:10]] + good[2:],
        "missing buffer": good[:-1],
        "extra buffer": good + [b"x"],
        "unknown codec": with_head(arrays=[dict(arrays[0], codec="pickle")] + arrays[1:]),
        "header too large": [b" " * (wire.MAX_HEADER_BYTES + 1)],
    }


@pytest.mark.parametrize("case", list(_malformed([Detection("cam0", np.zeros((2, 3)), np.zeros((2, 3)),
                                                            np.zeros((2, 2), np.int64), np.zeros(3), 1.7)])))
def test_malformed_messages_are_message_errors(detections, case):
    parts = _malformed(detections)[case]
    with pytest.raises(wire.MessageError):
        header, arrays = wire.decode(parts)
        wire.detections_from_wire(header["detections"], arrays, "cam0", "test")
    import os

    assert not os.path.exists("/tmp/depthskel-net-pwned")


def _decoded(dets, camera="cam0"):
    header, arrays = wire.decode(_frame_parts(dets, camera=camera))
    return header, arrays


@pytest.mark.parametrize("change, match", [
    (lambda d: dataclasses.replace(d, camera="cam1"), "camera 'cam1' in a message of camera 'cam0'"),
    (lambda d: dataclasses.replace(d, cloud=d.cloud[:, :2].copy()), "field 'cloud'"),
    (lambda d: dataclasses.replace(d, pixels=d.pixels.astype(np.float64)), "field 'pixels'"),
    (lambda d: dataclasses.replace(d, points_cam=d.points_cam[:-1]), "size 'k'"),
    (lambda d: dataclasses.replace(d, cloud=np.where(d.cloud > 1, np.nan, d.cloud)), "non-finite"),
    (lambda d: dataclasses.replace(d, height="tall"), "expected a finite number"),
    (lambda d: dataclasses.replace(d, descriptors={"top": [1, 2]}), "expected a number"),
])
def test_detection_fields_are_checked(detections, change, match):
    with pytest.raises(wire.MessageError, match=match):
        header, arrays = _decoded([change(detections[0])])
        wire.detections_from_wire(header["detections"], arrays, "cam0", "test")


def test_detection_entries_from_another_version_are_rejected(detections):
    header, arrays = _decoded(detections)
    entry = header["detections"][0]
    entry["fields"]["colour"] = "red"
    del entry["fields"]["height"]
    with pytest.raises(wire.MessageError, match=r"unknown \['colour'\], missing \['height'\]"):
        wire.detections_from_wire(header["detections"], arrays, "cam0", "test")
    header, arrays = _decoded(detections)
    header["detections"][0]["arrays"]["points_cam"] = header["detections"][0]["arrays"]["cloud"]
    with pytest.raises(wire.MessageError, match="not a free array"):
        wire.detections_from_wire(header["detections"], arrays, "cam0", "test")


# -- pairing -----------------------------------------------------------------------------------------

def test_sync_rules_by_hand():
    """30 fps, tolerance 10 ms: a set is ready when complete, when every missing camera moved on, or after max_wait."""
    s = FrameSync(tolerance=0.010, max_wait=0.5)
    live = {"cam0", "cam1"}
    s.add("cam0", 1.0000, "a", now=0.00)
    s.add("cam1", 1.0040, "b", now=0.01)  # 4 ms apart: one frame
    (first,) = s.ready(live, now=0.01)
    assert first.frames == {"cam0": "a", "cam1": "b"} and first.anchor == 1.0
    s.add("cam0", 1.0333, "a2", now=0.02)
    assert s.ready(live, now=0.03) == []  # waiting for cam1's frame of 1.0333
    s.add("cam1", 1.0667, "b3", now=0.05)  # cam1 dropped 1.0333 and moved on
    (second,) = s.ready(live, now=0.05)
    assert second.frames == {"cam0": "a2"}
    assert s.add("cam1", 1.0340, "b2-late", now=0.06) == "late"
    s.add("cam0", 1.0667, "a3", now=0.06)
    assert s.add("cam0", 1.0670, "a3-again", now=0.06) == "duplicate"
    (third,) = s.ready(live, now=0.06)
    assert third.frames == {"cam0": "a3", "cam1": "b3"}
    s.add("cam0", 1.1000, "a4", now=1.00)  # cam1 stalls: cam0's frame waits max_wait, no longer
    assert s.ready(live, now=1.49) == []
    (fourth,) = s.ready(live, now=1.50)
    assert fourth.frames == {"cam0": "a4"}
    s.add("cam0", 1.1333, "a5", now=1.6)
    (fifth,) = s.ready({"cam0"}, now=1.6)  # cam1 lost: not awaited at all
    assert fifth.frames == {"cam0": "a5"}
    assert s.counts["late"] == 1 and s.counts["late:cam1"] == 1 and s.counts["duplicate"] == 1
    s.add("cam0", 1.1667, "a6", now=2.0, patient=True)  # a free-running replay: cam1 is behind, not late
    assert s.ready(live, now=100.0) == []
    s.add("cam1", 1.1667, "b6", now=100.0, patient=True)
    (sixth,) = s.ready(live, now=100.0)
    assert sixth.frames == {"cam0": "a6", "cam1": "b6"}


# -- sources -----------------------------------------------------------------------------------------

class FakeRealSense:
    """A stand-in for the pyrealsense2 module at its API boundary: one device giving fixed depth frames.

    Frames are given at ``fps`` (on a fixed schedule from the first), stamped with the host's clock + ``shift``
    in milliseconds in the
    ``domain`` timestamp domain; after the last frame ``wait_for_frames`` times out as the SDK does
    (RuntimeError) and ``exhausted`` is set.
    """

    class stream:
        depth = "stream.depth"

    class format:
        z16 = "format.z16"

    class timestamp_domain:
        hardware_clock, system_time, global_time = "hardware_clock", "system_time", "global_time"

    def __init__(self, frames_units, intrinsics, scale, fps=10.0, domain="global_time", shift_s=0.0, serial="123"):
        import threading

        self.frames_units, self.intrinsics, self.scale, self.fps = frames_units, intrinsics, scale, fps
        self.domain, self.shift_s, self.serial = domain, shift_s, serial
        self.requests = []
        self.stopped = False
        self.exhausted = threading.Event()
        rs = self

        class config:
            def __init__(self):
                self.device, self.streams = None, []

            def enable_device(self, serial):
                self.device = serial

            def enable_stream(self, *args):
                self.streams.append(args)

        class pipeline:
            def __init__(self):
                self.k = 0

            def start(self, cfg):
                rs.requests.append((cfg.device, cfg.streams))
                i = rs.intrinsics
                if cfg.device not in (None, rs.serial):
                    raise RuntimeError("No device connected")
                if cfg.streams != [(rs.stream.depth, i.width, i.height, rs.format.z16, int(rs.fps))]:
                    raise RuntimeError("Couldn't resolve requests")
                return _Obj(get_device=lambda: _Obj(first_depth_sensor=lambda: _Obj(get_depth_scale=lambda: rs.scale)),
                            get_stream=lambda s: _Obj(as_video_stream_profile=lambda: _Obj(get_intrinsics=lambda: _Obj(
                                width=i.width, height=i.height, fx=i.fx, fy=i.fy, ppx=i.cx, ppy=i.cy))))

            def wait_for_frames(self, timeout_ms):
                import time

                if self.k >= len(rs.frames_units):
                    rs.exhausted.set()
                    time.sleep(timeout_ms / 1000)
                    raise RuntimeError(f"Frame didn't arrive within {timeout_ms}")
                self.t0 = getattr(self, "t0", None) or time.time()
                time.sleep(max(0.0, self.t0 + self.k / rs.fps - time.time()))  # a fixed frame clock
                units, k = rs.frames_units[self.k], self.k
                self.k += 1
                stamp = (time.time() + rs.shift_s) * 1000.0
                depth = _Obj(get_data=lambda: units, get_timestamp=lambda: stamp, get_frame_number=lambda: 1000 + k,
                             get_frame_timestamp_domain=lambda: rs.domain, __bool__=lambda: True)
                return _Obj(get_depth_frame=lambda: depth)

            def stop(self):
                rs.stopped = True

        self.config, self.pipeline = config, pipeline


class _Obj:
    def __init__(self, **attrs):
        for k, v in attrs.items():
            setattr(self, k, v)

    def __bool__(self):
        return True


def test_realsense_source_reads_intrinsics_scale_and_timestamps():
    import time

    intr = Intrinsics(width=320, height=240, fx=300.2, fy=299.1, cx=161.3, cy=118.7)
    units = [np.full((240, 320), 8000, np.uint16), np.zeros((240, 320), np.uint16)]
    fake = FakeRealSense(units, intr, scale=0.00025, fps=30.0)  # an L515: 0.25 mm units
    src = RealSenseSource("123", 320, 240, 30.0, rs=fake)
    assert fake.requests == [("123", [("stream.depth", 320, 240, "format.z16", 30)])]
    assert (src.intrinsics.fx, src.intrinsics.cy, src.intrinsics.depth_scale) == (300.2, 118.7, 0.00025)
    t0 = time.time()
    frames = []
    for f in src.frames(start=t0 - 1.0, clock=time.time):
        frames.append(f)
        if len(frames) == 2:
            break
    assert [f.index for f in frames] == [1000, 1001]
    assert frames[0].depth.dtype == np.float32 and np.allclose(frames[0].depth, 2.0)  # 8000 x 0.25 mm
    assert t0 <= frames[0].time <= time.time()
    src.close()
    assert fake.stopped
    fake = FakeRealSense(units, intr, scale=0.001, fps=30.0, domain="hardware_clock", shift_s=-1e6)
    f = next(RealSenseSource("", 320, 240, 30.0, rs=fake).frames(start=0.0, clock=lambda: 42.0))
    assert f.time == 42.0  # a device clock is not the host's: the arrival time is used
    with pytest.raises(DataError, match="cannot start a 640x480 depth stream"):
        RealSenseSource("123", 640, 480, 30.0, rs=fake)


def test_missing_pyrealsense2_says_how_to_install(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "pyrealsense2", None)  # import fails as when not installed
    with pytest.raises(ConfigError, match=r"pip install 'depthskel\[realsense\]'"):
        import_pyrealsense2()


# -- configs -----------------------------------------------------------------------------------------

@pytest.mark.parametrize("cls, overrides, match", [
    (NodeConfig, {"connect": "127.0.0.1:5555", "replay": "r", "camera": "c"}, "key 'connect'"),
    (NodeConfig, {"connect": "tcp://h:70000", "replay": "r", "camera": "c"}, "key 'connect'"),
    (NodeConfig, {"camera": "c"}, "exactly one source"),
    (NodeConfig, {"replay": "r", "realsense": True, "camera": "c"}, "exactly one source"),
    (NodeConfig, {"replay": "r"}, "key 'camera'"),
    (MasterConfig, {"bind": "tcp://*"}, "key 'bind'"),
    (MasterConfig, {"runtime.method": "single-raw"}, "single-raw needs depth images"),
    (MasterConfig, {"sync_tolerance": 0.0}, "key 'sync_tolerance'"),
])
def test_bad_configs_are_clear_errors(cls, overrides, match):
    with pytest.raises(ConfigError, match=match):
        load(cls, None, overrides)
