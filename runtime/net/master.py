"""``runtime master``: the camera network's master (fusion, classification, tracking).

It binds a ZeroMQ ROUTER that the nodes connect to, welcomes each node
(the camera's calibration, the pipeline settings, the session's start), and
starts the session once every rig camera has a node (or after
``join_timeout``). Camera-frames are paired by time (:mod:`runtime.net.sync`)
and each frame set goes through
:meth:`runtime.tracker.Tracker.process_detections`, the code ``runtime
track`` runs after the per-camera stage. Each frame's skeletons are written
to ``skeletons.jsonl`` (``skeletons/1``) and published as JSON on a PUB
socket.

Faults are normal: a malformed message is counted and dropped; a node
silent for ``node_timeout`` is lost (warned, the others go on) and rejoins
when it sends again or a new node says hello for its camera; late frames are
dropped and counted; a node whose clock is off by more than the sync
tolerance is reported. The master stops when every node has sent its end of
stream, on SIGINT/SIGTERM, or after ``idle_timeout`` seconds without data;
on each of these the files are completed, so ``skeletons.jsonl`` is always a
valid file.
"""

from __future__ import annotations

import logging
import queue
import threading
import time as _time
from collections import Counter, deque
from dataclasses import dataclass, field

import numpy as np

from depthskel.config import save, to_dict
from depthskel.errors import ConfigError, DataError
from depthskel.io import atomic_write_json, atomic_write_text, check_writable_dir
from depthskel.progress import bar, summary
from depthskel.rig import read_rig
from depthskel.skeletons import Frame, SkeletonWriter
from runtime.classify import PartClassifierLike, load_classifier
from runtime.net import wire
from runtime.net.config import MasterConfig
from runtime.net.node import stop_on_signals
from runtime.net.sync import FrameSync
from runtime.tracker import Tracker, check_method

log = logging.getLogger(__name__)

SKELETONS = "skeletons.jsonl"
SYNC = "sync.jsonl"
SUMMARY = "summary.json"
CONFIG = "config.toml"
TOPIC = b"skeletons"
"""First part of every published message (subscribers subscribe to it)."""
OFFSET_WINDOW = 30
"""Camera-frames over which a node's clock offset is estimated (the least of receive - send time)."""
MIN_OFFSET_SAMPLES = 5
"""Camera-frames before a node's clock offset is judged."""
LOG_LIMIT = 5
"""Malformed or late messages logged one by one per kind; the rest are only counted."""
POLL_MS = 20
"""milliseconds: longest sleep of the master's loop waiting for messages."""
MAX_BATCH = 200
"""Messages taken from the socket before the master looks at its frame sets again."""
RECEIVE_QUEUE = 2000
"""Messages received but not yet handled, at most (beyond them ZeroMQ's own queues hold the rest)."""


