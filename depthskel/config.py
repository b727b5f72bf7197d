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
try:  # Python 3.11+
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser, published as tomli
    import tomli as tomllib
import typing
from dataclasses import MISSING, dataclass, fields, is_dataclass
from pathlib import Path
from typing import Any, Sequence

from depthskel.errors import ConfigError, bad_value
from depthskel.io import atomic_write_text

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


def _check_number(value, meta, where, key, kind):
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(bad_value(where, key, value, _expected(meta, kind)))
    lo, hi = meta.get("lo"), meta.get("hi")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ConfigError(bad_value(where, key, value, _expected(meta, kind)))


def _coerce(value, hint, meta, where, key):
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin is typing.Union or (origin is not None and str(origin) == "<class 'types.UnionType'>"):
        if value is None and type(None) in args:
            return None
        hint = next(a for a in args if a is not type(None))
        origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(bad_value(where, key, value, "true or false"))
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(bad_value(where, key, value, _expected(meta, "an integer")))
        _check_number(value, meta, where, key, "an integer")
    elif hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(bad_value(where, key, value, _expected(meta, "a number")))
        value = float(value)
        _check_number(value, meta, where, key, "a number")
    elif hint is str:
        if not isinstance(value, str):
            raise ConfigError(bad_value(where, key, value, _expected(meta, "a string")))
    elif origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(bad_value(where, key, value, _expected(meta, "a list")))
        if meta.get("length") is not None and len(value) != meta["length"]:
            raise ConfigError(bad_value(where, key, value, _expected(meta, "a list")))
        inner = args[0] if args else Any
        item_meta = dict(meta, length=None, choices=meta.get("choices"))
        value = [
            _coerce(v, inner, item_meta, where, f"{key}[{i}]") if inner is not Any else v
            for i, v in enumerate(value)
        ]
        return value
    elif is_dataclass(hint):
        if not isinstance(value, dict):
            raise ConfigError(bad_value(where, key, value, "a table"))
        return from_dict(hint, value, where, prefix=key + ".")
    if meta.get("choices") and value not in meta["choices"]:
        raise ConfigError(bad_value(where, key, value, _expected(meta, "a value")))
    return value


def from_dict(cls, data: dict, where: str = "<config>", prefix: str = ""):
    """Build and validate a config dataclass from a plain dict.

    Missing keys take their defaults; unknown keys are an error naming them.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a table of settings, got {type(data).__name__}")
    hints = _type_hints(cls)
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ConfigError(
            f"{where}: unknown key '{prefix}{unknown[0]}'; known keys are "
            + ", ".join(prefix + k for k in known)
        )
    kwargs = {}
    for name, f in known.items():
        if name in data:
            kwargs[name] = _coerce(data[name], hints[name], dict(f.metadata), where, prefix + name)
        elif f.default is MISSING and f.default_factory is MISSING:
            raise ConfigError(f"{where}: missing required key '{prefix}{name}'")
    obj = cls(**kwargs)
    check = getattr(obj, "validate", None)
    if check is not None:
        check(where)
    return obj


def load(cls, path: str | os.PathLike | None, overrides: dict | None = None):
    """Load a config dataclass from a TOML file (or the defaults if ``path`` is None).

    Parameters
    ----------
    cls : dataclass type
    path : path or None
    overrides : dict, optional
        Values that replace the file's (command-line options); dotted keys
        (``"noise.model"``) reach nested tables.
    """
    where = str(path) if path is not None else "<defaults>"
    data: dict = {}
    if path is not None:
        path = Path(path)
        if not path.is_file():
            raise ConfigError(f"{where}: config file not found")
        try:
            data = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{where}: not valid TOML: {exc}") from None
    for key, value in (overrides or {}).items():
        if value is None:
            continue
        node = data
        *parents, leaf = key.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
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
