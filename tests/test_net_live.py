"""The camera network on localhost (127.0.0.1 only): a master and one node per camera, with faults.

Nodes run as their own processes (``runtime node``), replaying a recording made here in real time; the
master runs in a thread of the test (with the stand-in classifier) so that its summary can be read. Every
wait is bounded.
"""

import dataclasses
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from test_net import HALF_KINECT, FakeRealSense

from depthskel.config import load
from depthskel.errors import DataError
from depthskel.rig import Rig, depth_to_units, read_rig, write_rig
from depthskel.skeletons import read_skeletons
from runtime import track
from runtime.config import RuntimeConfig
from runtime.net import master, node, wire
from runtime.net.config import MasterConfig, NodeConfig
from runtime.net.sources import RealSenseSource
from support.mannequin import (
    Mannequin,
    Scene,
    SilhouetteClassifier,
    render,
    ring_rig,
    write_recording,
)

ROOT = Path(__file__).resolve().parents[1]
FPS = 10.0
"""The test recording's frame rate: a frame period (100 ms) well above a node's work per frame
(~15 ms at 320x240) on a loaded 2-core machine."""
N_FRAMES = 100
"""10 s of recording: room for a node to be killed, missed and restarted (~2 s to start) midway."""
MM = 1e-3


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """Two half-resolution Kinects 3.5 m from a person walking 1.2 m while turning 60 degrees."""
    ring = ring_rig(2, intrinsics=HALF_KINECT)
    rig = Rig(cameras=ring.cameras, fps=FPS, reference="cam0")
    scenes = [Scene(people=[Mannequin(-0.6 + 1.2 * k / N_FRAMES, 0.1, -80.0 + 60.0 * k / N_FRAMES)])
              for k in range(N_FRAMES)]
    return write_recording(tmp_path_factory.mktemp("netrec"), rig, scenes, noise=True, random_state=3)


@pytest.fixture(scope="module")
def offline(recording, tmp_path_factory):
    """``runtime track`` of the recording (its main, with the stand-in classifier)."""
    # Without the background model on either side: offline, its updates leave out the places of the master's
    # tracks, which a node does not know (docs/NETWORK.md), so the two would differ by design.
    cfg = load(RuntimeConfig, None, {"recording": str(recording), "out": str(tmp_path_factory.mktemp("offline")),
                                     "background.enabled": False})
    return {f.frame: f for f in read_skeletons(track.main(cfg, classifier=SilhouetteClassifier())["skeletons"])}


class MasterThread:
    """``master.main`` in a thread on 127.0.0.1, stopped (bounded) at the end."""

    def __init__(self, rig, out, **overrides):
        self.port = _free_port()
        settings = {"rig": str(rig), "bind": f"tcp://127.0.0.1:{self.port}", "out": str(out),
                    "sync_tolerance": 0.02, "max_wait": 1.0, "node_timeout": 1.5, "idle_timeout": 20.0,
                    "join_timeout": 30.0, "max_latency": 5.0, "keep_up": False, "runtime.background.enabled": False}
        settings.update(overrides)
        self.config = load(MasterConfig, None, settings)
        self.stop, self.bound, self.result, self.error = threading.Event(), threading.Event(), {}, []
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()
        assert self.bound.wait(30), self.error

    def _run(self):
        try:
            self.result.update(master.main(self.config, SilhouetteClassifier(), stop=self.stop, bound=self.bound))
        except BaseException as exc:  # reported by join()
            self.error.append(exc)
            self.bound.set()

    @property
    def endpoint(self):
        return f"tcp://127.0.0.1:{self.port}"

    def join(self, timeout):
        self.thread.join(timeout)
        if self.thread.is_alive():
            self.stop.set()
            self.thread.join(30)
            pytest.fail(f"master did not finish within {timeout} s")
        if self.error:
            raise self.error[0]
        return self.result


