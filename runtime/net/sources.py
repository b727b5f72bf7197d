"""Depth sources of a camera node: a recording's camera replayed, or a RealSense device.

A source has ``intrinsics`` (:class:`depthskel.camera.Intrinsics`) and
``frames(start, clock, stop)``, an iterator of :class:`SourceFrame`; times are
seconds on the session's time base (Unix time for live and real-time
sources). ``pyrealsense2`` is imported only when a RealSense source is opened
(it is the optional extra ``depthskel[realsense]``).
"""

from __future__ import annotations

import logging
import math
import time as _time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from depthskel.camera import Intrinsics
from depthskel.errors import ConfigError, DataError
from depthskel.rig import Recording, depth_from_units

log = logging.getLogger(__name__)

STALL_WARNING_S = 1.0
"""seconds: a device that has given no frame for this long is warned about (it may come back)."""


@dataclass
class SourceFrame:
    """One depth frame of a source.

    Attributes
    ----------
    index : int
        The source's frame number (the recording's frame, the device's counter).
    time : float, seconds
        When it was captured, on the session's time base.
    depth : (h, w) float32, metres, 0 = no measurement; None: the camera dropped this frame
    """

    index: int
    time: float
    depth: np.ndarray | None


def _sleep_until(t: float, clock: Callable[[], float], stop) -> bool:
    """Sleep until ``clock() >= t`` in short steps; False if ``stop`` was set first."""
    while True:
        left = t - clock()
        if left <= 0:
            return True
        if stop is not None and stop.is_set():
            return False
        _time.sleep(min(left, 0.05))


class ReplaySource:
    """One camera of a ``depth-rig/1`` recording.

    Frame i's time is ``start + i / fps``. Real time: frame i is given at
    that time on the node's clock, and a frame more than ``max_lag`` behind
    it (a node that joins late, or too slow) is skipped, as a live camera's
    would be. Otherwise every frame, at once.

    Parameters
    ----------
    folder : path, the recording
    camera : str, its camera to replay
    realtime : bool
    max_lag : float, seconds
    max_frames : int (0: all)
    """

    def __init__(self, folder, camera: str, realtime: bool = False, max_lag: float = 0.25, max_frames: int = 0):
        self.recording = Recording(folder)
        self.spec = self.recording.rig.camera(camera)
        self.camera = camera
        self.intrinsics: Intrinsics = self.spec.intrinsics
        self.fps = self.recording.rig.fps
        self.realtime = realtime
        self.max_lag = max_lag
        n = self.recording.n_frames
        self.n_frames = min(n, max_frames) if max_frames else n
        self.skipped = 0
        """Frames skipped to keep up (real time)."""
        from depthskel.png import warm_up

        warm_up()  # the decoder's compiled filters loaded now, not on the first frame (it would be late)

    @property
    def clock_kind(self) -> str:
        return "wall" if self.realtime else "free"

    def frames(self, start: float, clock: Callable[[], float], stop=None) -> Iterator[SourceFrame]:
        i = 0
        if self.realtime:
            i = max(0, math.ceil((clock() - self.max_lag - start) * self.fps))
            self.skipped += min(i, self.n_frames)
        while i < self.n_frames:
            due = start + i / self.fps
            if self.realtime:
                if not _sleep_until(due, clock, stop):
                    return
                behind = int((clock() - self.max_lag - due) * self.fps)
                if behind > 0:  # fell behind: jump to the frame due now
                    skip = min(behind, self.n_frames - i)
                    self.skipped += skip
                    i += skip
                    continue
            elif stop is not None and stop.is_set():
                return
            yield SourceFrame(i, due, self.recording.depth(self.camera, i))
            i += 1

    def close(self) -> None:
        pass


def import_pyrealsense2():
    """The ``pyrealsense2`` module, or a ConfigError saying how to install it."""
    try:
        import pyrealsense2 as rs
    except ImportError:
        raise ConfigError("--realsense needs the pyrealsense2 package (Intel RealSense SDK): "
                          "pip install 'depthskel[realsense]'") from None
    return rs


class RealSenseSource:
    """An Intel RealSense depth camera through ``pyrealsense2``.

    The depth stream is opened at the requested size and fps in the z16
    format; intrinsics (``ppx``, ``ppy`` as the centre) and the depth scale
    come from the device. Frame times are the device's timestamps when they
    are on the host's clock (timestamp domain ``global_time`` or
    ``system_time``, milliseconds), else the host's time at arrival.

    Parameters
    ----------
    serial : str (empty: the first device)
    width, height : int, pixels
    fps : float, frames per second
    rs : module, optional
        ``pyrealsense2`` or a stand-in with its API (tests).
    timeout_s : float, seconds
        Longest wait for a frame before the device is given up.
    """

    def __init__(self, serial: str, width: int, height: int, fps: float, rs=None, timeout_s: float = 10.0):
        self.rs = rs if rs is not None else import_pyrealsense2()
        self.timeout_s = timeout_s
        self.skipped = 0
        rs = self.rs
        cfg = rs.config()
        if serial:
            cfg.enable_device(str(serial))
        cfg.enable_stream(rs.stream.depth, int(width), int(height), rs.format.z16, round(fps))
        self.pipeline = rs.pipeline()
        try:
            profile = self.pipeline.start(cfg)
        except RuntimeError as exc:
            raise DataError(f"RealSense {serial or '(first device)'}: cannot start a {width}x{height} depth "
                            f"stream at {fps:g} fps ({exc})") from None
        scale = float(profile.get_device().first_depth_sensor().get_depth_scale())
        intr = profile.get_stream(rs.stream.depth).as_video_stream_profile().get_intrinsics()
        self.intrinsics = Intrinsics(width=int(intr.width), height=int(intr.height), fx=float(intr.fx),
                                     fy=float(intr.fy), cx=float(intr.ppx), cy=float(intr.ppy), depth_scale=scale)
        self.clock_kind = "wall"
        self._host_domains = {rs.timestamp_domain.global_time, rs.timestamp_domain.system_time}

    def frames(self, start: float, clock: Callable[[], float], stop=None) -> Iterator[SourceFrame]:
        if not _sleep_until(start, clock, stop):  # frames before the session's start would only be dropped
            return
        last = clock()
        warned = False
        while stop is None or not stop.is_set():
            try:
                frameset = self.pipeline.wait_for_frames(int(STALL_WARNING_S * 1000))
            except RuntimeError:  # pyrealsense2 raises RuntimeError on a timeout
                if clock() - last > self.timeout_s:
                    raise DataError(f"RealSense: no depth frame for {self.timeout_s:g} s; device unplugged?") from None
                if not warned:
                    log.warning("RealSense: no depth frame for %.1f s", clock() - last)
                    warned = True
                continue
            depth = frameset.get_depth_frame()
            if not depth:
                continue
            arrival = clock()
            last, warned = arrival, False
            t = (float(depth.get_timestamp()) / 1000.0 if depth.get_frame_timestamp_domain() in self._host_domains
                 else arrival)
            units = np.asanyarray(depth.get_data())
            h, w = self.intrinsics.height, self.intrinsics.width
            if units.shape != (h, w) or units.dtype != np.uint16:
                raise DataError(f"RealSense: depth frame is {units.dtype} {units.shape}; expected uint16 ({h}, {w})")
            if t < start:
                continue  # before the session's start
            yield SourceFrame(int(depth.get_frame_number()), t, depth_from_units(units, self.intrinsics))

    def close(self) -> None:
        try:
            self.pipeline.stop()
        except RuntimeError:
            pass
