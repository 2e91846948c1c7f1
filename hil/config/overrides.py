"""``--set key=value`` overrides applied to a parsed config before validation.

::

    load_config("examples/fmcw.toml", overrides=["mock.noise_rms=0.01", "bench.frames=5"])

The key is a dotted path of TOML keys (``waveform.chirps``); an element of an array of
tables is addressed with an index (``mock.targets[1].range_m``). The value is parsed as a
TOML value (``0.01``, ``true``, ``[0, 1]``, ``"hann"``); a bare word that is not a TOML value
(``hann``) is taken as a string, so a shell user need not quote it twice. Missing tables
are created, so an override can add a key a file left at its default. The merged table is
then validated exactly like a file: an unknown key or a bad value is a
:class:`~hil.errors.ConfigError` naming the key, and :func:`blame` adds which ``--set``
put it there.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Iterable, MutableMapping
from typing import Any

from hil.errors import ConfigError

__all__ = ["Override", "parse_override", "apply_overrides", "blame"]

_PART = re.compile(r"^([A-Za-z_][A-Za-z0-9_-]*)(?:\[(\d+)\])?$")

# Alternative spellings of one thing: setting one drops the others from the same table,
# so `--set array.positions_m=[...]` works on a config written with spacing_m/n_elements.
_ALTERNATIVES = {
    ("array", "positions_m"): ("spacing_m", "n_elements"),
    ("array", "spacing_m"): ("positions_m",),
    ("array", "n_elements"): ("positions_m",),
}


class Override:
    """One parsed ``key=value`` override.

    Attributes
    ----------
    text : str
        As given (``"mock.noise_rms=0.01"``), for messages.
    key : str
        The dotted key.
    path : list of (str, int or None)
        Key parts with their array index, if any.
    value : Any
        The parsed TOML value.
    """

    def __init__(self, text: str, key: str, path: list[tuple[str, int | None]], value: Any) -> None:
        self.text, self.key, self.path, self.value = text, key, path, value

    def __repr__(self) -> str:
        return f"Override({self.text!r})"


def _value(raw: str, text: str) -> Any:
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        pass
    if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_.:/+-]*", raw) and raw not in ("inf", "nan"):
        return raw  # a bare word: the string it spells
    raise ConfigError(f"--set {text}: {raw!r} is not a TOML value (numbers as 1e6, strings as \"text\", "
                      "arrays as [1, 2], booleans as true/false)")


def parse_override(text: str) -> Override:
    """Parse ``key=value``.

    Raises
    ------
    ConfigError
        If there is no ``=``, the key is not a dotted path of TOML names (with optional
        ``[index]``), or the value is neither a TOML value nor a bare word.
    """
    if not isinstance(text, str) or "=" not in text:
        raise ConfigError(f"--set {text}: expected KEY=VALUE, e.g. --set mock.noise_rms=0.01")
    key, raw = (s.strip() for s in text.split("=", 1))
    parts = key.split(".")
    path: list[tuple[str, int | None]] = []
    for part in parts:
        m = _PART.match(part)
        if m is None:
            raise ConfigError(f"--set {text}: {key!r} is not a dotted config key (e.g. timing.sample_rate_hz, "
                              "mock.targets[0].range_m)")
        path.append((m.group(1), int(m.group(2)) if m.group(2) is not None else None))
    if len(path) < 2:
        raise ConfigError(f"--set {text}: {key!r} names no key inside a section (e.g. bench.frames=5)")
    if raw == "":
        raise ConfigError(f"--set {text}: no value after '='")
    return Override(text, key, path, _value(raw, text))


def _descend(table: MutableMapping[str, Any], name: str, index: int | None, ov: Override, where: str) -> Any:
    if name not in table:
        if index is not None:
            raise ConfigError(f"--set {ov.text}: {where}{name} is not an array of tables in this config")
        table[name] = {}
    node = table[name]
    if index is not None:
        if not isinstance(node, list) or not all(isinstance(t, dict) for t in node):
            raise ConfigError(f"--set {ov.text}: {where}{name} is not an array of tables")
        if index >= len(node):
            raise ConfigError(f"--set {ov.text}: {where}{name}[{index}] does not exist "
                              f"({where}{name} has {len(node)} entries)")
        node = node[index]
    if not isinstance(node, dict):
        raise ConfigError(f"--set {ov.text}: {where}{name} is a value, not a table")
    return node


def apply_overrides(data: MutableMapping[str, Any], overrides: Iterable[str | Override]) -> list[Override]:
    """Merge ``overrides`` into the parsed TOML ``data`` in place, in order.

    Returns
    -------
    list of Override
        The parsed overrides (for :func:`blame`).

    Raises
    ------
    ConfigError
        If an override is malformed or walks through a value that is not a table.
    """
    parsed = [o if isinstance(o, Override) else parse_override(o) for o in overrides]
    for ov in parsed:
        node: MutableMapping[str, Any] = data
        where = ""
        for name, index in ov.path[:-1]:
            node = _descend(node, name, index, ov, where)
            where += f"{name}{'' if index is None else f'[{index}]'}."
        name, index = ov.path[-1]
        if index is not None:
            seq = node.get(name)
            if not isinstance(seq, list) or index >= len(seq):
                raise ConfigError(f"--set {ov.text}: {where}{name}[{index}] does not exist")
            seq[index] = ov.value
            continue
        section = ov.path[0][0] if len(ov.path) == 2 else None
        for other in _ALTERNATIVES.get((section, name), ()) if section else ():
            node.pop(other, None)
        node[name] = ov.value
    return parsed


def blame(message: str, overrides: Iterable[Override]) -> str:
    """``message`` with `` (set by --set KEY=VALUE)`` when it names an overridden key."""
    hits = [ov.text for ov in overrides if re.search(rf"(?<![\w.]){re.escape(ov.key)}(?![\w])", message)]
    if not hits:
        return message
    return f"{message} (set by --set {', --set '.join(hits)})"
