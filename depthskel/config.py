"""Stage configurations: dataclasses loaded from TOML and validated on load.

Each stage declares one dataclass whose fields are made with :func:`option`,
which records a one-line doc, an allowed range or set of choices. Nested
dataclasses become TOML tables. :func:`load` reads a TOML file into such a
class, rejecting unknown keys, wrong types and out-of-range values with an
error that names the file, the key and what was allowed; :func:`save` writes
the resolved configuration (every field, defaults included) beside an output.

Example
-------
>>> @dataclass
... class Demo:
...     images: int = option(100, "how many images", lo=1)
>>> load(Demo, None).images
100
"""

from __future__ import annotations

import dataclasses
import math
import os
import re

try:  # Python 3.11+
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser, published as tomli
    import tomli as tomllib
import typing
from collections.abc import Sequence
from dataclasses import MISSING, dataclass, fields, is_dataclass
from pathlib import Path
from typing import Any

from depthskel.errors import ConfigError, bad_value
from depthskel.io import atomic_write_text
from depthskel.validate import read_text

__all__ = ["option", "load", "from_dict", "to_dict", "save", "dumps", "describe", "dataclass"]


def option(
    default: Any,
    doc: str,
    *,
    lo: float | None = None,
    hi: float | None = None,
    choices: Sequence[Any] | None = None,
    length: int | None = None,
):
    """A documented, validated dataclass field.

    Parameters
    ----------
    default : any
        Default value; lists and dataclass instances are copied per instance.
    doc : str
        What the field means, with its unit.
    lo, hi : float, optional
        Inclusive bounds of a number, or of every element of a list.
    choices : sequence, optional
        Allowed values.
    length : int, optional
        Required length of a list value.
    """
    meta = {"doc": doc, "lo": lo, "hi": hi, "choices": tuple(choices) if choices else None, "length": length}
    if isinstance(default, (list, dict)) or is_dataclass(default):
        import copy

        return dataclasses.field(default_factory=lambda: copy.deepcopy(default), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _type_hints(cls) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _expected(meta: dict, kind: str) -> str:
    parts = [kind]
    if meta.get("choices"):
        parts = ["one of " + ", ".join(repr(c) for c in meta["choices"])]
    if meta.get("lo") is not None and meta.get("hi") is not None:
        parts.append(f"in [{meta['lo']}, {meta['hi']}]")
    elif meta.get("lo") is not None:
        parts.append(f">= {meta['lo']}")
    elif meta.get("hi") is not None:
        parts.append(f"<= {meta['hi']}")
    if meta.get("length") is not None:
        parts.append(f"of length {meta['length']}")
    return " ".join(parts)


class TomlSource:
    """Where config values came from, for messages: the file and the line of each key.

    ``str(source)`` is the file; :meth:`at` adds the line of a dotted key
    (``cloud.min_depth``) when the file's text names it on a line of its own.
    """

    def __init__(self, file: str, text: str | None = None):
        self.file = file
        self.lines = toml_key_lines(text) if text else {}

    def at(self, key: str | None = None) -> str:
        line = self.lines.get(key.split("[")[0]) if key else None
        return self.file if line is None else f"{self.file}:{line}"

    def __str__(self) -> str:
        return self.file


_TOML_TABLE = re.compile(r"^\s*\[\[?\s*([^\]]+?)\s*\]\]?\s*(#.*)?$")
_TOML_PART = r"""(?:[A-Za-z0-9_-]+|"[^"]*"|'[^']*')"""
_TOML_KEY = re.compile(rf"^\s*({_TOML_PART}(?:\s*\.\s*{_TOML_PART})*)\s*=")


def _dotted(key: str) -> str:
    return ".".join(part.strip().strip("\"'") for part in re.split(r"\.(?=(?:[^\"']|\"[^\"]*\"|'[^']*')*$)", key))


def toml_key_lines(text: str) -> dict[str, int]:
    """Line (1-based) of each dotted key set in TOML text, tables included (best effort, for messages).

    >>> toml_key_lines("a = 1\\n[cloud]\\nmin_depth = 0.4")["cloud.min_depth"]
    3
    """
    lines: dict[str, int] = {}
    prefix = ""
    for n, line in enumerate(text.split("\n"), 1):
        m = _TOML_TABLE.match(line)
        if m:
            prefix = _dotted(m.group(1)) + "."
            lines.setdefault(prefix[:-1], n)
            continue
        m = _TOML_KEY.match(line)
        if m:
            lines.setdefault(prefix + _dotted(m.group(1)), n)
    return lines


def _at(where, key: str) -> str:
    return where.at(key) if hasattr(where, "at") else str(where)


def _bad(where, key: str, value, expected: str) -> ConfigError:
    return ConfigError(bad_value(_at(where, key), key, value, expected))


def _check_number(value, meta, where, key, kind):
    if isinstance(value, float) and not math.isfinite(value):
        raise _bad(where, key, value, _expected(meta, kind))
    lo, hi = meta.get("lo"), meta.get("hi")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise _bad(where, key, value, _expected(meta, kind))


def _unwrap_optional(hint):
    """``X`` of ``Optional[X]`` / ``X | None`` (and whether None is allowed), else ``hint``."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin is typing.Union or (origin is not None and str(origin) == "<class 'types.UnionType'>"):
        return next(a for a in args if a is not type(None)), type(None) in args
    return hint, False


def _coerce_bool(value, hint, meta, where, key):
    if not isinstance(value, bool):
        raise _bad(where, key, value, "true or false")
    return value


def _coerce_int(value, hint, meta, where, key):
    if isinstance(value, bool) or not isinstance(value, int):
        raise _bad(where, key, value, _expected(meta, "an integer"))
    _check_number(value, meta, where, key, "an integer")
    return value


def _coerce_float(value, hint, meta, where, key):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _bad(where, key, value, _expected(meta, "a number"))
    try:
        value = float(value)
    except OverflowError:  # an integer beyond the float range
        raise _bad(where, key, value, _expected(meta, "a number")) from None
    _check_number(value, meta, where, key, "a number")
    return value


def _coerce_str(value, hint, meta, where, key):
    if not isinstance(value, str):
        raise _bad(where, key, value, _expected(meta, "a string"))
    return value


def _coerce_list(value, hint, meta, where, key):
    if not isinstance(value, (list, tuple)):
        raise _bad(where, key, value, _expected(meta, "a list"))
    if meta.get("length") is not None and len(value) != meta["length"]:
        raise _bad(where, key, value, _expected(meta, "a list"))
    args = typing.get_args(hint)
    inner = args[0] if args else Any
    if inner is Any:
        return list(value)
    item_meta = dict(meta, length=None)
    out = [_coerce(v, inner, item_meta, where, f"{key}[{i}]") for i, v in enumerate(value)]
    if _is_range(hint, meta) and out[0] > out[1]:
        raise _bad(where, key, value, f"(low, high) with low <= high, {_expected(meta, 'a list')}")
    return out


def _coerce_table(value, hint, meta, where, key):
    if not isinstance(value, dict):
        raise _bad(where, key, value, "a table")
    return from_dict(hint, value, where, prefix=key + ".")


def _is_range(hint, meta) -> bool:
    """A length-2 list of numbers is a (low, high) range (every such option of the project's configs is)."""
    args = typing.get_args(hint)
    return meta.get("length") == 2 and bool(args) and args[0] in (int, float)


_COERCE = {bool: _coerce_bool, int: _coerce_int, float: _coerce_float, str: _coerce_str}
"""Checker of each scalar field type: value, hint, meta, where, key -> the checked value."""


def _coerce(value, hint, meta, where, key):
    """``value`` checked against the field's type ``hint`` and its option ``meta``, or ConfigError."""
    hint, nullable = _unwrap_optional(hint)
    if value is None and nullable:
        return None
    if hint in _COERCE:
        value = _COERCE[hint](value, hint, meta, where, key)
    elif typing.get_origin(hint) in (list, tuple):
        return _coerce_list(value, hint, meta, where, key)
    elif is_dataclass(hint):
        return _coerce_table(value, hint, meta, where, key)
    if meta.get("choices") and value not in meta["choices"]:
        raise _bad(where, key, value, _expected(meta, "a value"))
    return value


def _check_min_max(obj, where, prefix: str) -> None:
    """Every ``min_X`` below its ``max_X`` in one config dataclass (cross-field rule of every config)."""
    names = {f.name for f in fields(obj)}
    for name in sorted(names):
        if name.startswith("min_") and "max_" + name[4:] in names:
            lo, hi = getattr(obj, name), getattr(obj, "max_" + name[4:])
            if isinstance(lo, (int, float)) and isinstance(hi, (int, float)) and not lo < hi:
                raise _bad(where, prefix + name, lo, f"< {prefix}max_{name[4:]} ({hi!r})")


def from_dict(cls, data: dict, where="<config>", prefix: str = ""):
    """Build and validate a config dataclass from a plain dict.

    Missing keys take their defaults; unknown keys are an error naming them.
    Besides each field's type and range, two cross-field rules hold for
    every config: ``min_X < max_X`` when a class has both, and ``low <=
    high`` in every length-2 list of numbers (all of them are ranges).

    Parameters
    ----------
    cls : dataclass type
    data : dict
    where : str or TomlSource
        Where the values came from (the file, and the line of each key).
    prefix : str
        Dotted path of ``cls`` in the whole config (``"cloud."``).
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{_at(where, prefix[:-1])}: expected a table of settings, got {type(data).__name__}")
    hints = _type_hints(cls)
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(data) - set(known), key=str)
    if unknown:
        raise ConfigError(
            f"{_at(where, prefix + str(unknown[0]))}: unknown key '{prefix}{unknown[0]}'; known keys are "
            + ", ".join(prefix + k for k in known)
        )
    kwargs = {}
    for name, f in known.items():
        if name in data:
            kwargs[name] = _coerce(data[name], hints[name], dict(f.metadata), where, prefix + name)
        elif f.default is MISSING and f.default_factory is MISSING:
            raise ConfigError(f"{where}: missing required key '{prefix}{name}'")
    obj = cls(**kwargs)
    _check_min_max(obj, where, prefix)
    check = getattr(obj, "validate", None)
    if check is not None:
        check(str(where))
    return obj


def read_toml(path: str | os.PathLike) -> tuple[dict, str]:
    """A TOML file's tables and its text; ConfigError naming the file (and line) if it is not UTF-8 TOML."""
    text = read_text(path, "a TOML config", ConfigError)
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except (RecursionError, ValueError) as exc:  # nesting too deep for the parser, huge integers
        raise ConfigError(f"{path}: not valid TOML: {type(exc).__name__}: {exc}") from None


def _apply_overrides(data: dict, overrides: dict, where: str) -> None:
    for key, value in overrides.items():
        if value is None:
            continue
        node = data
        *parents, leaf = key.split(".")
        for depth, p in enumerate(parents):
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                table = ".".join(parents[: depth + 1])
                raise ConfigError(bad_value(where, table, node, f"a table (the command line sets '{key}')"))
        node[leaf] = value


def load(cls, path: str | os.PathLike | None, overrides: dict | None = None):
    """Load a config dataclass from a TOML file (or the defaults if ``path`` is None).

    Parameters
    ----------
    cls : dataclass type
    path : path or None
    overrides : dict, optional
        Values that replace the file's (command-line options); dotted keys
        (``"noise.model"``) reach nested tables.

    Raises
    ------
    ConfigError
        Naming the file, the line of the key (when the file names it on a
        line of its own) and the key: not UTF-8, not TOML, an unknown key, a
        value of the wrong type or out of range, a broken cross-field rule.
    """
    where: str | TomlSource = str(path) if path is not None else "<defaults>"
    data: dict = {}
    if path is not None:
        path = Path(path)
        if not path.is_file():
            raise ConfigError(f"{where}: config file not found")
        data, text = read_toml(path)
        where = TomlSource(str(path), text)
    _apply_overrides(data, overrides or {}, str(where))
    return from_dict(cls, data, where)


def to_dict(obj) -> dict:
    """The config as a plain dict (nested tables for nested dataclasses)."""
    return dataclasses.asdict(obj)


def flatten(d: dict, prefix: str = "") -> dict:
    """A nested dict as one level of dotted keys (``{"a": {"b": 1}}`` -> ``{"a.b": 1}``), in order."""
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if value is None:
        raise ConfigError("cannot write None to TOML")
    raise ConfigError(f"cannot write {type(value).__name__} to TOML")


def dumps(obj, with_docs: bool = True) -> str:
    """TOML text of a config dataclass, with each field's doc as a comment."""
    lines: list[str] = []

    def emit(o, table: str):
        scalars = [f for f in fields(o) if not is_dataclass(getattr(o, f.name))]
        nested = [f for f in fields(o) if is_dataclass(getattr(o, f.name))]
        if table:
            lines.append(f"\n[{table}]")
        for f in scalars:
            value = getattr(o, f.name)
            if value is None:
                continue
            if with_docs and f.metadata.get("doc"):
                lines.append(f"# {f.metadata['doc']}")
            lines.append(f"{f.name} = {_toml_value(value)}")
        for f in nested:
            emit(getattr(o, f.name), f"{table}.{f.name}" if table else f.name)

    emit(obj, "")
    return "\n".join(lines).lstrip("\n") + "\n"


def save(obj, path: str | os.PathLike) -> Path:
    """Write the resolved config as TOML (atomically) and return the path."""
    return atomic_write_text(path, dumps(obj))


def describe(cls, prefix: str = "") -> list[tuple[str, str, str]]:
    """(key, default, doc with range) rows of every field, for documentation."""
    rows = []
    hints = _type_hints(cls)
    for f in fields(cls):
        hint = hints[f.name]
        if is_dataclass(hint):
            rows.extend(describe(hint, prefix + f.name + "."))
            continue
        default = f.default if f.default is not MISSING else f.default_factory()
        meta = dict(f.metadata)
        rng = _expected(meta, "").strip()
        doc = meta.get("doc", "") + (f" ({rng})" if rng else "")
        rows.append((prefix + f.name, repr(default), doc))
    return rows
