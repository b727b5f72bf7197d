"""Pairing the cameras' frames by timestamp (the master's synchronizer).

Pure bookkeeping, no sockets: :class:`FrameSync` gathers camera-frames into
frame sets whose times lie within the tolerance of the set's first frame
(its anchor) and hands the sets out in time order. A set is ready when every
live camera has either given its frame or already sent a later one (each
node sends its frames in order, so a camera that moved on dropped this
frame), or when it has waited ``max_wait`` seconds (sets of free-running
replays wait for every live camera); a camera-frame that
arrives after its set was handed out is late: dropped and counted, so that a
slow camera never holds up the others for longer than ``max_wait``.
"""

from __future__ import annotations

import bisect
from collections import Counter
from dataclasses import dataclass, field

MAX_PENDING = 256
"""Most frame sets waiting at once; beyond them the oldest is handed out (a camera far ahead of the others)."""


@dataclass
class FrameSet:
    """Camera-frames of (about) one instant.

    Attributes
    ----------
    anchor : float, seconds
        Time of the set's first camera-frame (session time base).
    created : float, seconds
        Wall time (master's monotonic clock) the set was opened.
    frames : dict of camera name to payload
    times : dict of camera name to float, seconds
    patient : bool
        Opened by a free-running source (a replay as fast as it goes): it
        waits for every live camera, not ``max_wait`` (a slower node is behind
        in time, not late).
    """

    anchor: float
    created: float
    patient: bool = False
    frames: dict = field(default_factory=dict)
    times: dict = field(default_factory=dict)


class FrameSync:
    """Frame sets of camera-frames within ``tolerance`` of each other.

    Parameters
    ----------
    tolerance : float, seconds
    max_wait : float, seconds (wall time)

    Attributes
    ----------
    counts : Counter
        ``late``, ``duplicate`` camera-frames dropped (also per camera: ``late:cam1``).
    """

    def __init__(self, tolerance: float, max_wait: float):
        self.tolerance = float(tolerance)
        self.max_wait = float(max_wait)
        self.pending: list[FrameSet] = []
        self.newest: dict[str, float] = {}
        self.last_anchor: float | None = None
        self.counts: Counter = Counter()

    def _drop(self, reason: str, camera: str) -> str:
        self.counts[reason] += 1
        self.counts[f"{reason}:{camera}"] += 1
        return reason

    def add(self, camera: str, time: float, payload, now: float, patient: bool = False) -> str:
        """Offer one camera-frame.

        Parameters
        ----------
        camera : str
        time : float, seconds, the frame's time
        payload : anything (the frame's detections)
        now : float, seconds, the master's monotonic clock
        patient : bool
            A frame of a free-running source: a set it opens does not time out (see :class:`FrameSet`).

        Returns
        -------
        str: ``ok``, ``late`` (its set was handed out already) or ``duplicate`` (the set has this camera)
        """
        self.newest[camera] = max(time, self.newest.get(camera, time))
        if self.last_anchor is not None and time <= self.last_anchor + self.tolerance:
            return self._drop("late", camera)
        anchors = [s.anchor for s in self.pending]
        k = bisect.bisect_left(anchors, time - self.tolerance)
        if k < len(self.pending) and abs(self.pending[k].anchor - time) <= self.tolerance:
            target = self.pending[k]
            if camera in target.frames:
                return self._drop("duplicate", camera)
        else:
            target = FrameSet(anchor=float(time), created=now, patient=patient)
            self.pending.insert(bisect.bisect_left(anchors, time), target)
        target.frames[camera] = payload
        target.times[camera] = float(time)
        return "ok"

    def ready(self, live: set[str], now: float) -> list[FrameSet]:
        """The frame sets that can be handed out now, oldest first.

        Parameters
        ----------
        live : set of str, the cameras whose frames are awaited
        now : float, seconds, the master's monotonic clock
        """
        out = []
        while self.pending:
            s = self.pending[0]
            settled = all(c in s.frames or self.newest.get(c, float("-inf")) > s.anchor + self.tolerance
                          for c in live)
            timed_out = not s.patient and now - s.created >= self.max_wait
            if not (settled or timed_out or len(self.pending) > MAX_PENDING):
                break
            out.append(self.pending.pop(0))
            self.last_anchor = s.anchor
        return out

    def flush(self) -> list[FrameSet]:
        """Every waiting frame set (at the end of the session)."""
        out, self.pending = self.pending, []
        if out:
            self.last_anchor = out[-1].anchor
        return out
