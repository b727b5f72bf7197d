"""Per-stage wall-clock timings, collected on every run."""

from __future__ import annotations

import time
from collections import defaultdict
from contextlib import contextmanager

import numpy as np

STAGES: tuple[str, ...] = (
    "read",
    "cloud",
    "detect",
    "fuse",
    "track",
    "frontalize",
    "virtual",
    "classify",
    "joints",
    "video",
)
"""Stage names in pipeline order (the summary prints them in this order)."""


class StageTimes:
    """Milliseconds spent per stage, summed within a frame, kept per frame.

    ``with times("detect"): ...`` adds the block's duration to the current
    frame's "detect" entry; :meth:`end_frame` closes the frame.
    """

    def __init__(self):
        self._current: dict[str, float] = defaultdict(float)
        self.frames: list[dict[str, float]] = []

    @contextmanager
    def __call__(self, stage: str):
        start = time.perf_counter()
        try:
            yield
        finally:
            self._current[stage] += (time.perf_counter() - start) * 1e3

    def add(self, stage: str, ms: float) -> None:
        """Add ``ms`` measured elsewhere (e.g. in worker threads) to the current frame's ``stage``."""
        self._current[stage] += float(ms)

    def end_frame(self) -> dict[str, float]:
        """Close the current frame and return its ms per stage."""
        frame = dict(self._current)
        self.frames.append(frame)
        self._current = defaultdict(float)
        return frame

    def fold_into_last(self) -> None:
        """Add the stages timed since the last :meth:`end_frame` to that frame (e.g. video writing)."""
        if not self.frames:
            self.end_frame()
            return
        for k, v in self._current.items():
            self.frames[-1][k] = self.frames[-1].get(k, 0.0) + v
        self._current = defaultdict(float)

    def median_ms(self) -> dict[str, float]:
        """Median ms per stage over the closed frames (0 where a stage did not run)."""
        names = [s for s in STAGES if any(s in f for f in self.frames)]
        names += sorted({k for f in self.frames for k in f} - set(names))
        return {s: float(np.median([f.get(s, 0.0) for f in self.frames])) for s in names}

    def total_ms(self) -> np.ndarray:
        """(n_frames,) float64, ms: each closed frame's total."""
        return np.array([sum(f.values()) for f in self.frames], dtype=np.float64)

    def summary(self) -> str:
        """One line: median ms per stage, total and frames per second."""
        if not self.frames:
            return "no frames"
        med = self.median_ms()
        total = float(np.median(self.total_ms()))
        fps = 1e3 / total if total > 0 else float("inf")
        stages = " ".join(f"{k} {v:.1f}" for k, v in med.items())
        return f"ms/frame (median): {stages} | total {total:.1f} ms = {fps:.1f} fps"
