"""Progress bars (rate and ETA) and the one-line summary of long jobs."""

from __future__ import annotations

import sys
import time
from contextlib import contextmanager

from tqdm import tqdm

LOG_INTERVAL_S = 5.0
"""seconds between progress lines when stderr is not a terminal (a CI log
gets a dozen lines per minute, not one per frame)."""


class _LineStream:
    """A file that turns tqdm's carriage-return redraws into whole lines.

    On a terminal tqdm redraws one line in place with ``\\r``; in a log file
    those redraws pile up on a single line that only shows when the job ends.
    Here each redraw becomes its own newline-terminated line.
    """

    def __init__(self, stream):
        self._stream = stream
        self._last = ""

    def write(self, text: str) -> int:
        line = text.replace("\r", "").rstrip("\n")
        if line.strip() and line != self._last:  # closing redraws the last state once more
            self._stream.write(line + "\n")
            self._last = line
        return len(text)

    def flush(self) -> None:
        self._stream.flush()


def bar(total: int | None, desc: str, unit: str = "it", disable: bool = False) -> tqdm:
    """A progress bar on stderr showing count, rate and ETA.

    On a terminal it redraws in place; when stderr is not a terminal (CI
    logs, ``2> file``) it writes one line every :data:`LOG_INTERVAL_S`
    seconds, and a last one when it closes.
    """
    interactive = sys.stderr.isatty()
    return tqdm(
        total=total,
        desc=desc,
        unit=unit,
        dynamic_ncols=interactive,
        ncols=None if interactive else 100,
        mininterval=0.2 if interactive else LOG_INTERVAL_S,
        maxinterval=LOG_INTERVAL_S if not interactive else 10.0,
        disable=disable,
        file=sys.stderr if interactive else _LineStream(sys.stderr),
    )


def summary(line: str) -> None:
    """Print the closing one-line summary of a command on stdout."""
    print(line, flush=True)


@contextmanager
def stopwatch():
    """``with stopwatch() as t: ...`` then ``t()`` gives seconds elapsed."""
    start = time.perf_counter()
    end = [None]

    def elapsed() -> float:
        return (end[0] if end[0] is not None else time.perf_counter()) - start

    try:
        yield elapsed
    finally:
        end[0] = time.perf_counter()
