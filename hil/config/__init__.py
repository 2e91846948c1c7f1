"""Bench configuration: TOML in, a validated :class:`BenchConfig` out.

::

    cfg = load_config("examples/fmcw.toml")   # or load_config() for the built-in mock bench
    cfg.timing.sample_rate_hz, cfg.waveform, cfg.array.positions_m
    print(cfg.to_toml())                      # the resolved config, defaults filled in

Every error is a :class:`~hil.errors.ConfigError` naming the dotted key
(``timing.gate_delay_s``) and the source file, raised before anything is sent to a
board. Keys, units, defaults and ranges: ``docs/configuration.md``.
"""

from hil.config.calibration import CALIBRATION_MODES, CalibrationSection
from hil.config.loader import DEFAULT_SOURCE, SECTION_KEYS, default_config_path, load_config, load_config_text
from hil.config.mock import VCO_DEFAULTS, MockSection, MockTarget
from hil.config.model import BenchConfig
from hil.config.output import CanOutputSection, OutputSection
from hil.config.sections import (
    BOARDS,
    COMPRESSIONS,
    DEFAULT_LINK_KINDS,
    LINK_KINDS,
    LINK_SCHEMES,
    MODES,
    ArraySection,
    BenchSection,
    LinksSection,
    ProcessingSection,
    RecordingSection,
    TimingSection,
)

__all__ = [
    "BenchConfig",
    "BenchSection",
    "LinksSection",
    "TimingSection",
    "ArraySection",
    "CalibrationSection",
    "ProcessingSection",
    "RecordingSection",
    "MockSection",
    "MockTarget",
    "OutputSection",
    "CanOutputSection",
    "load_config",
    "load_config_text",
    "default_config_path",
    "DEFAULT_SOURCE",
    "SECTION_KEYS",
    "MODES",
    "BOARDS",
    "LINK_KINDS",
    "LINK_SCHEMES",
    "DEFAULT_LINK_KINDS",
    "CALIBRATION_MODES",
    "COMPRESSIONS",
    "VCO_DEFAULTS",
]
