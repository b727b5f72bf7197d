"""SIGINT and SIGTERM as a request to stop after the current frame.

Inside ``with StopRequest() as stop:`` the two signals set ``stop.signal``
instead of ending the process; a loop checks :attr:`StopRequest.requested`
after each frame, closes its outputs (valid, complete files of the frames
done) and raises :class:`~depthskel.errors.Interrupted`, which the command
line turns into exit status 130 (SIGINT) or 143 (SIGTERM) and a one-line
message, no traceback. A second signal stops at once: it raises
``Interrupted`` wherever the job is, and the job drops what it staged.
"""

from __future__ import annotations

import signal
import threading

from depthskel.errors import Interrupted

SIGNALS = (signal.SIGINT, signal.SIGTERM)


def exit_code(signum: int) -> int:
    """128 + the signal number: the shell's status of a process ended by that signal."""
    return 128 + int(signum)


class StopRequest:
    """Context manager catching SIGINT / SIGTERM for the duration of a job (main thread only).

    Attributes
    ----------
    signal : int or None
        The first signal received.
    """

    def __init__(self):
        self.signal: int | None = None
        self._old: dict = {}

    def __enter__(self) -> StopRequest:
        if threading.current_thread() is threading.main_thread():
            for s in SIGNALS:
                self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for s, handler in self._old.items():
            signal.signal(s, handler)
        self._old.clear()

    def _handle(self, signum, frame) -> None:
        if self.signal is not None:  # the second signal: stop now
            raise self.interrupted("a second signal: stopped at once, nothing written (earlier outputs kept)",
                                   signum=signum)
        self.signal = signum

    @property
    def requested(self) -> bool:
        return self.signal is not None

    def interrupted(self, message: str, result: dict | None = None, signum: int | None = None) -> Interrupted:
        """The :class:`Interrupted` to raise, named after the signal received."""
        signum = self.signal if signum is None else signum
        name = signal.Signals(signum).name
        return Interrupted(f"{name}: {message}", name, exit_code(signum), result)
