"""Error types and the one wording used for bad input everywhere.

Every message names where the bad value came from (file, key or argument),
the value and what was expected, so a user can fix it without reading code.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np


class ProjectError(Exception):
    """Base class of every error the project raises on purpose."""


class ConfigError(ProjectError, ValueError):
    """A configuration file or value is missing, malformed or out of range."""


class DataError(ProjectError, ValueError):
    """A dataset, recording, model or other input file is unusable."""


def bad_value(where: str, key: str, value, expected: str) -> str:
    """The one wording of a bad-value message.

    >>> bad_value("configs/a.toml", "images", -1, "an integer >= 1")
    "configs/a.toml: key 'images' is -1; expected an integer >= 1"
    """
    return f"{where}: key '{key}' is {value!r}; expected {expected}"


def check_shape(name: str, array, expected: Sequence[int | None]) -> None:
    """Raise ValueError naming ``name`` unless ``array`` has the expected shape.

    ``None`` in ``expected`` matches any size on that axis.
    """
    shape = np.shape(array)
    ok = len(shape) == len(expected) and all(
        e is None or e == s for s, e in zip(shape, expected)
    )
    if not ok:
        want = "(" + ", ".join("n" if e is None else str(e) for e in expected) + ")"
        raise ValueError(f"{name}: expected shape {want}, got {tuple(shape)}")
