"""The one strict loader: dataclass configs from TOML, with validation of every key and value.

Unknown keys, missing tables, wrong types, and NaN or infinite numbers are errors that name
the file and the key, so a typo never silently falls back to a default. Booleans must be
TOML booleans, integers must be integers, and times must be TOML date-times (a time without
an offset is taken as UTC). Every config file of the project (training configs, ``extract``,
``fit-reward`` and ``validate`` configs, ``reward.toml``) is read through :func:`load_config`
or :func:`from_dict`.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TypeVar

from ais_follow.errors import ConfigError

T = TypeVar("T")


def from_dict(cls: type[T], data: dict[str, Any], where: str) -> T:
    """Build dataclass ``cls`` from a (TOML) dict; nested dataclasses from nested tables.

    Parameters
    ----------
    cls
        The dataclass.
    data
        Values by field name; absent fields keep their defaults.
    where
        File and table, for error messages (e.g. ``"env.toml [vessel]"``).
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a table, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; known: {sorted(fields)}")
    hints = typing.get_type_hints(cls)
    values: dict[str, Any] = {}
    for name, value in data.items():
        values[name] = _convert(hints[name], value, f"{where}.{name}")
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {exc}") from exc
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from exc


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _utc(value: datetime) -> datetime:
    return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


_SCALARS: dict[Any, tuple[Any, str, Any]] = {
    float: (_is_number, "a finite number", float),
    datetime: (lambda v: isinstance(v, datetime), "a TOML date-time", _utc),
    int: (lambda v: isinstance(v, int) and not isinstance(v, bool), "an integer", int),
    bool: (lambda v: isinstance(v, bool), "true or false", bool),
    str: (lambda v: isinstance(v, str), "text", str),
}


def _convert(hint: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint):
        return from_dict(hint, value, where)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(hint) if a is not type(None)]
        return _convert(options[0], value, where) if options else value
    if hint in _SCALARS:
        check, expected, cast = _SCALARS[hint]
        if not check(value):
            raise ConfigError(f"{where}: expected {expected}, got {value!r}")
        return cast(value)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        args = typing.get_args(hint)
        return tuple(_convert(args[0], v, where) for v in value) if args else tuple(value)
    return value


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, with errors naming the file."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a UTF-8 text file ({exc.reason})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from exc


def load_config(cls: type[T], path: str | Path | None, table: str | None = None) -> T:
    """Read dataclass ``cls`` from a TOML file (its defaults where ``path`` is ``None``).

    Parameters
    ----------
    cls
        The config dataclass.
    path
        TOML file; ``None``: the dataclass defaults.
    table
        Read this top-level table (other tables are then errors too); ``None``: the whole file.
    """
    if path is None:
        return cls()
    data = read_toml(path)
    if table is None:
        return from_dict(cls, data, str(path))
    unknown = sorted(set(data) - {table})
    if unknown:
        raise ConfigError(f"{path}: unknown table(s) {unknown}; expected [{table}]")
    return from_dict(cls, data.get(table, {}), f"{path} [{table}]")


def to_dict(config: Any) -> dict[str, Any]:
    """A dataclass config as a TOML-ready dict (tuples as lists, no None values)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if dataclasses.is_dataclass(value):
            out[f.name] = to_dict(value)
        elif isinstance(value, tuple):
            out[f.name] = list(value)
        elif isinstance(value, float) and not math.isfinite(value):
            continue  # TOML has inf, but our loader refuses it: leave the default to stand
        elif value is not None:
            out[f.name] = value
    return out
