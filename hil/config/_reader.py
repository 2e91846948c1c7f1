"""Reading one TOML table: typed values and range checks whose errors name the dotted key.

Every section parser goes through :class:`TableReader`, so type rules are the same
everywhere: integers are accepted where floats are expected, booleans are never numbers,
and floats are never integers. Errors are raised without the source file; the loader
appends it (one place, see :mod:`hil.config.loader`).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from hil.errors import ConfigError

__all__ = ["REQUIRED", "TableReader", "plain", "show", "show_limit", "suggestion", "toml_type", "unit_of"]

REQUIRED: Any = object()
"""Sentinel default: the key must be present."""

# Unit shown after a value in messages, from the key's SI suffix (docs/conventions.md).
_UNITS = (("_mps", " m/s"), ("_hz", " Hz"), ("_deg", " deg"), ("_s", " s"), ("_m", " m"))

_TOML_TYPES = {bool: "boolean", int: "integer", float: "float", str: "string", list: "array", dict: "table"}


def unit_of(key: str) -> str:
    """Unit suffix for messages about ``key`` (``" Hz"`` for ``f_min_hz``), or ``""``."""
    for suffix, unit in _UNITS:
        if key.endswith(suffix):
            return unit
    return ""


def show(value: Any) -> str:
    """A value as it would read in TOML (``true``, ``'serial'``, ``2e-06``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value)


def show_limit(limit: float) -> str:
    """A limit for messages: ``0`` rather than ``0.0``, else the exact repr."""
    if isinstance(limit, float) and limit.is_integer() and abs(limit) < 1e15:
        return str(int(limit))
    return repr(limit)


def toml_type(value: Any) -> str:
    """TOML name of a parsed value's type."""
    return _TOML_TYPES.get(type(value), type(value).__name__)


