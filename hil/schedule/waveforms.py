"""Waveform descriptions: frozen, validated dataclasses that yield a :class:`TickPlan`.

A waveform knows nothing about DAC codes or clocks: it says, tick by tick, which
frequency it wants, which receive element, whether the gate opens, and how each sample
is labelled. :func:`hil.schedule.compile_schedule` does the rest.

This module holds only the base class, the registry and helpers shared by the kinds.
Each kind lives with its processing in one module of :mod:`hil.methods` (a waveform
subclass registered with :func:`register_waveform`, and its processing registered with
:func:`hil.methods.register_method`); importing :mod:`hil.methods` registers them all,
and the look-ups here do that first.

Element cycling: the elements listed are selected in turn, one per chirp/sweep
(chirp ``k`` uses ``elements[k % len(elements)]``, also during its gated-off ticks, so
the antenna switch settles while the VCO does).
"""

from __future__ import annotations

import abc
import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, ClassVar, TypeVar

import numpy as np

from hil.errors import ConfigError
from hil.schedule.types import TickPlan

__all__ = ["Waveform", "WAVEFORMS", "register_waveform", "waveform_from_dict", "known_kinds", "waveform_class", "cycle_elements", "repeat_period"]

_MAX_ELEMENT = 255  # element index is uint8 on the switch board


class Waveform(abc.ABC):
    """Base of every waveform kind (subclasses are frozen dataclasses).

    Subclasses set :attr:`kind`, validate their fields in ``__post_init__`` (raising
    :class:`~hil.errors.ConfigError` naming ``waveform.<field>``) and implement
    :meth:`tick_plan`.
    """

    kind: ClassVar[str]
    #: How the compiler rounds wanted frequencies to DAC codes: ``"nearest"`` or
    #: ``"dither"`` (white, zero-mean error instead of a periodic one; see
    #: :func:`hil.schedule.compile_schedule`).
    code_rounding: ClassVar[str] = "nearest"

    @abc.abstractmethod
    def tick_plan(self) -> TickPlan:
        """Per-tick wanted frequency, element, gate and sample labels of one frame."""

    def to_dict(self) -> dict[str, Any]:
        """The description as plain data; ``waveform_from_dict(w.to_dict()) == w``."""
        out: dict[str, Any] = {"kind": self.kind}
        for field in dataclasses.fields(self):  # type: ignore[arg-type]
            value = getattr(self, field.name)
            out[field.name] = list(value) if isinstance(value, tuple) else value
        return out

    def table_variants(self) -> tuple[tuple["Waveform", ...], int]:
        """Waveforms held on the boards as separate tables and selected per frame during a
        run (table id = index; ``hil.table_select``), and the index the run starts with.
        Default: this waveform alone."""
        return (self,), 0

    def check_bench(self, *, positions_m: np.ndarray, sample_rate_hz: float, source: str) -> None:
        """Checks of this kind that need the rest of the bench config (array, clock).

        Called by the config loader before anything is sent to a board; raise
        :class:`~hil.errors.ConfigError` naming the key and the rule. Default: none.
        """

    # -- validation helpers for subclasses ------------------------------------------
    def _fail(self, name: str, value: Any, rule: str) -> ConfigError:
        return ConfigError(f"waveform.{name} = {value!r} ({self.kind}): {rule}")

    def _int(self, name: str, minimum: int, maximum: int | None = None) -> None:
        value = getattr(self, name)
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum or (
            maximum is not None and value > maximum
        ):
            upper = f" and <= {maximum}" if maximum is not None else ""
            raise self._fail(name, value, f"must be an integer >= {minimum}{upper}")
        object.__setattr__(self, name, int(value))

    def _float(self, name: str, *, positive: bool = False, nonzero: bool = False) -> None:
        value = getattr(self, name)
        ok = not isinstance(value, bool) and isinstance(value, (int, float, np.integer, np.floating))
        ok = ok and math.isfinite(value) and (value > 0 or not positive) and (value != 0 or not nonzero)
        if not ok:
            rule = "> 0" if positive else "non-zero" if nonzero else "a number"
            raise self._fail(name, value, f"must be a finite number, {rule}")
        object.__setattr__(self, name, float(value))

    def _elements(self, name: str = "elements") -> None:
        value = getattr(self, name)
        items = tuple(value) if isinstance(value, (Sequence, np.ndarray)) and not isinstance(value, str) else None
        if not items or any(
            isinstance(e, bool) or not isinstance(e, (int, np.integer)) or not 0 <= e <= _MAX_ELEMENT for e in items
        ):
            raise self._fail(name, value, f"must be a non-empty list of element indices 0..{_MAX_ELEMENT}")
        object.__setattr__(self, name, tuple(int(e) for e in items))

    def _choice(self, name: str, choices: Sequence[str]) -> None:
        value = getattr(self, name)
        if value not in choices:
            raise self._fail(name, value, f"must be one of {list(choices)}")


