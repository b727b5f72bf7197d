"""Reading a recording in parallel with processing it.

PNG decoding costs 4.5-9 ms per camera-frame (640x480, 16 bit), as much as
detection once the background is learned. :class:`FrameReader` decodes the
frames ahead of the pipeline in a small thread pool (OpenCV's decoder
releases the GIL), so the pipeline finds each frame ready, as it would from a
live camera, and end-to-end rates measure the pipeline, not the disk.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np

from depthskel.errors import ConfigError, bad_value
from depthskel.rig import Recording

DEFAULT_AHEAD = 4
"""Frames decoded ahead: enough to hide a slow decode behind a fast frame (a frame of two cameras
decodes in 9-18 ms, the pipeline takes 25-40 ms), few enough to keep memory small (4 x 4 x 1.2 MB)."""


class FrameReader:
    """Frames of a recording, decoded ahead by a thread pool, in order.

    Parameters
    ----------
    recording : Recording
    cameras : list of str, optional
        Cameras to read (default: all of the rig).
    frames : int, optional
        Read frames 0 .. frames-1 (default: all).
    workers : int
        Decoding threads (0: read in the caller's thread, one frame at a time).
    ahead : int
        Frames decoded ahead of the one being processed.

    Iterating yields ``(index, {camera: (h, w) float32 metres})`` with dropped
    frames absent, exactly as :meth:`Recording.frame`. Use it as a context
    manager (or call :meth:`close`) so the threads stop when iteration ends early.
    """

    def __init__(self, recording: Recording, cameras: list[str] | None = None, frames: int | None = None,
                 workers: int = 2, ahead: int = DEFAULT_AHEAD):
        if workers < 0:
            raise ConfigError(bad_value("FrameReader", "workers", workers, "an integer >= 0"))
        if ahead < 1:
            raise ConfigError(bad_value("FrameReader", "ahead", ahead, "an integer >= 1"))
        self.recording = recording
        self.cameras = list(cameras or recording.rig.names)
        self.n_frames = recording.n_frames if frames is None else min(int(frames), recording.n_frames)
        self.ahead = ahead
        self._pool = ThreadPoolExecutor(workers, thread_name_prefix="reader") if workers > 0 else None
        self.wait_s = 0.0
        """Seconds the consumer waited for a frame that was not decoded yet."""

    def _submit(self, index: int) -> dict[str, Future]:
        return {c: self._pool.submit(self.recording.depth, c, index) for c in self.cameras}

    def __iter__(self) -> Iterator[tuple[int, dict[str, np.ndarray]]]:
        from time import perf_counter

        if self._pool is None:
            for i in range(self.n_frames):
                start = perf_counter()
                frame = self.recording.frame(i, self.cameras)
                self.wait_s += perf_counter() - start
                yield i, frame
            return
        queue: deque[tuple[int, dict[str, Future]]] = deque()
        nxt = 0
        while nxt < min(self.ahead, self.n_frames):
            queue.append((nxt, self._submit(nxt)))
            nxt += 1
        while queue:
            i, futures = queue.popleft()
            if nxt < self.n_frames:
                queue.append((nxt, self._submit(nxt)))
                nxt += 1
            start = perf_counter()
            frame = {c: d for c, d in ((c, f.result()) for c, f in futures.items()) if d is not None}
            self.wait_s += perf_counter() - start
            yield i, frame

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> FrameReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
