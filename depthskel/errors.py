"""Error types and the one wording used for bad input everywhere.

Every message names where the bad value came from (file, key or argument),
the value and what was expected, so a user can fix it without reading code.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class ProjectError(Exception):
    """Base class of every error the project raises on purpose."""


class ConfigError(ProjectError, ValueError):
    """A configuration file or value is missing, malformed or out of range."""


class DataError(ProjectError, ValueError):
    """A dataset, recording, model or other input file is unusable."""


class Interrupted(ProjectError):
    """A job stopped on SIGINT or SIGTERM after closing its output cleanly.

    Attributes
    ----------
    signal_name : str, "SIGINT" or "SIGTERM"
    exit_code : int
        128 + the signal number (130 for SIGINT, 143 for SIGTERM), the
        shell's convention for a process ended by that signal.
    result : dict or None
        What the job returns normally, for the frames done (None when it
        stopped before writing anything).
    """

    def __init__(self, message: str, signal_name: str, exit_code: int, result: dict | None = None):
        super().__init__(message)
        self.signal_name = signal_name
        self.exit_code = exit_code
        self.result = result


EXIT_BAD_INPUT = 2
"""Exit status of a command stopped by a :class:`ProjectError` (bad input), as argparse's usage errors."""


def exit_code(exc: ProjectError) -> int:
    """The exit status of a command that stopped with ``exc`` (130 / 143 when interrupted, else 2)."""
    return exc.exit_code if isinstance(exc, Interrupted) else EXIT_BAD_INPUT


MAX_VALUE_REPR = 80
"""Characters of a bad value shown in a message (a whole list read from a file would drown it)."""


def short_repr(value) -> str:
    """``repr(value)``, cut to :data:`MAX_VALUE_REPR` characters with '...'."""
    text = repr(value)
    return text if len(text) <= MAX_VALUE_REPR else text[: MAX_VALUE_REPR - 3] + "..."


def bad_value(where: str, key: str, value, expected: str) -> str:
    """The one wording of a bad-value message.

    >>> bad_value("configs/a.toml", "images", -1, "an integer >= 1")
    "configs/a.toml: key 'images' is -1; expected an integer >= 1"
    """
    return f"{where}: key '{key}' is {short_repr(value)}; expected {expected}"


def check_shape(name: str, array, expected: Sequence[int | None]) -> None:
    """Raise ValueError naming ``name`` unless ``array`` has the expected shape.

    ``None`` in ``expected`` matches any size on that axis.
    """
    shape = np.shape(array)
    ok = len(shape) == len(expected) and all(
        e is None or e == s for s, e in zip(shape, expected, strict=True)
    )
    if not ok:
        want = "(" + ", ".join("n" if e is None else str(e) for e in expected) + ")"
        raise ValueError(f"{name}: expected shape {want}, got {tuple(shape)}")
