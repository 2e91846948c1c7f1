"""Data types of the schedule: what a waveform yields and what the compiler produces.

A *frame* is a sequence of ticks of the ADC sample clock (the ADC board is the clock
master). Per tick the boards play: the modulator's DAC code, the receive element, and
whether the reception gate opens; a gated tick is sampled ``gate_delay_s`` after its
start. :class:`TickPlan` is the waveform's wish per tick (frequencies in Hz, labels);
:class:`Schedule` is the compiled, validated result (DAC codes from the V-f table) plus
the per-sample labels the processing and the recording use.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from hil.errors import ConfigError

__all__ = ["TickPlan", "Schedule", "TICK_FIELDS", "SAMPLE_FIELDS"]

TICK_FIELDS: dict[str, np.dtype] = {
    "dac_code": np.dtype(np.uint16),
    "tick_freq_hz": np.dtype(np.float64),
    "element": np.dtype(np.uint8),
    "sample_mask": np.dtype(np.bool_),
}
"""Per-tick fields of :class:`Schedule` and their dtypes."""

SAMPLE_FIELDS: dict[str, np.dtype] = {
    "t_s": np.dtype(np.float64),
    "freq_hz": np.dtype(np.float64),
    "sample_element": np.dtype(np.uint8),
    "phase": np.dtype(np.uint8),
    "chirp": np.dtype(np.int32),
    "ramp": np.dtype(np.int8),
    "index_in_chirp": np.dtype(np.int32),
}
"""Per-sample fields of :class:`Schedule` and their dtypes, in acquisition order."""

# Names in labels()/ticks(): per-sample element is just "element" there (the recording's
# required label), per-tick frequency is "freq_hz" inside the ticks table.
_LABEL_NAMES = {"sample_element": "element"}
_TICK_NAMES = {"tick_freq_hz": "freq_hz"}


def _frozen_array(value: Any, dtype: np.dtype, name: str, owner: str) -> np.ndarray:
    """Copy ``value`` to a read-only 1-D array of ``dtype``, refusing values that would wrap."""
    src = np.asarray(value)
    if dtype.kind in "iu" and src.size and src.dtype.kind in "iuf":
        info = np.iinfo(dtype)
        lo, hi = src.min(), src.max()
        if lo < info.min or hi > info.max or (src.dtype.kind == "f" and not np.array_equal(src, np.round(src))):
            raise ConfigError(
                f"{owner}.{name} holds values {lo!r}..{hi!r} that are not {dtype} integers "
                f"({info.min}..{info.max})")
    arr = np.array(src, dtype=dtype, copy=True)
    if arr.ndim != 1:
        raise ConfigError(f"{owner}.{name} must be 1-D, got shape {arr.shape}")
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, eq=False)
class TickPlan:
    """Per-tick plan a waveform yields, before the V-f mapping.

    Every array has one entry per tick. Labels of gated-off ticks are not used (they
    are kept so a plan reads naturally, e.g. a flyback tick belongs to its chirp).

    Attributes
    ----------
    freq_hz : numpy.ndarray of float64
        Wanted VCO frequency per tick, Hz.
    element : numpy.ndarray of uint8
        Receive element selected during the tick.
    gate : numpy.ndarray of bool
        Reception gate open (the tick is sampled).
    phase, chirp, ramp, index_in_chirp : numpy.ndarray
        Labels copied to the samples: measurement phase (uint8), chirp/sweep index
        (int32), ramp direction +1/-1/0 (int8), position of the sample within its
        chirp/sweep in time (int32).
    """

    freq_hz: np.ndarray
    element: np.ndarray
    gate: np.ndarray
    phase: np.ndarray
    chirp: np.ndarray
    ramp: np.ndarray
    index_in_chirp: np.ndarray

    def __post_init__(self) -> None:
        dtypes = {"freq_hz": np.float64, "element": np.uint8, "gate": np.bool_, "phase": np.uint8,
                  "chirp": np.int32, "ramp": np.int8, "index_in_chirp": np.int32}
        for name, dtype in dtypes.items():
            object.__setattr__(self, name, _frozen_array(getattr(self, name), np.dtype(dtype), name, "TickPlan"))
        lengths = {name: getattr(self, name).size for name in dtypes}
        if len(set(lengths.values())) != 1:
            raise ConfigError(f"TickPlan arrays disagree on the number of ticks: {lengths}")

    @property
    def n_ticks(self) -> int:
        """Number of ticks in the frame."""
        return int(self.freq_hz.size)


@dataclass(frozen=True, eq=False)
class Schedule:
    """A compiled frame: per-tick board tables plus per-sample labels.

    Build with :func:`hil.schedule.compile_schedule`. All arrays are read-only.

    Attributes
    ----------
    tick_period_s : float
        Sample-clock period ``1 / sample_rate``, s.
    gate_delay_s : float
        Delay from tick start to the sampling instant, s (``0 <= gate_delay_s < T``).
    dac_code, tick_freq_hz, element, sample_mask : numpy.ndarray
        Per tick (length ``n_ticks``): DAC code (uint16), the frequency that code
        commands according to the V-f table (float64, Hz; includes DAC quantisation),
        receive element (uint8), gate open (bool).
    t_s, freq_hz, sample_element, phase, chirp, ramp, index_in_chirp : numpy.ndarray
        Per sample (length ``n_samples``, acquisition order): instant relative to the
        frame's first tick ``tick * T + gate_delay_s`` (s), commanded frequency (Hz),
        element, measurement phase, chirp/sweep index, ramp direction (+1 up, -1 down,
        0 stepped/CW), position within the chirp/sweep.
    waveform : Mapping
        The waveform description the schedule was compiled from (plain dict, for the
        recording).
    """

    tick_period_s: float
    gate_delay_s: float
    dac_code: np.ndarray
    tick_freq_hz: np.ndarray
    element: np.ndarray
    sample_mask: np.ndarray
    t_s: np.ndarray
    freq_hz: np.ndarray
    sample_element: np.ndarray
    phase: np.ndarray
    chirp: np.ndarray
    ramp: np.ndarray
    index_in_chirp: np.ndarray
    waveform: Mapping[str, Any]

    def __post_init__(self) -> None:
        period = float(self.tick_period_s)
        delay = float(self.gate_delay_s)
        if not (np.isfinite(period) and period > 0.0):
            raise ConfigError(f"Schedule.tick_period_s = {self.tick_period_s!r} s must be finite and > 0")
        if not (np.isfinite(delay) and 0.0 <= delay < period):
            raise ConfigError(
                f"Schedule.gate_delay_s = {self.gate_delay_s!r} s must be in [0, tick_period_s = {period!r} s)")
        object.__setattr__(self, "tick_period_s", period)
        object.__setattr__(self, "gate_delay_s", delay)
        for fields in (TICK_FIELDS, SAMPLE_FIELDS):
            for name, dtype in fields.items():
                object.__setattr__(self, name, _frozen_array(getattr(self, name), dtype, name, "Schedule"))
        n_ticks = self.dac_code.size
        for name in TICK_FIELDS:
            if getattr(self, name).size != n_ticks:
                raise ConfigError(f"Schedule.{name} has {getattr(self, name).size} ticks, dac_code has {n_ticks}")
        n_samples = int(np.count_nonzero(self.sample_mask))
        for name in SAMPLE_FIELDS:
            if getattr(self, name).size != n_samples:
                raise ConfigError(
                    f"Schedule.{name} has {getattr(self, name).size} samples, sample_mask opens {n_samples}")
        object.__setattr__(self, "waveform", dict(self.waveform))

    @property
    def n_ticks(self) -> int:
        """Number of ticks per frame."""
        return int(self.dac_code.size)

    @property
    def n_samples(self) -> int:
        """Number of samples per frame (gated ticks)."""
        return int(self.t_s.size)

    @property
    def frame_duration_s(self) -> float:
        """Duration of one frame, ``n_ticks * tick_period_s``, s."""
        return self.n_ticks * self.tick_period_s

    @property
    def sample_tick(self) -> np.ndarray:
        """Tick index of each sample (int64, length ``n_samples``)."""
        return np.flatnonzero(self.sample_mask)

    def labels(self) -> dict[str, np.ndarray]:
        """Per-sample arrays by name, for the recording.

        Keys: ``t_s``, ``freq_hz``, ``element`` (the per-sample element,
        ``sample_element``), ``phase``, ``chirp``, ``ramp``, ``index_in_chirp``.
        """
        return {_LABEL_NAMES.get(name, name): getattr(self, name) for name in SAMPLE_FIELDS}

    def ticks(self) -> dict[str, np.ndarray]:
        """Per-tick tables by name, for the recording and the board uploads.

        Keys: ``dac_code``, ``freq_hz`` (``tick_freq_hz``), ``element``, ``sample_mask``.
        """
        return {_TICK_NAMES.get(name, name): getattr(self, name) for name in TICK_FIELDS}

    @classmethod
    def from_tables(
        cls,
        ticks: Mapping[str, Any],
        labels: Mapping[str, Any],
        *,
        tick_period_s: float,
        gate_delay_s: float,
        waveform: Mapping[str, Any],
    ) -> Schedule:
        """Rebuild a schedule from :meth:`ticks` and :meth:`labels` (e.g. a recording).

        Raises
        ------
        ConfigError
            If a table is missing or the lengths disagree.
        """
        kwargs: dict[str, Any] = {}
        for table, fields, names, what in ((ticks, TICK_FIELDS, _TICK_NAMES, "ticks"),
                                           (labels, SAMPLE_FIELDS, _LABEL_NAMES, "labels")):
            for name in fields:
                key = names.get(name, name)
                if key not in table:
                    raise ConfigError(f"schedule {what}: {key!r} is missing (have {sorted(table)})")
                kwargs[name] = table[key]
        return cls(tick_period_s=tick_period_s, gate_delay_s=gate_delay_s, waveform=waveform, **kwargs)
