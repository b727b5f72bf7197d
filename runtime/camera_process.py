"""The cameras' stages of a tracker in a second process, beside its person stages.

:meth:`runtime.tracker.Tracker.process_stream` hands each frame's depth
images to a camera-stage runner and, while the runner turns them into
detections (stages 1-2: clouds, background, people detection), runs the
previous frame's person stages (fusion, views, classification, joints,
tracking). Both are Python around numpy: in two threads they take turns
holding the GIL and gained nothing (measured, RUNTIME.md), so the runner is a
second process, :class:`CameraStageProcess`, the local form of what a
``runtime node`` is on another computer. :class:`InlineCameraStages` runs the
same stages in the caller's thread (``camera_process = false``).

The runner's tracker owns the cameras' state while the stream runs (each
camera's background model and floor correction); :meth:`finish` hands it
back, so the tracker's ``background`` and ``floor_correction`` are those a
frame-by-frame run would have, and ``save_background`` writes them.
"""

from __future__ import annotations

import multiprocessing
import signal
import traceback
from multiprocessing import shared_memory
from time import process_time

import numpy as np

from depthskel import errors
from runtime.tracker import check_depth_shape

START_TIMEOUT_S = 120.0
"""seconds: the worker process imports numpy, scipy and the runtime and opens its tracker within this."""

FRAME_TIMEOUT_S = 60.0
"""seconds: the worker answers a frame (or the hand-back) within this, or it is taken for hung."""


class InlineCameraStages:
    """The camera stages in the caller's thread, one frame after the other (same interface as the process)."""

    def __init__(self, tracker):
        self._tracker = tracker
        self._results = []

    def submit(self, depth_by_camera, time, snapshot) -> None:
        self._results.append(self._tracker.camera_frame(depth_by_camera, time, snapshot))

    def result(self) -> tuple:
        return self._results.pop(0)

    def finish(self) -> None:
        """Nothing to hand back: the state is the tracker's own."""

    def cpu_seconds(self) -> float:
        """CPU seconds spent outside the caller's process: none."""
        return 0.0

    def close(self) -> None:
        self._results.clear()


class CameraStageProcess:
    """A worker process that runs a tracker's camera stages (one frame in flight).

    Parameters
    ----------
    tracker : runtime.tracker.Tracker
        Its rig (the cameras it tracks) and config are the worker's; its
        cameras' state goes to the worker and comes back at :meth:`finish`.

    Raises
    ------
    RuntimeError
        The worker did not start or died (its exit code and traceback are in the message).
    """

    def __init__(self, tracker):
        self._tracker = tracker
        # the depth images go through shared memory (one frame in flight: one slot); through the pipe, 1.2 MB a
        # camera-frame cost the caller 3-10 ms a frame of copying in 64 kB pieces
        self._frames = FrameSlot.create(tracker.rig, tracker.cameras)
        ctx = multiprocessing.get_context("spawn")  # a fork would copy the onnxruntime / numba threads' locks
        self._conn, child = ctx.Pipe()
        self._process = ctx.Process(target=_serve, args=(child, tracker.rig, tracker.config, tracker.camera_state,
                                                          self._frames.layout()),
                                    name="camera-stages", daemon=True)
        self._process.start()
        child.close()
        try:
            self._expect("ready", START_TIMEOUT_S)
        except BaseException:
            self.close()
            raise

    def submit(self, depth_by_camera, time, snapshot) -> None:
        """Hand a frame to the worker (its detections come from :meth:`result`)."""
        present = self._frames.write(depth_by_camera)
        self._send(("frame", present, time, snapshot))

    def result(self) -> tuple:
        """The submitted frame's (detections by camera, wall ms, per-camera time rows); the tracker's floor
        corrections follow the worker's frame by frame (what a rerun log draws the clouds with)."""
        result, self._tracker.floor_correction = self._expect("frame", FRAME_TIMEOUT_S)
        return result

    def finish(self) -> None:
        """Take the cameras' state back from the worker into the tracker."""
        self._send(("finish",))
        self._tracker.camera_state = self._expect("finish", FRAME_TIMEOUT_S)

    def cpu_seconds(self) -> float:
        """CPU seconds the worker process has used so far (benchmarks add it to the caller's)."""
        self._send(("cpu",))
        return float(self._expect("cpu", FRAME_TIMEOUT_S))

    def close(self) -> None:
        """Stop the worker (at once if it does not stop by itself)."""
        if self._process.is_alive():
            try:
                self._conn.send(("stop",))
            except (BrokenPipeError, OSError):
                pass
            self._process.join(5.0)
        if self._process.is_alive():
            self._process.kill()  # it ignores SIGTERM (see _serve)
            self._process.join(5.0)
        self._conn.close()
        self._frames.release(unlink=True)

    def __enter__(self) -> CameraStageProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _send(self, message: tuple) -> None:
        try:
            self._conn.send(message)
        except (BrokenPipeError, ConnectionResetError, OSError):
            raise RuntimeError(f"camera-stage worker: gone before '{message[0]}' "
                               f"(exit code {self._process.exitcode})") from None

    def _expect(self, kind: str, timeout_s: float):
        if not self._conn.poll(timeout_s):
            code = self._process.exitcode
            raise RuntimeError(f"camera-stage worker: no answer to '{kind}' within {timeout_s:.0f} s"
                               + (f" (it exited with code {code})" if code is not None else ""))
        try:
            got, payload = self._conn.recv()
        except EOFError:
            raise RuntimeError(f"camera-stage worker: died before answering '{kind}' "
                               f"(exit code {self._process.exitcode})") from None
        if got == "error":
            name, message, trace = payload
            # the project's own errors keep their type (a bad frame is a DataError here as in process())
            cls = getattr(errors, name, None)
            if isinstance(cls, type) and issubclass(cls, Exception):
                raise cls(message)
            raise RuntimeError(f"camera-stage worker: {name}: {message}\n{trace}")
        return payload