class Receiver:
    """The nodes' socket in a thread of its own, so that arrivals are stamped while the master tracks.

    The thread owns the ROUTER socket: it stamps each message with the
    master's clocks when it arrives (for clock offsets and latencies that do
    not include the time the master spent on the frame before) and queues it,
    and it sends the replies the master's thread hands it through an inproc
    PUSH/PULL pair (a ZeroMQ socket is used by one thread only).

    Parameters
    ----------
    ctx : zmq.Context
    router : zmq ROUTER socket, bound
    """

    def __init__(self, ctx, router):
        import zmq

        self.router = router
        self.queue: queue.Queue = queue.Queue(maxsize=RECEIVE_QUEUE)
        endpoint = f"inproc://master-replies-{id(self)}"
        self._pull = ctx.socket(zmq.PULL)
        self._pull.bind(endpoint)
        self._push = ctx.socket(zmq.PUSH)
        self._push.connect(endpoint)
        self._done = threading.Event()
        self.thread = threading.Thread(target=self._run, name="master-receive", daemon=True)
        self.thread.start()

    def send(self, parts: list[bytes]) -> None:
        """Queue a reply ``[identity, *message]`` (from the master's thread)."""
        self._push.send_multipart(parts)

    def _run(self) -> None:
        import zmq

        poller = zmq.Poller()
        poller.register(self.router, zmq.POLLIN)
        poller.register(self._pull, zmq.POLLIN)
        while not self._done.is_set():
            events = dict(poller.poll(POLL_MS))
            for _ in range(MAX_BATCH if self.router in events else 0):
                try:
                    msg = self.router.recv_multipart(zmq.NOBLOCK)
                except zmq.Again:
                    break
                item = (_time.monotonic(), _time.time(), msg)
                while not self._done.is_set():
                    try:
                        self.queue.put(item, timeout=0.1)
                        break
                    except queue.Full:  # the master is behind: hold on (ZeroMQ queues the rest)
                        continue
            while self._pull in events:
                try:
                    parts = self._pull.recv_multipart(zmq.NOBLOCK)
                except zmq.Again:
                    break
                try:
                    self.router.send_multipart(parts, zmq.NOBLOCK)
                except zmq.ZMQError as exc:  # the node went away meanwhile
                    log.warning("master: reply to a node lost (%s)", exc)

    def close(self) -> None:
        self._done.set()
        self.thread.join(10)
        self._pull.close()
        self._push.close()


@dataclass
class NodeState:
    """What the master knows of one node."""

    node: str
    camera: str
    identity: bytes
    last_seen: float
    frames: int = 0
    bytes: int = 0
    ended: bool = False
    lost: bool = False
    replaced: bool = False
    offsets: deque = field(default_factory=lambda: deque(maxlen=OFFSET_WINDOW))
    clock_warned: bool = False


