"""Loading a bench config from TOML: file, text or the built-in default."""

from __future__ import annotations

import copy
import dataclasses
import os
import tomllib
from collections.abc import Iterable, Mapping
from importlib.resources import files
from importlib.resources.abc import Traversable
from types import MappingProxyType
from typing import Any

from hil.config._reader import TableReader, show, suggestion, toml_type
from hil.config.calibration import CalibrationSection
from hil.config.mock import VCO_DEFAULTS, MockSection, MockTarget
from hil.config.model import BenchConfig, check_consistency
from hil.config.output import CanOutputSection, OutputSection
from hil.config.overrides import apply_overrides, blame
from hil.config.sections import (
    ArraySection,
    BenchSection,
    LinksSection,
    ProcessingSection,
    RecordingSection,
    TimingSection,
)
from hil.errors import ConfigError
from hil.schedule import Waveform, known_kinds, waveform_class, waveform_from_dict

__all__ = ["DEFAULT_SOURCE", "SECTION_KEYS", "default_config_path", "load_config", "load_config_text"]

DEFAULT_SOURCE = "<built-in default>"
"""``BenchConfig.source`` of the built-in default config."""

SECTION_KEYS: Mapping[str, tuple[str, ...]] = MappingProxyType({
    "bench": BenchSection.KEYS,
    "links": LinksSection.KEYS,
    "timing": TimingSection.KEYS,
    "array": ArraySection.KEYS,
    "waveform": ("kind",),  # the other keys depend on the kind (hil.methods)
    "calibration": CalibrationSection.KEYS,
    "processing": ProcessingSection.KEYS,
    "recording": RecordingSection.KEYS,
    "mock": MockSection.KEYS,
    "output": OutputSection.KEYS,
})
"""Top-level sections and the keys each accepts."""

# Nested keys, for suggestions on a key written outside its table.
_NESTED_KEYS = {"mock.vco": tuple(VCO_DEFAULTS), "mock.targets": MockTarget.KEYS, "output.can": CanOutputSection.KEYS}


def default_config_path() -> Traversable:
    """The built-in default mock bench config (``hil/defaults/default.toml``)."""
    return files("hil").joinpath("defaults", "default.toml")


def load_config(path: str | os.PathLike[str] | None = None, *, overrides: Iterable[str] = ()) -> BenchConfig:
    """Read and validate a bench config file.

    Parameters
    ----------
    path : str or os.PathLike, optional
        TOML file. ``None`` loads the built-in default mock bench
        (:func:`default_config_path`).
    overrides : iterable of str, optional
        ``"key=value"`` overrides applied before validation (:mod:`hil.config.overrides`).

    Returns
    -------
    BenchConfig
        With ``source`` the path as given (or ``"<built-in default>"``).

    Raises
    ------
    ConfigError
        If the file cannot be read, is not valid TOML, or a value is invalid; the
        message names the dotted key and the file.
    """
    if path is None:
        return load_config_text(default_config_path().read_text(encoding="utf-8"), source=DEFAULT_SOURCE,
                                overrides=overrides)
    source = os.fspath(path)
    try:
        with open(source, encoding="utf-8") as f:
            text = f.read()
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise ConfigError(f"cannot read config file {source!r}: {reason}") from exc
    return load_config_text(text, source=source, overrides=overrides)


def load_config_text(text: str, *, source: str = "<string>", overrides: Iterable[str] = ()) -> BenchConfig:
    """Validate a bench config given as TOML text.

    Parameters
    ----------
    text : str
        TOML document (see ``docs/configuration.md`` for the keys).
    source : str, optional
        Named in error messages and kept as ``BenchConfig.source``.
    overrides : iterable of str, optional
        ``"key=value"`` overrides applied before validation (:mod:`hil.config.overrides`).

    Raises
    ------
    ConfigError
        On a TOML syntax error (with tomllib's line and column), an unknown section or
        key (with the closest known key), a wrong type, a value out of range, or an
        inconsistency between sections. The message ends with ``(in <source>)``.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"TOML syntax error: {exc} (in {source})") from exc
    parsed = []
    try:
        parsed = apply_overrides(data, overrides)
        return _build(data, source)
    except ConfigError as exc:
        raise ConfigError(f"{blame(str(exc), parsed)} (in {source})") from exc


def _check_top_level(data: Mapping[str, Any]) -> None:
    for name, value in data.items():
        if name in SECTION_KEYS:
            continue
        if isinstance(value, Mapping):
            hint = suggestion(name, SECTION_KEYS)
            raise ConfigError(f"[{name}]: unknown section{hint}; sections: {', '.join(SECTION_KEYS)}")
        homes = [f"{s}.{name}" for s, keys in {**SECTION_KEYS, **_NESTED_KEYS}.items() if name in keys]
        where = f" (did you mean {' or '.join(homes)}?)" if homes else ""
        raise ConfigError(f"{name} = {show(value)}: a key outside any section{where}; "
                          f"keys belong in one of the sections {', '.join(SECTION_KEYS)}")


def _waveform(table: Any) -> Waveform:
    """``[waveform]`` through hil.schedule, after an unknown-key check that suggests the closest key."""
    if table is None:
        raise ConfigError(f"[waveform] is missing; it needs kind = one of {', '.join(map(repr, known_kinds()))} "
                          "and that kind's keys")
    if not isinstance(table, Mapping):
        raise ConfigError(f"waveform = {show(table)} must be a table ([waveform]), got {toml_type(table)}")
    cls = waveform_class(table["kind"]) if isinstance(table.get("kind"), str) else None
    if cls is not None:
        TableReader(table, "waveform", ["kind", *(f.name for f in dataclasses.fields(cls))])  # type: ignore[arg-type]
    return waveform_from_dict(table)


def _build(data: Mapping[str, Any], source: str) -> BenchConfig:
    _check_top_level(data)
    bench = BenchSection.from_table(data.get("bench"))
    raw_waveform = data.get("waveform")
    cfg = BenchConfig(
        bench=bench,
        links=LinksSection.from_table(data.get("links"), mode=bench.mode),
        timing=TimingSection.from_table(data.get("timing")),
        array=ArraySection.from_table(data.get("array")),
        waveform=_waveform(raw_waveform),
        waveform_table=MappingProxyType(copy.deepcopy(dict(raw_waveform))),  # type: ignore[arg-type]
        calibration=CalibrationSection.from_table(data.get("calibration")),
        processing=ProcessingSection.from_table(data.get("processing")),
        recording=RecordingSection.from_table(data.get("recording")),
        mock=MockSection.from_table(data.get("mock")),
        output=OutputSection.from_table(data.get("output")),
        source=source,
    )
    check_consistency(cfg)
    return cfg