class FrameSlot:
    """One frame's depth images, camera by camera, in a block of shared memory.

    Parameters
    ----------
    memory : multiprocessing.shared_memory.SharedMemory
    shapes : dict of camera name to (height, width), in the block's order
    """

    def __init__(self, memory: shared_memory.SharedMemory, shapes: dict[str, tuple[int, int]]):
        self.memory = memory
        self.images: dict[str, np.ndarray] = {}
        offset = 0
        for name, (h, w) in shapes.items():
            self.images[name] = np.ndarray((h, w), np.float32, buffer=memory.buf, offset=offset)
            offset += h * w * 4
        self._shapes = shapes

    @classmethod
    def create(cls, rig, cameras: list[str]) -> FrameSlot:
        shapes = {n: (rig.camera(n).intrinsics.height, rig.camera(n).intrinsics.width) for n in cameras}
        size = max(4, sum(h * w * 4 for h, w in shapes.values()))
        return cls(shared_memory.SharedMemory(create=True, size=size), shapes)

    def layout(self) -> tuple[str, dict[str, tuple[int, int]]]:
        """What the worker needs to open the same block."""
        return self.memory.name, self._shapes

    @classmethod
    def attach(cls, layout) -> FrameSlot:
        name, shapes = layout
        # a spawned worker shares its creator's resource tracker: attaching registers the name once more (a
        # set), and the creator's unlink unregisters it (unregistering here as well made the tracker complain)
        return cls(shared_memory.SharedMemory(name=name), shapes)

    def write(self, depth_by_camera: dict) -> list[str]:
        """Copy a frame in; returns the cameras that delivered it (the others dropped it)."""
        present = []
        for name, image in self.images.items():
            depth = depth_by_camera.get(name)
            if depth is None:
                continue
            check_depth_shape(name, depth, image.shape)
            image[...] = depth
            present.append(name)
        return present

    def read(self, present: list[str]) -> dict[str, np.ndarray]:
        """The frame's images (copies: the slot is written again for the next frame)."""
        return {name: self.images[name].copy() for name in present}

    def release(self, unlink: bool = False) -> None:
        self.images.clear()
        try:
            self.memory.close()
            if unlink:
                self.memory.unlink()
        except (FileNotFoundError, BufferError):
            pass


def _serve(conn, rig, config, state, layout) -> None:
    """The worker's loop: a camera-stage tracker answering frames until told to stop."""
    # Ctrl-C and a terminal's SIGTERM go to the whole process group: the caller finishes its frame and stops this
    # worker itself (a worker killed by them would turn a clean interruption into a lost frame)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    frames = None
    try:
        from runtime.tracker import Tracker

        frames = FrameSlot.attach(layout)
        tracker = Tracker(rig, None, config)  # its kernels are loaded by its constructor
        tracker.camera_state = state
        conn.send(("ready", None))
        while True:
            message = conn.recv()
            if message[0] == "frame":
                _, present, time, snapshot = message
                result = tracker.camera_frame(frames.read(present), time, snapshot)
                conn.send(("frame", (result, tracker.floor_correction)))
            elif message[0] == "finish":
                conn.send(("finish", tracker.camera_state))
            elif message[0] == "cpu":
                conn.send(("cpu", process_time()))
            else:
                return
    except (EOFError, KeyboardInterrupt):
        return
    except BaseException as exc:  # handed to the caller, which raises it
        try:
            conn.send(("error", (type(exc).__name__, str(exc), traceback.format_exc())))
        except (BrokenPipeError, OSError):
            pass
    finally:
        if frames is not None:
            frames.release()
