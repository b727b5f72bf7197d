"""Progress bars (rate and ETA) and the one-line summary of long jobs."""

from __future__ import annotations

import sys
import time
from contextlib import contextmanager

from tqdm import tqdm


def bar(total: int | None, desc: str, unit: str = "it", disable: bool | None = None) -> tqdm:
    """A progress bar on stderr showing count, rate and ETA.

    When stderr is not a terminal (CI logs) the bar stays on but redraws at
    most every 5 s so logs stay short.
    """
    interactive = sys.stderr.isatty()
    return tqdm(
        total=total,
        desc=desc,
        unit=unit,
        dynamic_ncols=True,
        mininterval=0.2 if interactive else 5.0,
        disable=disable,
        file=sys.stderr,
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
