"""Configuration of a camera node and of the master (``runtime node``, ``runtime master``)."""

from __future__ import annotations

from dataclasses import dataclass

from depthskel.config import option
from depthskel.errors import ConfigError, bad_value
from runtime.config import RuntimeConfig
from runtime.net.wire import ENCODINGS


def check_endpoint(where: str, key: str, value: str, bind: bool) -> None:
    """Raise ConfigError unless ``value`` is a ZeroMQ ``tcp://HOST:PORT`` (or ``ipc://``, ``inproc://``) endpoint."""
    scheme, sep, rest = value.partition("://")
    ok = bool(sep) and scheme in ("tcp", "ipc", "inproc") and bool(rest)
    if ok and scheme == "tcp":
        host, _, port = rest.rpartition(":")
        ok = bool(host) and (port.isdigit() and 0 < int(port) < 65536 or (bind and port == "*"))
    if not ok:
        example = "tcp://*:5555" if bind else "tcp://MASTER:5555"
        raise ConfigError(bad_value(where, key, value, f"a ZeroMQ endpoint such as {example}"))


@dataclass
class NodeConfig:
    """One camera node: a source of depth frames, the per-camera stage, a connection to the master."""

    connect: str = option("tcp://127.0.0.1:5555", "the master's endpoint (tcp://HOST:PORT)")
    replay: str = option("", "source: a depth-rig/1 recording folder to replay (with camera)")
    camera: str = option("", "the rig camera this node is (the recording's camera to replay, or what a "
                         "RealSense device is in the master's rig)")
    realtime: bool = option(False, "replay at the recording's fps on the session's clock, skipping frames that "
                            "fall behind, as a live camera does (false: every frame, as fast as it goes)")
    realsense: bool = option(False, "source: an Intel RealSense device through pyrealsense2")
    serial: str = option("", "RealSense: the device's serial number (empty: the first device found)")
    max_lag: float = option(0.25, "seconds: a live or real-time frame later than this behind its time is skipped "
                            "so that the node keeps up", lo=0.0, hi=60.0)
    wait: float = option(30.0, "seconds: longest wait for the master's welcome and session start", lo=0.1)
    max_frames: int = option(0, "stop after this many frames (0: all)", lo=0)
    send_queue: int = option(100, "frames queued for the master at most (beyond them a live node drops frames, "
                             "a free-running replay waits)", lo=1, hi=100000)
    codec: str = option("auto", "compression of the detections' arrays on the wire ('auto': the smaller of zlib "
                        "and shuffle-zlib for each array)", choices=ENCODINGS)
    clock_offset: float = option(0.0, "seconds added to this node's clock (to try the master's clock check)",
                                 lo=-1e6, hi=1e6)
    people_wait: float = option(
        0.1, "seconds: longest wait before a frame's detection for the master's tracks of the frame before it (the "
        "background model is not learned on tracked people, and sure ones stay detected through poses the object "
        "tests reject, as offline); later the newest tracks received are used, none before the first", lo=0.0,
        hi=10.0,
    )

    def validate(self, where: str) -> None:
        check_endpoint(where, "connect", self.connect, bind=False)
        if bool(self.replay) == bool(self.realsense):
            raise ConfigError(bad_value(where, "replay", self.replay, "a recording folder, or realsense = true "
                                        "(exactly one source)"))
        if self.replay and not self.camera:
            raise ConfigError(bad_value(where, "camera", self.camera, "the recording's camera to replay"))
        if self.realsense and not self.camera:
            raise ConfigError(bad_value(where, "camera", self.camera, "the rig camera this RealSense device is"))


@dataclass
class MasterConfig:
    """The master: receives the nodes' detections, pairs them by time, fuses, classifies and tracks."""

    rig: str = option("", "rig.json of the camera network (or a recording folder holding one)")
    bind: str = option("tcp://*:5555", "endpoint the nodes connect to (tcp://*:PORT)")
    out: str = option("", "output folder (skeletons.jsonl, sync.jsonl, summary.json, config.toml)")
    publish: str = option("", "endpoint to publish each frame's skeletons on (tcp://*:PORT; empty: none)")
    sync_tolerance: float = option(
        0.015, "seconds: frames of two cameras at most this apart in time are one frame (also the largest "
        "clock offset of a node accepted without a warning); half a frame period at 30 fps is 0.0167",
        lo=0.0001, hi=10.0,
    )
    max_wait: float = option(0.5, "seconds: longest a frame waits for a camera that has not sent it (later, "
                             "that camera's frame is dropped as late)", lo=0.0, hi=60.0)
    node_timeout: float = option(2.0, "seconds without data after which a node is lost (warned; the master goes "
                                 "on with the other cameras until it comes back)", lo=0.05, hi=3600.0)
    idle_timeout: float = option(60.0, "seconds without any data after which the master stops", lo=0.1)
    join_timeout: float = option(10.0, "seconds the session waits for every rig camera's node before it starts "
                                 "with those that joined", lo=0.0, hi=3600.0)
    start_delay: float = option(0.5, "seconds between the last node joining and the session's start (time for "
                                "the start message to reach every node)", lo=0.0, hi=60.0)
    keep_up: bool = option(True, "when several frames of live or real-time cameras are ready at once (the master "
                           "fell behind), track only the newest and skip the others (false: every frame, as "
                           "runtime track does, however late)")
    max_latency: float = option(1.0, "seconds: a frame (of live or real-time cameras) older than this when its turn "
                                "comes is skipped, so that a master slower than the cameras stays near the present "
                                "(0: never skip)", lo=0.0, hi=3600.0)
    max_gap_frames: int = option(
        0, "most frame slots that no camera delivered filled with empty frames, as runtime track sees a frame that "
        "every camera dropped (0: none; with live cameras slower than the rig's fps, filled slots would count as "
        "misses and keep tracks from being born)", lo=0, hi=100000)
    runtime: RuntimeConfig = option(RuntimeConfig(), "the pipeline (cloud, detection, ... tracking); sent to every "
                                    "node so that nodes and master use the same settings")

    def validate(self, where: str) -> None:
        check_endpoint(where, "bind", self.bind, bind=True)
        if self.publish:
            check_endpoint(where, "publish", self.publish, bind=True)
        if self.runtime.method == "single-raw":
            raise ConfigError(bad_value(where, "runtime.method", "single-raw",
                                        "multi-fused or single-detect (single-raw needs depth images, nodes send "
                                        "detections)"))