def _node_process(endpoint, recording, camera):
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "runtime.cli", "node", "--connect", endpoint, "--replay", str(recording),
           "--camera", camera, "--realtime", "--wait", "60"]
    return subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _wait_all(procs, timeout):
    deadline = time.monotonic() + timeout
    outs = []
    for p in procs:
        try:
            out, err = p.communicate(timeout=max(1.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            out, err = p.communicate(timeout=10)
        outs.append((p.returncode, out.decode(), err.decode()))
    return outs


def _max_joint_difference(a, b) -> float:
    """metres: largest joint difference of two frames' persons (same ids and missing joints required)."""
    assert [p.id for p in a.persons] == [p.id for p in b.persons], (a.frame, a.persons, b.persons)
    worst = 0.0
    for p, q in zip(a.persons, b.persons, strict=True):
        assert np.array_equal(np.isfinite(p.joints), np.isfinite(q.joints)), a.frame
        ok = np.isfinite(p.joints)
        worst = max(worst, float(np.abs(p.joints[ok] - q.joints[ok]).max(initial=0.0)))
    return worst


def test_network_of_two_nodes_matches_offline_track(recording, offline, tmp_path):
    m = MasterThread(recording, tmp_path / "out", publish=f"tcp://127.0.0.1:{_free_port()}")
    import zmq

    ctx = zmq.Context()
    sub = ctx.socket(zmq.SUB)
    sub.connect(m.config.publish)
    sub.setsockopt(zmq.SUBSCRIBE, master.TOPIC)
    procs = [_node_process(m.endpoint, recording, c) for c in ("cam0", "cam1")]
    outs = _wait_all(procs, timeout=120)
    res = m.join(timeout=30)
    published = []
    while sub.poll(0):
        published.append(wire.decode(sub.recv_multipart()[1:])[0])
    sub.close()
    ctx.term()
    assert [o[0] for o in outs] == [0, 0], outs
    assert res["reason"] == "every node ended"
    sync = [json.loads(line) for line in res["sync"].read_text().splitlines()]
    frames = read_skeletons(res["skeletons"])
    assert [f.frame for f in frames] == [s["frame"] for s in sync] == list(range(N_FRAMES))
    complete = [s["frame"] for s in sync if s["cameras"] == ["cam0", "cam1"]]
    assert len(complete) >= 0.95 * N_FRAMES, res
    # Every frame that every node delivered, up to the first one a camera missed (after it the tracks'
    # filters have seen other input than offline), is offline's within 1 mm.
    first_gap = next((s["frame"] for s in sync if s["cameras"] != ["cam0", "cam1"]), N_FRAMES)
    compared = [f for f in frames if f.frame < first_gap]
    assert len(compared) >= 0.9 * N_FRAMES
    worst = max(_max_joint_difference(f, offline[f.frame]) for f in compared)
    assert worst <= 1 * MM, worst
    assert sum(len(f.persons) for f in compared) >= len(compared) - 2  # a person every frame but the first
    for f in compared:
        assert abs(f.time - offline[f.frame].time) < 1e-5
    # published: the same frames, as JSON, in order (PUB/SUB may lose the first ones while joining)
    assert len(published) >= N_FRAMES - 5
    by_frame = {f.frame: f for f in frames}
    for msg in published:
        assert msg["persons"] == by_frame[msg["frame"]].to_json()["persons"]
    cams = res["cameras"]
    raw = HALF_KINECT.width * HALF_KINECT.height * 2
    assert all(0 < c["bytes_per_frame"] < raw / 4 for c in cams.values()), cams
    assert res["latency_ms"]["median"] < 1000 and res["malformed"] == 0


@pytest.fixture(scope="module")
def slow_recording(recording, tmp_path_factory):
    """The recording's frames at half its fps (20 s): room for a restart on a loaded machine (node start-up
    has been measured at up to ~5 s while the whole suite runs)."""
    folder = tmp_path_factory.mktemp("netrec_slow")
    rig = read_rig(recording)
    write_rig(folder, Rig(cameras=rig.cameras, fps=rig.fps / 2, reference=rig.reference))
    for cam in rig.names:
        (folder / cam).symlink_to(recording / cam)
    return folder


def test_killed_node_master_goes_on_and_restarted_node_rejoins(slow_recording, tmp_path):
    import zmq

    recording = slow_recording
    m = MasterThread(recording, tmp_path / "out", publish=f"tcp://127.0.0.1:{_free_port()}")
    ctx = zmq.Context()
    sub = ctx.socket(zmq.SUB)
    sub.setsockopt(zmq.LINGER, 0)
    sub.connect(m.config.publish)
    sub.setsockopt(zmq.SUBSCRIBE, master.TOPIC)

    def watch_until(condition, timeout):
        """Read published frames until condition(frame message) holds; False at the timeout."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if sub.poll(100) and condition(wire.decode(sub.recv_multipart()[1:])[0]):
                return True
        return False

    keep = _node_process(m.endpoint, recording, "cam0")
    victim = _node_process(m.endpoint, recording, "cam1")
    # kill cam1's node, without a goodbye, once the session has tracked 15 frames of both cameras
    assert watch_until(lambda msg: msg["frame"] >= 15 and msg["cameras"] == ["cam0", "cam1"], 60)
    victim.send_signal(signal.SIGKILL)
    victim.wait(10)
    killed = time.monotonic()
    alone = []
    assert watch_until(lambda msg: msg["cameras"] == ["cam0"] and alone.append(msg["frame"]) is None
                       and len(alone) >= 5, 30)  # the master goes on with cam0
    time.sleep(max(0.0, killed + m.config.node_timeout - time.monotonic()))
    back = _node_process(m.endpoint, recording, "cam1")
    sub.close()
    ctx.term()
    outs = _wait_all([keep, back], timeout=120)
    res = m.join(timeout=30)
    assert [o[0] for o in outs] == [0, 0], outs
    assert res["reason"] == "every node ended"
    sync = [json.loads(line) for line in res["sync"].read_text().splitlines()]
    frames = {f.frame: f for f in read_skeletons(res["skeletons"])}
    assert sorted(frames) == [s["frame"] for s in sync]
    cams = [tuple(s["cameras"]) for s in sync]
    # both, then cam0 alone (cam1 killed), then both again (cam1 restarted), in that order
    runs = [c for k, c in enumerate(cams) if k == 0 or c != cams[k - 1]]
    assert runs[:1] == [("cam0", "cam1")] and ("cam0",) in runs and runs[-1] == ("cam0", "cam1"), runs
    alone = [s["frame"] for s in sync if s["cameras"] == ["cam0"]]
    assert len(alone) >= 10
    tracked_alone = sum(1 for k in alone if frames[k].persons)
    assert tracked_alone >= 0.8 * len(alone)  # tracking went on from cam0 alone (seen from one side only)
    after = [s["frame"] for s in sync if s["cameras"] == ["cam0", "cam1"] and s["frame"] > max(alone)]
    assert len(after) >= 10 and all(frames[k].persons for k in after)
    assert any("cam1" in w and "no data" in w for w in res["warnings"]), res["warnings"]
    assert any("cam1" in w and "back" in w for w in res["warnings"]), res["warnings"]
    assert res["cameras"]["cam1"]["frames_missing"] >= len(alone)
    assert res["cameras"]["cam1"]["nodes"] == 2 and res["cameras"]["cam0"]["frames_missing"] == 0


def _peek_frames(m) -> bool:
    # the master writes skeletons.jsonl.tmp as it goes: lines there mean frames were tracked
    tmp = Path(m.config.out) / (master.SKELETONS + ".tmp")
    return tmp.is_file() and tmp.stat().st_size > 0 and tmp.read_text().count("\n") >= 5


def test_master_counts_and_drops_malformed_messages_and_goes_on(recording, tmp_path):
    import zmq

    m = MasterThread(recording, tmp_path / "out", idle_timeout=30.0)
    ctx = zmq.Context()
    s = ctx.socket(zmq.DEALER)
    s.setsockopt(zmq.LINGER, 0)
    s.connect(m.endpoint)
    bad = [[b"garbage"], [b'{"format": "depthskel-net/1", "type": "frame"}'], [b"\x80\x04K\x01."],
           wire.encode({"type": "frame", "node": "nobody", "camera": "cam0", "frame": 0, "time": 1.0,
                        "sent": 1.0, "clock": "wall", "detections": []})]
    for parts in bad:
        s.send_multipart(parts)
    s.send_multipart(wire.encode({"type": "hello", "node": "probe", "camera": "cam9", "source": "replay"}))
    assert s.poll(10_000)
    reply = wire.decode(s.recv_multipart())[0]
    assert reply["type"] == "reject" and "cam9" in reply["reason"]
    s.send_multipart(wire.encode({"type": "hello", "node": "probe", "camera": "cam0", "source": "replay"}))
    assert s.poll(10_000)
    welcome = wire.decode(s.recv_multipart())[0]
    assert welcome["type"] == "welcome" and welcome["camera"]["name"] == "cam0"
    # the welcome carries the master's pipeline settings (here the test's: no background model)
    assert m.config.runtime == __import__("depthskel.config", fromlist=["from_dict"]).from_dict(
        RuntimeConfig, welcome["config"])
    m.stop.set()
    res = m.join(timeout=30)
    s.close()
    ctx.term()
    assert res["malformed"] == 3 and res["unknown"] == 1, res
    assert res["reason"] == "stopped (signal)"
    assert read_skeletons(res["skeletons"], allow_empty=True) == []


def test_realsense_node_with_a_skewed_clock_is_tracked_and_reported(tmp_path):
    """A node on a (stand-in) RealSense device on a host whose clock is 0.3 s ahead (device timestamps on the host's
    clock too): its frames are tracked, its clock reported."""
    ring = ring_rig(1, intrinsics=HALF_KINECT)
    rig = Rig(cameras=ring.cameras, fps=FPS, reference="cam0")
    write_rig(tmp_path, rig)
    scale = 0.00025
    units = []
    for k in range(15):
        depth, _ = render(Scene(people=[Mannequin(0.05 * k, 0.0, -90.0)]), rig.cameras[0], noise=True,
                          random_state=k)
        units.append(depth_to_units(depth, dataclasses.replace(HALF_KINECT, depth_scale=scale)))
    fake = FakeRealSense(units, HALF_KINECT, scale=scale, fps=FPS, shift_s=0.3, serial="817612070123")
    m = MasterThread(tmp_path / "rig.json", tmp_path / "out", sync_tolerance=0.05)
    cfg = load(NodeConfig, None, {"connect": m.endpoint, "realsense": True, "serial": "817612070123",
                                  "camera": "cam0", "wait": 30.0, "clock_offset": 0.3})
    stop = threading.Event()
    stats = {}

    def open_device(spec, fps):
        return RealSenseSource(cfg.serial, spec.intrinsics.width, spec.intrinsics.height, fps, rs=fake)

    t = threading.Thread(target=lambda: stats.update(node.main(cfg, stop=stop, open_source=open_device)), daemon=True)
    t.start()
    assert fake.exhausted.wait(60)
    stop.set()
    t.join(30)
    res = m.join(timeout=30)
    assert stats["frames"] == 15 and fake.stopped
    assert res["reason"] == "every node ended"
    offset = res["cameras"]["cam0"]["clock_offset_s"]
    assert -0.35 < offset < -0.2  # received 0.3 s "before" it was sent by the node's clock (+ the master's delay)
    assert any(re.search(r"cam0.*clock is off by -0\.[23]", w) for w in res["warnings"]), res["warnings"]
    frames = read_skeletons(res["skeletons"])
    sync = [json.loads(line) for line in res["sync"].read_text().splitlines()]
    assert sum(1 for s in sync if s["cameras"] == ["cam0"]) == 15  # (and empty frames for slots in between)
    assert sum(1 for f in frames if f.persons) >= 12
    assert fake.requests[0][0] == "817612070123"


def test_master_stops_after_idle_timeout(recording, tmp_path):
    m = MasterThread(recording, tmp_path / "out", idle_timeout=1.0)
    res = m.join(timeout=30)
    assert res["reason"] == "idle timeout" and read_skeletons(res["skeletons"], allow_empty=True) == []
    assert json.loads(res["summary"].read_text())["reason"] == "idle timeout"


def test_master_command_stops_cleanly_on_sigterm(recording, tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    base = [sys.executable, "-m", "runtime.cli", "master", "--rig", str(recording / "rig.json")]
    out = tmp_path / "a"
    p = subprocess.Popen(base + ["--bind", f"tcp://127.0.0.1:{_free_port()}", "--out", str(out)], env=env, cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (out / (master.SKELETONS + ".tmp")).exists():
        time.sleep(0.1)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=30)
    assert p.returncode == 0, err
    assert read_skeletons(out / master.SKELETONS, allow_empty=True) == []
    assert json.loads((out / master.SUMMARY).read_text())["reason"] == "stopped (signal)"
    assert not (out / (master.SKELETONS + ".tmp")).exists()
    r = subprocess.run(base + ["--bind", "tcp://127.0.0.1", "--out", str(out)], env=env, cwd=ROOT,
                       capture_output=True, timeout=60, check=False)
    assert r.returncode == 2 and b"key 'bind'" in r.stderr


def test_frames_older_than_max_latency_are_skipped_and_a_late_clock_reported(recording, tmp_path):
    """A node whose clock runs 2 s behind: its frames arrive 2 s old, beyond max_latency (1 s): skipped, counted."""
    m = MasterThread(recording, tmp_path / "out", max_latency=1.0, join_timeout=0.0,
                     **{"runtime.cameras": ["cam0"]})
    cfg = load(NodeConfig, None, {"connect": m.endpoint, "replay": str(recording), "camera": "cam0",
                                  "realtime": True, "clock_offset": -2.0, "max_frames": 8, "max_lag": 5.0})
    stats = {}
    t = threading.Thread(target=lambda: stats.update(node.main(cfg)), daemon=True)
    t.start()
    t.join(60)
    res = m.join(timeout=30)
    assert stats["frames"] == 8
    assert res["stale"] == 8 and res["frames"] == 0, res
    assert any(re.search(r"cam0.*clock is off by \+[12]\.", w) for w in res["warnings"]), res["warnings"]


def test_node_refused_by_the_master_stops_with_its_reason(recording, tmp_path):
    m = MasterThread(recording, tmp_path / "out", **{"runtime.cameras": ["cam0"]})
    cfg = load(NodeConfig, None, {"connect": m.endpoint, "replay": str(recording), "camera": "cam1", "wait": 20.0})
    with pytest.raises(DataError, match=r"refused camera 'cam1': camera 'cam1' is not one of this master's cameras"):
        node.main(cfg)
    m.stop.set()
    res = m.join(timeout=30)
    assert any("cam1" in w and "refused" in w for w in res["warnings"])


def test_node_command_errors_name_the_problem(recording, tmp_path, capsys):
    from runtime import cli

    code = cli.main(["node", "--connect", "tcp://127.0.0.1:9", "--replay", str(tmp_path / "nope"), "--camera", "cam0"])
    assert code == 2 and "recording folder not found" in capsys.readouterr().err
    code = cli.main(["node", "--connect", "tcp://127.0.0.1:9", "--camera", "cam0"])
    assert code == 2 and "exactly one source" in capsys.readouterr().err
    cfg = load(NodeConfig, None, {"connect": f"tcp://127.0.0.1:{_free_port()}", "replay": str(tmp_path),
                                  "camera": "cam0", "wait": 0.5})
    with pytest.raises(DataError):  # not a recording: fails before connecting
        node.main(cfg)
    cfg = dataclasses.replace(cfg, replay=str(recording))
    with pytest.raises(DataError, match=r"no welcome from the master at tcp://127.0.0.1:\d+ within 0.5 s"):
        node.main(cfg)  # nobody there