class Master:
    """The master's state; :func:`main` runs it.

    Parameters
    ----------
    config : MasterConfig
    tracker : Tracker
    writer : SkeletonWriter
    send : callable, list of bytes -> None
        Sends ``[identity, *message]`` to a node.
    publisher : zmq PUB socket, optional
    """

    def __init__(self, config: MasterConfig, tracker: Tracker, writer: SkeletonWriter, send, publisher=None):
        self.config = config
        self.tracker = tracker
        self.writer = writer
        self.send = send
        self.publisher = publisher
        self.fps = tracker.rig.fps
        self.sync = FrameSync(config.sync_tolerance, config.max_wait)
        self.nodes: dict[str, NodeState] = {}
        self.owner: dict[str, str] = {}
        self.start: float | None = None
        self.start_mono: float | None = None
        self.first_hello: float | None = None
        self.last_data = _time.monotonic()
        self.last_index: int | None = None
        self.counts: Counter = Counter()
        self.sync_log: list[dict] = []
        self.latencies: list[float] = []
        self.warnings: list[str] = []
        self.persons = 0

    # -- messages -------------------------------------------------------------------------------
    def warn(self, text: str) -> None:
        log.warning("%s", text)
        self.warnings.append(text)

    def _count(self, kind: str, text: str) -> None:
        self.counts[kind] += 1
        if self.counts[kind] <= LOG_LIMIT:
            log.warning("master: %s%s", text, " (further ones only counted)" if self.counts[kind] == LOG_LIMIT else "")

    def handle(self, identity: bytes, parts: list[bytes], now: float, wall: float | None = None) -> None:
        """One message from a node: checked, then acted on; anything malformed is counted and dropped.

        ``now`` is the master's monotonic clock and ``wall`` its Unix time when the message arrived.
        """
        self.counts["messages"] += 1
        try:
            header, arrays = wire.decode(parts)
            kind = header["type"]
            if kind == "hello":
                self.on_hello(identity, header, now)
            elif kind == "frame":
                self.on_frame(header, arrays, sum(len(p) for p in parts), now,
                              _time.time() if wall is None else wall)
            elif kind == "end":
                self.on_end(header)
            else:
                raise wire.MessageError(f"{kind} message: not one a node sends")
        except wire.MessageError as exc:
            self._count("malformed", f"malformed message dropped: {exc}")

    def _send(self, identity: bytes, header: dict) -> None:
        self.send([identity] + wire.encode(header))

    def on_hello(self, identity: bytes, header: dict, now: float) -> None:
        camera, node = header["camera"], header["node"]
        if camera not in self.tracker.cameras:
            self._send(identity, {"type": "reject", "reason": f"camera '{camera}' is not one of this master's "
                                  f"cameras ({', '.join(self.tracker.cameras)})"})
            self.warn(f"camera '{camera}': node {node} refused (not a camera of the rig)")
            return
        if self.first_hello is None:
            self.first_hello = now
        old = self.owner.get(camera)
        if old is not None and old != node:
            prev = self.nodes[old]
            prev.replaced = True
            if not (prev.ended or prev.lost):
                self.warn(f"camera '{camera}': node {node} replaces node {old}")
            elif self.start is not None:
                self.warn(f"camera '{camera}': back with node {node}")
        if node not in self.nodes or self.nodes[node].camera != camera:
            self.nodes[node] = NodeState(node=node, camera=camera, identity=identity, last_seen=now)
        self.nodes[node].identity = identity
        self.owner[camera] = node
        spec = self.tracker.rig.camera(camera)
        self._send(identity, {"type": "welcome", "camera": spec.to_json(), "fps": float(self.fps),
                              "config": to_dict(self.config.runtime), "start": self.start})

    def on_frame(self, header: dict, arrays, size: int, now: float, recv_wall: float) -> None:
        camera, node_id = header["camera"], header["node"]
        node = self.nodes.get(node_id)
        if node is None or node.camera != camera or self.owner.get(camera) != node_id:
            self._count("unknown", f"frame of camera '{camera}' from node {node_id}, which has not said hello "
                                   "(or was replaced), dropped")
            return
        if header["clock"] not in wire.CLOCKS:
            raise wire.MessageError(f"frame message: key 'clock' is {header['clock']!r:.30}; expected one of "
                                    f"{', '.join(wire.CLOCKS)}")
        detections = wire.detections_from_wire(header["detections"], arrays, camera, "frame message")
        node.last_seen = self.last_data = now
        node.frames += 1
        node.bytes += size
        if node.lost:
            node.lost = False
            self.warn(f"camera '{camera}': node {node_id} is back")
        if self.start is None or header["time"] < self.start - self.config.sync_tolerance:
            self.counts["before_start"] += 1
            return
        if header["clock"] == "wall":
            node.offsets.append(recv_wall - header["sent"])
            offset = min(node.offsets)
            if len(node.offsets) >= MIN_OFFSET_SAMPLES and abs(offset) > self.config.sync_tolerance \
                    and not node.clock_warned:
                node.clock_warned = True
                self.warn(f"camera '{camera}': node {node_id}'s clock is off by {offset:+.3f} s from the master's "
                          f"(more than the sync tolerance {self.config.sync_tolerance:g} s): its frames cannot "
                          "be paired with the others'; synchronize the clocks (NTP, PTP)")
        payload = (detections, header["time"], header["clock"])
        result = self.sync.add(camera, header["time"], payload, now, patient=header["clock"] == "free")
        if result != "ok":
            self._count(result, f"{result} frame {header['frame']} of camera '{camera}' dropped")

    def on_end(self, header: dict) -> None:
        node = self.nodes.get(header["node"])
        if node is None:
            self._count("unknown", f"end of stream from unknown node {header['node']}")
            return
        node.ended = True
        node.last_seen = _time.monotonic()
        log.info("camera '%s': node %s ended (%s) after %d frames", node.camera, node.node, header["reason"],
                 header["frames"])

    # -- the session ----------------------------------------------------------------------------
    def live(self) -> set[str]:
        """Cameras whose frames are awaited: their node is neither ended nor lost."""
        return {c for c, n in self.owner.items() if not (self.nodes[n].ended or self.nodes[n].lost)}

    def check(self, now: float) -> None:
        """Start the session when due; mark silent nodes lost."""
        cfg = self.config
        if self.start is None and self.first_hello is not None:
            missing = [c for c in self.tracker.cameras if c not in self.owner]
            if not missing or now - self.first_hello >= cfg.join_timeout:
                if missing:
                    self.warn(f"session starts without camera(s) {', '.join(missing)} (no node within "
                              f"join_timeout {cfg.join_timeout:g} s)")
                self.start = _time.time() + cfg.start_delay
                self.start_mono = now + cfg.start_delay
                for node in self.nodes.values():
                    self._send(node.identity, {"type": "start", "start": self.start})
        if self.start_mono is None or now < self.start_mono:
            return
        for camera, node_id in self.owner.items():
            node = self.nodes[node_id]
            silent = now - max(node.last_seen, self.start_mono)
            if not (node.ended or node.lost) and silent > cfg.node_timeout:
                node.lost = True
                rest = sorted(self.live())
                self.warn(f"camera '{camera}': no data from node {node_id} for {silent:.1f} s; going on with "
                          f"{', '.join(rest) if rest else 'no camera'} until it is back")

    def finished(self) -> bool:
        """Every node has sent its end of stream (nodes replaced by a newer one for their camera aside)."""
        current = [n for n in self.nodes.values() if not n.replaced]
        return self.start is not None and bool(current) and all(n.ended for n in current)

    def emit_all(self, frame_sets: list, now_wall: float) -> None:
        """Track the frame sets that are ready; with ``keep_up``, of several live ones only the newest."""
        for k, frame_set in enumerate(frame_sets):
            if self.config.keep_up and k < len(frame_sets) - 1 and self._live_set(frame_set):
                self._skip(frame_set, "a newer frame is ready: the master is behind the cameras")
            else:
                self.emit(frame_set, now_wall)

    @staticmethod
    def _live_set(frame_set) -> bool:
        return all(p[2] == "wall" for p in frame_set.frames.values())

    def _skip(self, frame_set, why: str) -> None:
        """Leave a frame set out (not written): counted as stale."""
        index = round((frame_set.anchor - self.start) * self.fps)
        self._count("stale", f"frame {index} skipped: {why}")
        self.last_index = max(index, self.last_index + 1 if self.last_index is not None else index)

    def emit(self, frame_set, now_wall: float) -> None:
        """Track one frame set; write, log and publish its frame (and empty frames for missing slots)."""
        index = round((frame_set.anchor - self.start) * self.fps)
        limit = self.config.max_latency
        if limit > 0 and now_wall - frame_set.anchor > limit and self._live_set(frame_set):
            # the master is behind real time: skip the frame rather than fall further behind
            self._skip(frame_set, f"{now_wall - frame_set.anchor:.2f} s old (max_latency {limit:g} s)")
            return
        if self.last_index is not None:
            if index <= self.last_index:
                index = self.last_index + 1
            elif index - self.last_index - 1 <= self.config.max_gap_frames:
                for k in range(self.last_index + 1, index):  # every camera dropped these: as offline
                    self._frame({}, k, k / self.fps, {}, now_wall)
        self._frame(frame_set.frames, index, frame_set.anchor - self.start, frame_set.times, now_wall)

    def _frame(self, payloads: dict, index: int, t: float, times: dict, now_wall: float) -> None:
        detections = {c: p[0] for c, p in payloads.items()}
        self._send_people(t, {c: p[1] for c, p in payloads.items()})
        try:
            persons = self.tracker.process_detections(detections, index, t)
        except (ValueError, ArithmeticError, IndexError) as exc:  # degenerate (but well-formed) data
            self._count("failed", f"frame {index}: the pipeline failed ({type(exc).__name__}: {exc}); written empty")
            persons = []
        self.last_index = index
        frame = Frame(frame=index, time=t, persons=persons)
        self.writer.write(frame)
        self.persons += len(persons)
        done = _time.time()
        latency = {c: round((done - p[1]) * 1e3, 2) for c, p in payloads.items() if p[2] == "wall"}
        self.latencies.extend(latency.values())
        self.sync_log.append({"frame": index, "time": round(t, 6), "cameras": sorted(payloads),
                              "latency_ms": latency, "done": round(done, 4)})
        if self.publisher is not None:
            import zmq

            body = dict(frame.to_json(), type="skeletons", cameras=sorted(payloads))
            try:
                self.publisher.send_multipart([TOPIC] + wire.encode(body), zmq.NOBLOCK)
            except zmq.Again:
                self.counts["unpublished"] += 1

    def _send_people(self, t: float, after: dict[str, float]) -> None:
        """Tell every live node the tracks before frame ``t``'s person stages (``after``: each camera's frame time
        in the set, by its node's clock): a node's next frame uses them, as :meth:`runtime.tracker.Tracker.process`
        gives a frame's camera stages the tracks of before the previous frame's person stages. Sent before those
        stages, so that it reaches the nodes before their next frame."""
        header, arrays = wire.people_to_wire(self.tracker.people_snapshot(), t, after)
        parts = wire.encode(header, arrays, "raw")
        for camera in sorted(self.live()):
            self.send([self.nodes[self.owner[camera]].identity] + parts)

    def report(self, reason: str) -> dict:
        """The session's summary (also written to ``summary.json``)."""
        frames = len(self.sync_log)
        cams = self.tracker.cameras
        complete = sum(1 for s in self.sync_log if s["cameras"] == sorted(cams))
        per_camera = {}
        for c in cams:
            nodes = [n for n in self.nodes.values() if n.camera == c]
            delivered = sum(1 for s in self.sync_log if c in s["cameras"])
            sent = sum(n.frames for n in nodes)
            offsets = [min(n.offsets) for n in nodes if n.offsets]
            per_camera[c] = {
                "nodes": len(nodes),
                "frames_received": sent,
                "frames_used": delivered,
                "frames_missing": frames - delivered,
                "late": self.sync.counts[f"late:{c}"],
                "duplicate": self.sync.counts[f"duplicate:{c}"],
                "bytes_per_frame": round(sum(n.bytes for n in nodes) / sent, 1) if sent else None,
                "clock_offset_s": round(offsets[-1], 4) if offsets else None,
            }
        lat = np.array(self.latencies)
        span = self.sync_log[-1]["done"] - self.sync_log[0]["done"] if frames > 1 else 0.0
        return {
            "reason": reason,
            "frames": frames,
            "complete_frames": complete,
            "complete_fraction": round(complete / frames, 4) if frames else 0.0,
            "person_frames": self.persons,
            "fps": round((frames - 1) / span, 2) if span > 0 else None,
            "stage_ms": {k: round(v, 2) for k, v in self.tracker.times.median_ms().items()},
            "cameras": per_camera,
            "late": self.sync.counts["late"],
            "malformed": self.counts["malformed"],
            "unknown": self.counts["unknown"],
            "before_start": self.counts["before_start"],
            "failed": self.counts["failed"],
            "stale": self.counts["stale"],
            "latency_ms": ({"median": round(float(np.median(lat)), 2), "p95": round(float(np.percentile(lat, 95)), 2),
                            "n": int(lat.size)} if lat.size else None),
            "warnings": self.warnings,
        }


