"""``runtime node``: one depth camera's per-camera stage, sending its detections to the master.

The node says hello to the master (a ZeroMQ DEALER connected to the
master's ROUTER), receives the camera's calibration, the pipeline settings
and the session's start time in the welcome, then turns every frame of its
source into detections with :meth:`runtime.tracker.Tracker.camera_stage`
(the very code ``runtime track`` runs) and sends them with the frame's time
and index. At the end of its source, or on SIGINT/SIGTERM, it sends its end
of stream.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import signal
import socket
import threading
import time as _time
import uuid
from contextlib import contextmanager

import numpy as np

from depthskel.camera import Intrinsics
from depthskel.config import from_dict
from depthskel.errors import DataError
from depthskel.progress import bar, summary
from depthskel.rig import CameraSpec, Rig, camera_from_json
from runtime.config import RuntimeConfig
from runtime.net import wire
from runtime.net.config import NodeConfig
from runtime.net.sources import RealSenseSource, ReplaySource
from runtime.tracker import Tracker

log = logging.getLogger(__name__)

HELLO_EVERY_S = 1.0
"""seconds between hellos while the master has not answered (it may not be up yet)."""
END_TIMEOUT_S = 2.0
"""seconds the end-of-stream message may take to leave before the node gives up on it."""
INTRINSICS_TOLERANCE_PX = 0.5
"""pixels: largest difference of focal length or centre between the source and the master's rig."""


@contextmanager
def stop_on_signals(stop: threading.Event):
    """Set ``stop`` on SIGINT and SIGTERM while inside (main thread only; elsewhere a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def check_intrinsics(source: Intrinsics, rig: Intrinsics, camera: str) -> None:
    """Raise DataError unless the source's image and pinhole agree with the master's rig."""
    if (source.width, source.height) != (rig.width, rig.height):
        raise DataError(f"camera '{camera}': the source gives {source.width}x{source.height} images; the "
                        f"master's rig says {rig.width}x{rig.height}")
    for key in ("fx", "fy", "cx", "cy"):
        a, b = getattr(source, key), getattr(rig, key)
        if abs(a - b) > INTRINSICS_TOLERANCE_PX:
            raise DataError(f"camera '{camera}': the source's {key} is {a:g}; the master's rig says {b:g} "
                            f"(more than {INTRINSICS_TOLERANCE_PX} px apart: recalibrate or fix rig.json)")


def _receive(sock, timeout_s: float):
    """One decoded message from the master within ``timeout_s``, or None."""
    import zmq

    if not sock.poll(int(timeout_s * 1000), zmq.POLLIN):
        return None
    parts = sock.recv_multipart()
    try:
        return wire.decode(parts)[0]
    except wire.MessageError as exc:
        log.warning("node: malformed message from the master dropped (%s)", exc)
        return None


def _handshake(sock, hello: list[bytes], config: NodeConfig, stop: threading.Event) -> dict:
    """Hello until welcomed; then wait for the session's start. Returns the welcome (with ``start`` set)."""
    deadline = _time.monotonic() + config.wait
    welcome, next_hello = None, 0.0
    while not stop.is_set():
        now = _time.monotonic()
        if now > deadline:
            what = "welcome" if welcome is None else "session start"
            raise DataError(f"node: no {what} from the master at {config.connect} within {config.wait:g} s")
        if welcome is None and now >= next_hello:
            sock.send_multipart(hello)
            next_hello = now + HELLO_EVERY_S
        msg = _receive(sock, 0.1)
        if msg is None:
            continue
        if msg["type"] == "reject":
            raise DataError(f"node: the master at {config.connect} refused camera '{config.camera}': {msg['reason']}")
        if msg["type"] == "welcome":
            welcome = msg
        elif msg["type"] == "start" and welcome is not None:
            welcome["start"] = msg["start"]
        if welcome is not None and welcome["start"] is not None:
            return welcome
    return welcome or {}