WAVEFORMS: dict[str, type[Waveform]] = {}
"""Registry of waveform kinds: ``kind`` string -> waveform class."""

_W = TypeVar("_W", bound=type[Waveform])


def register_waveform(cls: _W) -> _W:
    """Class decorator adding a waveform class to :data:`WAVEFORMS` under its ``kind``."""
    if cls.kind in WAVEFORMS and WAVEFORMS[cls.kind] is not cls:
        raise ConfigError(f"waveform kind {cls.kind!r} is already registered to {WAVEFORMS[cls.kind].__name__}")
    WAVEFORMS[cls.kind] = cls
    return cls


def known_kinds() -> list[str]:
    """Every registered waveform kind, sorted (imports :mod:`hil.methods` to register them)."""
    _register_all()
    return sorted(WAVEFORMS)


def waveform_class(kind: str) -> type[Waveform] | None:
    """The waveform class registered under ``kind``, or None."""
    _register_all()
    return WAVEFORMS.get(kind)


def _register_all() -> None:
    import hil.methods  # noqa: F401  (each method module registers its waveform on import)


def cycle_elements(elements: tuple[int, ...], n: int) -> np.ndarray:
    """Element of each of ``n`` chirps/sweeps, cycling through ``elements``."""
    return np.asarray(elements, dtype=np.uint8)[np.arange(n) % len(elements)]


def repeat_period(per_period: Callable[[], dict[str, np.ndarray]], periods: int, elements: tuple[int, ...]) -> TickPlan:
    """Repeat one chirp/sweep period ``periods`` times with chirp index and element cycling."""
    one = per_period()
    ticks = one["freq_hz"].size
    chirp = np.repeat(np.arange(periods, dtype=np.int32), ticks)
    return TickPlan(
        freq_hz=np.tile(one["freq_hz"], periods),
        element=np.repeat(cycle_elements(elements, periods), ticks),
        gate=np.tile(one["gate"], periods),
        phase=np.zeros(chirp.size, dtype=np.uint8),
        chirp=chirp,
        ramp=np.tile(one["ramp"], periods),
        index_in_chirp=np.tile(one["index_in_chirp"], periods),
    )


def waveform_from_dict(d: Mapping[str, Any]) -> Waveform:
    """Build a waveform from its description (a config table).

    Parameters
    ----------
    d : Mapping
        ``{"kind": <registered kind>, <field>: <value>, ...}``.

    Returns
    -------
    Waveform
        The validated waveform.

    Raises
    ------
    ConfigError
        If ``kind`` is missing or unknown, a key is not a field of that kind (named
        ``waveform.<key>``), a required field is missing, or a value is invalid.
    """
    if not isinstance(d, Mapping):
        raise ConfigError(f"waveform must be a table (mapping), got {type(d).__name__}")
    _register_all()
    if "kind" not in d:
        raise ConfigError(f"waveform.kind is missing; known kinds: {sorted(WAVEFORMS)}")
    kind = d["kind"]
    cls = WAVEFORMS.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise ConfigError(f"waveform.kind = {kind!r} is not a known waveform kind; known kinds: {sorted(WAVEFORMS)}")
    fields = dataclasses.fields(cls)  # type: ignore[arg-type]
    names = [f.name for f in fields]
    for key in d:
        if key != "kind" and key not in names:
            raise ConfigError(f"waveform.{key}: unknown key for kind {kind!r}; accepted keys: {['kind', *names]}")
    for f in fields:
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        if required and f.name not in d:
            raise ConfigError(f"waveform.{f.name} is missing (required for kind {kind!r})")
    return cls(**{k: v for k, v in d.items() if k != "kind"})