def suggestion(name: str, known: Iterable[str], *, prefix: str = "") -> str:
    """`` (did you mean 'prefix.close'?)`` for the closest known name, or ``""``."""
    close = difflib.get_close_matches(name, list(known), n=1, cutoff=0.6)
    return f" (did you mean {prefix}{close[0]}?)" if close else ""


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_integer(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


class TableReader:
    """Typed access to one TOML table, named by its dotted path.

    Parameters
    ----------
    data : Mapping or None
        The parsed table (``None``: the table is absent, every key takes its default).
    path : str
        Dotted path of the table, e.g. ``"timing"`` or ``"mock.targets[1]"``.
    keys : iterable of str
        Every key this table accepts; any other key is an error naming the closest one.

    Raises
    ------
    ConfigError
        If ``data`` is not a table or holds an unknown key.
    """

    def __init__(self, data: Any, path: str, keys: Iterable[str]) -> None:
        if data is None:
            data = {}
        if not isinstance(data, Mapping):
            raise ConfigError(f"{path} = {show(data)} must be a table ([{path}]), got {toml_type(data)}")
        self.data: Mapping[str, Any] = data
        self.path = path
        self.keys = tuple(keys)
        for key in data:
            if key not in self.keys:
                hint = suggestion(key, self.keys, prefix=f"{path}.")
                raise ConfigError(f"{self.key(key)}: unknown key{hint}; [{path}] accepts: {', '.join(self.keys)}")

    # -- basics ---------------------------------------------------------------------
    def key(self, name: str) -> str:
        """Dotted name of ``name`` in this table."""
        return f"{self.path}.{name}"

    def has(self, name: str) -> bool:
        """Whether ``name`` is given in the table."""
        return name in self.data

    def fail(self, name: str, value: Any, rule: str) -> ConfigError:
        """Error ``<path>.<name> = <value> <rule>`` (to be raised by the caller)."""
        return ConfigError(f"{self.key(name)} = {show(value)} {rule}")

    def _raw(self, name: str, default: Any) -> Any:
        if name in self.data:
            return self.data[name]
        if default is REQUIRED:
            raise ConfigError(f"{self.key(name)} is missing (required in [{self.path}])")
        return default

    def _bounds(self, name: str, value: Any, gt: float | None, ge: float | None,
                lt: float | None, le: float | None) -> None:
        unit = unit_of(name)
        rules = [f"{op} {show_limit(limit)}{unit}" for op, limit in ((">", gt), (">=", ge), ("<", lt), ("<=", le))
                 if limit is not None]
        ok = ((gt is None or value > gt) and (ge is None or value >= ge)
              and (lt is None or value < lt) and (le is None or value <= le))
        if not ok:
            raise self.fail(name, value, "must be " + " and ".join(rules))

    # -- scalars --------------------------------------------------------------------
    def number(self, name: str, default: Any = REQUIRED, *, gt: float | None = None, ge: float | None = None,
               lt: float | None = None, le: float | None = None) -> float:
        """A finite float (an integer is accepted); ``None`` default means optional."""
        value = self._raw(name, default)
        if value is None:
            return None  # type: ignore[return-value]
        if not _is_number(value):
            raise self.fail(name, value, f"must be a number, got {toml_type(value)}")
        if not math.isfinite(value):
            raise self.fail(name, value, "must be finite")
        self._bounds(name, value, gt, ge, lt, le)
        return float(value)

    def integer(self, name: str, default: Any = REQUIRED, *, ge: int | None = None,
                le: int | None = None) -> int:
        """An integer (floats and booleans refused); ``None`` default means optional."""
        value = self._raw(name, default)
        if value is None:
            return None  # type: ignore[return-value]
        if not _is_integer(value):
            raise self.fail(name, value, f"must be an integer, got {toml_type(value)}")
        self._bounds(name, value, None, ge, None, le)
        return int(value)

    def boolean(self, name: str, default: Any = REQUIRED) -> bool:
        """``true`` or ``false``."""
        value = self._raw(name, default)
        if not isinstance(value, bool):
            raise self.fail(name, value, f"must be true or false, got {toml_type(value)}")
        return value

    def string(self, name: str, default: Any = REQUIRED, *, choices: Sequence[str] | None = None) -> str:
        """A non-empty string, one of ``choices`` if given."""
        value = self._raw(name, default)
        if not isinstance(value, str):
            raise self.fail(name, value, f"must be a string, got {toml_type(value)}")
        if choices is not None and value not in choices:
            hint = suggestion(value, choices)
            raise self.fail(name, value, f"must be one of {', '.join(map(repr, choices))}{hint}")
        if not value:
            raise self.fail(name, value, "must not be empty")
        return value

    # -- arrays ---------------------------------------------------------------------
    def _array(self, name: str, default: Any, min_len: int) -> list[Any] | None:
        value = self._raw(name, default)
        if value is None:
            return None
        if not isinstance(value, (list, tuple)):
            raise self.fail(name, value, f"must be an array, got {toml_type(value)}")
        if len(value) < min_len:
            raise self.fail(name, value, f"must hold at least {min_len} value{'s' if min_len > 1 else ''}")
        return list(value)

    def numbers(self, name: str, default: Any = REQUIRED, *, min_len: int = 1,
                gt: float | None = None, ge: float | None = None) -> tuple[float, ...]:
        """An array of finite floats (integers accepted), each checked like :meth:`number`."""
        items = self._array(name, default, min_len)
        if items is None:
            return None  # type: ignore[return-value]
        element = TableReader({f"{name}[{i}]": v for i, v in enumerate(items)}, self.path,
                              [f"{name}[{i}]" for i in range(len(items))])
        return tuple(element.number(f"{name}[{i}]", gt=gt, ge=ge) for i in range(len(items)))

    def integers(self, name: str, default: Any = REQUIRED, *, min_len: int = 1,
                 ge: int | None = None, le: int | None = None) -> tuple[int, ...]:
        """An array of integers, each checked like :meth:`integer`."""
        items = self._array(name, default, min_len)
        if items is None:
            return None  # type: ignore[return-value]
        element = TableReader({f"{name}[{i}]": v for i, v in enumerate(items)}, self.path,
                              [f"{name}[{i}]" for i in range(len(items))])
        return tuple(element.integer(f"{name}[{i}]", ge=ge, le=le) for i in range(len(items)))

    # -- nested tables --------------------------------------------------------------
    def table(self, name: str, keys: Iterable[str]) -> TableReader:
        """Reader of the sub-table ``name`` (empty if absent)."""
        return TableReader(self.data.get(name), self.key(name), keys)

    def tables(self, name: str, keys: Iterable[str]) -> list[TableReader]:
        """Readers of the array of tables ``name`` (``[[path.name]]``; empty if absent)."""
        value = self.data.get(name, [])
        if not isinstance(value, list):
            raise self.fail(name, value, f"must be an array of tables ([[{self.key(name)}]]), got {toml_type(value)}")
        return [TableReader(item, f"{self.key(name)}[{i}]", keys) for i, item in enumerate(value)]


def plain(value: Any) -> Any:
    """Plain TOML-ready data: dataclasses and mappings to dicts (``None`` dropped), tuples to lists."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        value = {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {k: plain(v) for k, v in value.items() if v is not None}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    return value