def main(config: NodeConfig, stop: threading.Event | None = None, open_source=None) -> dict:
    """Run one camera node until its source ends or it is stopped.

    Parameters
    ----------
    config : NodeConfig
    stop : threading.Event, optional
        Set it to stop the node (SIGINT and SIGTERM set it too).
    open_source : callable (CameraSpec, fps) -> source, optional
        Builds the source instead of ``config`` (tests: a stand-in device).

    Returns
    -------
    dict with ``frames`` (sent), ``dropped`` (queue full), ``skipped`` (behind), ``bytes`` (on the wire),
    ``reason`` (why it ended)
    """
    import zmq

    stop = stop if stop is not None else threading.Event()
    replay = None
    if config.replay and open_source is None:  # a bad recording fails before anything is sent
        replay = ReplaySource(config.replay, config.camera, config.realtime, config.max_lag, config.max_frames)

    def clock() -> float:
        return _time.time() + config.clock_offset

    node_id = f"{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
    hello = wire.encode({"type": "hello", "node": node_id, "camera": config.camera,
                         "source": "replay" if config.replay else "realsense"})
    ctx = zmq.Context()
    sock = ctx.socket(zmq.DEALER)
    sock.setsockopt(zmq.LINGER, int(END_TIMEOUT_S * 1000))
    sock.setsockopt(zmq.SNDHWM, config.send_queue)
    sock.connect(config.connect)
    source = None
    stats = {"frames": 0, "dropped": 0, "skipped": 0, "bytes": 0, "reason": "stopped"}
    try:
        with stop_on_signals(stop):
            welcome = _handshake(sock, hello, config, stop)
            if stop.is_set():
                return stats
            spec = camera_from_json(welcome["camera"], "master's welcome")
            runtime = from_dict(RuntimeConfig, welcome["config"], "master's welcome: config")
            runtime = dataclasses.replace(runtime, cameras=[], method="multi-fused", camera_threads=1)
            fps = welcome["fps"]
            if open_source is not None:
                source = open_source(spec, fps)
            elif replay is not None:
                source = replay
            else:
                source = RealSenseSource(config.serial, spec.intrinsics.width, spec.intrinsics.height, fps)
            check_intrinsics(source.intrinsics, spec.intrinsics, spec.name)
            rig = Rig(cameras=(CameraSpec(spec.name, source.intrinsics, spec.world_from_camera),), fps=fps)
            tracker = Tracker(rig, None, runtime)
            stats["reason"] = _stream(sock, source, tracker, node_id, config, welcome["start"], clock, stop, stats)
            end = wire.encode({"type": "end", "node": node_id, "camera": config.camera,
                               "frames": stats["frames"], "reason": stats["reason"]})
            if sock.poll(int(END_TIMEOUT_S * 1000), zmq.POLLOUT):
                sock.send_multipart(end)
    finally:
        if source is not None:
            source.close()
        sock.close()
        ctx.term()
    stats["skipped"] = getattr(source, "skipped", 0)
    summary(
        f"runtime node {config.camera}: {stats['frames']} frames sent ({stats['bytes'] / max(stats['frames'], 1):.0f} "
        f"bytes each), {stats['dropped']} dropped (queue full), {stats['skipped']} skipped (behind); "
        f"{stats['reason']}"
    )
    return stats


def _latest_people(sock, people, camera: str, wait_s: float, sent: float = -np.inf):
    """The newest ``people`` message of the master's (:class:`runtime.net.wire.PeopleMessage`), waiting up to
    ``wait_s`` seconds for one of a frame set in which ``camera`` gave a frame at or after ``sent`` (its node's
    clock); other messages and malformed ones are dropped (the master says nothing else mid-stream)."""
    import zmq

    deadline = _time.monotonic() + wait_s
    while True:
        fresh = people is not None and people.after.get(camera, -np.inf) >= sent
        timeout_ms = 0 if fresh else max(0, int((deadline - _time.monotonic()) * 1000))
        if not sock.poll(timeout_ms, zmq.POLLIN):
            return people  # nothing more queued, or the wait ran out
        try:
            header, arrays = wire.decode(sock.recv_multipart())
            if header["type"] == "people":
                got = wire.people_from_wire(header, arrays)
                if people is None or got.for_time >= people.for_time:
                    people = got
        except wire.MessageError as exc:
            log.warning("node: a malformed message from the master dropped (%s)", exc)


def _stream(sock, source, tracker: Tracker, node_id: str, config: NodeConfig, start: float, clock, stop,
            stats: dict) -> str:
    """Send every frame of the source; returns why it ended."""
    import zmq

    name = config.camera
    live = source.clock_kind == "wall"
    total = getattr(source, "n_frames", None)
    people = None  # wire.PeopleMessage: the master's latest tracks
    last_sent = None  # the time of the last frame sent, by this node's clock
    period = 1.0 / tracker.rig.fps
    with bar(total, f"node {name}", unit="frame") as progress:
        for frame in source.frames(start, clock, stop):
            if frame.depth is None:  # the camera dropped it: the master sees the next frame and moves on
                continue
            # the tracks of before the person stages of the set of the frame sent last (none before the first)
            people = _latest_people(sock, people, name, 0.0 if last_sent is None else config.people_wait,
                                    -np.inf if last_sent is None else last_sent)
            snapshot, t = None, None
            if people is not None:
                snapshot, after = people.snapshot, people.after
                # the frame's time on the master's base, through this camera's frame of that set (clock offsets
                # between the node and the master cancel)
                t = people.for_time + (frame.time - after[name] if name in after else period)
            dets = tracker.camera_stage(name, frame.depth, snapshot, t)
            entries, arrays = wire.detections_to_wire(dets)
            parts = wire.encode({"type": "frame", "node": node_id, "camera": name, "frame": frame.index,
                                 "time": frame.time, "sent": clock(), "clock": source.clock_kind,
                                 "detections": entries}, arrays, config.codec)
            if live:
                try:
                    sock.send_multipart(parts, zmq.NOBLOCK)
                except zmq.Again:
                    stats["dropped"] += 1
                    continue
            else:  # a free-running replay waits for the master rather than lose frames
                while not sock.poll(100, zmq.POLLOUT):
                    if stop.is_set():
                        return "stopped"
                sock.send_multipart(parts)
            stats["frames"] += 1
            last_sent = frame.time
            stats["bytes"] += sum(len(p) for p in parts)
            progress.update(1)
            if config.max_frames and stats["frames"] >= config.max_frames:
                return "max_frames reached"
    return "stopped" if stop.is_set() else "end of source"