def _bind(sock, endpoint: str, what: str) -> None:
    import zmq

    try:
        sock.bind(endpoint)
    except zmq.ZMQError as exc:
        raise DataError(f"{endpoint}: cannot bind the master's {what} socket ({exc})") from None


def main(config: MasterConfig, classifier: PartClassifierLike | None = None, stop: threading.Event | None = None,
         bound: threading.Event | None = None) -> dict:
    """Run the master until the nodes are done, a signal, or ``idle_timeout``.

    Parameters
    ----------
    config : MasterConfig
    classifier : PartClassifierLike, optional
        Use this instead of loading ``config.runtime.model``.
    stop : threading.Event, optional
        Set it to stop the master (as SIGINT/SIGTERM do).
    bound : threading.Event, optional
        Set once the sockets are bound (tests start nodes after it).

    Returns
    -------
    dict: the summary (see :meth:`Master.report`) with the paths ``skeletons``, ``sync``, ``summary``, ``config``
    """
    import zmq

    if not config.rig:
        raise ConfigError("rig: no rig.json given")
    if not config.out:
        raise ConfigError("out: no output folder given")
    rig = read_rig(config.rig)
    check_method(config.runtime, rig, "runtime")
    if classifier is None:
        classifier = load_classifier(config.runtime.model or None, config.runtime.classify.threads,
                                     config.runtime.classify.backend)
    out = check_writable_dir(config.out)
    tracker = Tracker(rig, classifier, config.runtime)
    stop = stop if stop is not None else threading.Event()
    ctx = zmq.Context()
    router = ctx.socket(zmq.ROUTER)
    router.setsockopt(zmq.MAXMSGSIZE, wire.MAX_MESSAGE_BYTES)
    router.setsockopt(zmq.LINGER, 0)
    publisher = None
    reason = "stopped"
    try:
        _bind(router, config.bind, "node")
        if config.publish:
            publisher = ctx.socket(zmq.PUB)
            publisher.setsockopt(zmq.LINGER, 0)
            _bind(publisher, config.publish, "publish")
        if bound is not None:
            bound.set()
        # the handlers first: a signal that comes once the output file exists must close it, not kill the process
        with stop_on_signals(stop):
            writer = SkeletonWriter(out / SKELETONS)
            receiver = Receiver(ctx, router)
            master = Master(config, tracker, writer, receiver.send, publisher)
            try:
                with bar(None, "master", unit="frame") as progress:
                    reason = _loop(master, receiver, stop, progress)
                    for frame_set in master.sync.flush():
                        master.emit(frame_set, _time.time())
            finally:
                receiver.close()
                writer.close()  # on every way out: the frames so far are a valid skeletons/1 file
                atomic_write_text(out / SYNC, "".join(_jsonl(s) for s in master.sync_log))
                report = master.report(reason)
                atomic_write_json(out / SUMMARY, report)
                save(config, out / CONFIG)
    finally:
        router.close()
        if publisher is not None:
            publisher.close()
        ctx.term()
    lat = report["latency_ms"]
    summary(f"runtime master: {report['frames']} frames ({100 * report['complete_fraction']:.1f} % with every "
            f"camera), {report['person_frames']} person-frames -> {out / SKELETONS}; late {report['late']}, "
            f"malformed {report['malformed']}, stale {report['stale']}"
            + (f", latency median {lat['median']:.0f} ms p95 {lat['p95']:.0f} ms" if lat else "")
            + f"; {reason}")
    return dict(report, skeletons=out / SKELETONS, sync=out / SYNC, summary=out / SUMMARY, config=out / CONFIG)


def _jsonl(obj: dict) -> str:
    import json

    return json.dumps(obj, separators=(",", ":")) + "\n"


def _loop(master: Master, receiver: Receiver, stop: threading.Event, progress) -> str:
    """Receive, pair and track until done; returns why it stopped."""
    cfg = master.config
    while not stop.is_set():
        try:
            batch = [receiver.queue.get(timeout=POLL_MS / 1000)]
        except queue.Empty:
            batch = []
        while batch and len(batch) < MAX_BATCH:
            try:
                batch.append(receiver.queue.get_nowait())
            except queue.Empty:
                break
        for mono, wall, msg in batch:
            master.handle(msg[0], msg[1:], mono, wall)
        now = _time.monotonic()
        master.check(now)
        ready = master.sync.ready(master.live(), now)
        if ready:
            master.emit_all(ready, _time.time())
            progress.update(len(ready))
        if master.finished():
            return "every node ended"
        if now - master.last_data > cfg.idle_timeout:
            master.warn(f"no data for {cfg.idle_timeout:g} s (idle_timeout): stopping")
            return "idle timeout"
    return "stopped (signal)"
