"""Waveform descriptions: frozen, validated dataclasses that yield a :class:`TickPlan`.

A waveform knows nothing about DAC codes or clocks: it says, tick by tick, which
frequency it wants, which receive element, whether the gate opens, and how each sample
is labelled. :func:`hil.schedule.compile_schedule` does the rest. A new kind (pseudo-
random or bit-reversed stepped patterns, dual-frequency CW, two-phase antenna
switching, ...) is one more subclass of :class:`Waveform` registered in
:data:`WAVEFORMS` with :func:`register_waveform`.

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

__all__ = ["Waveform", "FmcwSawtooth", "SteppedSweep", "WAVEFORMS", "register_waveform", "waveform_from_dict"]

_MAX_ELEMENT = 255  # element index is uint8 on the switch board


class Waveform(abc.ABC):
    """Base of every waveform kind (subclasses are frozen dataclasses).

    Subclasses set :attr:`kind`, validate their fields in ``__post_init__`` (raising
    :class:`~hil.errors.ConfigError` naming ``waveform.<field>``) and implement
    :meth:`tick_plan`.
    """

    kind: ClassVar[str]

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


def _cycle(elements: tuple[int, ...], n: int) -> np.ndarray:
    """Element of each of ``n`` chirps/sweeps, cycling through ``elements``."""
    return np.asarray(elements, dtype=np.uint8)[np.arange(n) % len(elements)]


def _frame(per_period: Callable[[], dict[str, np.ndarray]], periods: int, elements: tuple[int, ...]) -> TickPlan:
    """Repeat one chirp/sweep period ``periods`` times with chirp index and element cycling."""
    one = per_period()
    ticks = one["freq_hz"].size
    chirp = np.repeat(np.arange(periods, dtype=np.int32), ticks)
    return TickPlan(
        freq_hz=np.tile(one["freq_hz"], periods),
        element=np.repeat(_cycle(elements, periods), ticks),
        gate=np.tile(one["gate"], periods),
        phase=np.zeros(chirp.size, dtype=np.uint8),
        chirp=chirp,
        ramp=np.tile(one["ramp"], periods),
        index_in_chirp=np.tile(one["index_in_chirp"], periods),
    )


@register_waveform
@dataclasses.dataclass(frozen=True)
class FmcwSawtooth(Waveform):
    """Sawtooth FMCW: up-chirps as a staircase of one frequency step per tick.

    Each chirp is ``flyback_ticks`` gated-off ticks at ``f_start_hz`` (the VCO returns
    from the previous chirp's top and settles; the element switch settles too), then
    ``samples_per_chirp`` gated ticks at ``f_start_hz + n * bandwidth_hz /
    samples_per_chirp``. The ``N`` steps of ``B / N`` span the bandwidth ``B``, so the
    range bin is ``c / (2 B)``.

    Parameters
    ----------
    f_start_hz : float
        Frequency of the first sample of a chirp, Hz.
    bandwidth_hz : float
        Swept bandwidth, Hz (> 0; up-chirp).
    samples_per_chirp : int
        Samples (gated ticks) per chirp, >= 2.
    chirps : int
        Chirps per frame, >= 1.
    flyback_ticks : int, optional
        Gated-off ticks at each chirp start. Default 4.
    elements : sequence of int, optional
        Receive elements selected in turn, one per chirp. Default ``(0,)``.
    element_per : {"chirp"}, optional
        What an element is held for. Only ``"chirp"`` so far.
    """

    kind: ClassVar[str] = "fmcw_sawtooth"

    f_start_hz: float
    bandwidth_hz: float
    samples_per_chirp: int
    chirps: int
    flyback_ticks: int = 4
    elements: tuple[int, ...] = (0,)
    element_per: str = "chirp"

    def __post_init__(self) -> None:
        self._float("f_start_hz", positive=True)
        self._float("bandwidth_hz", positive=True)
        self._int("samples_per_chirp", 2)
        self._int("chirps", 1)
        self._int("flyback_ticks", 0)
        self._elements()
        self._choice("element_per", ("chirp",))

    def tick_plan(self) -> TickPlan:
        """Per-tick plan of one frame (see the class docstring for the layout)."""

        def chirp() -> dict[str, np.ndarray]:
            n_fly, n = self.flyback_ticks, self.samples_per_chirp
            index = np.concatenate([np.full(n_fly, -1), np.arange(n)]).astype(np.int32)
            step_hz = self.bandwidth_hz / n
            return {
                "freq_hz": self.f_start_hz + np.maximum(index, 0) * step_hz,
                "gate": index >= 0,
                "ramp": np.ones(index.size, dtype=np.int8),
                "index_in_chirp": index,
            }

        return _frame(chirp, self.chirps, self.elements)


@register_waveform
@dataclasses.dataclass(frozen=True)
class SteppedSweep(Waveform):
    """Stepped-frequency sweep with a reception gate after every step.

    Each sweep is ``flyback_ticks`` gated-off ticks at the first step's frequency, then
    per step ``n = 0 .. steps-1``: ``settle_ticks`` gated-off ticks and one gated tick,
    all at ``f_start_hz + n * step_hz`` (US 8,232,914, ninth embodiment: the gate blanks
    the VCO's overshoot after each step; the gate delay within the sampled tick blanks
    the rest). Range bin spacing ``c / (2 steps |step_hz|)``. Samples are labelled
    ``ramp = 0`` (stepped), ``index_in_chirp = n``.

    Parameters
    ----------
    f_start_hz : float
        First step's frequency, Hz.
    step_hz : float
        Frequency increment per step, Hz (non-zero; negative sweeps down).
    steps : int
        Steps (samples) per sweep, >= 2.
    sweeps : int, optional
        Sweeps per frame. Default 1.
    settle_ticks : int, optional
        Gated-off ticks before each step's sample. Default 1.
    elements : sequence of int, optional
        Receive elements selected in turn, one per sweep. Default ``(0,)``.
    flyback_ticks : int, optional
        Extra gated-off ticks at each sweep start (the jump back to ``f_start_hz``).
        Default 0.
    """

    kind: ClassVar[str] = "stepped"

    f_start_hz: float
    step_hz: float
    steps: int
    sweeps: int = 1
    settle_ticks: int = 1
    elements: tuple[int, ...] = (0,)
    flyback_ticks: int = 0

    def __post_init__(self) -> None:
        self._float("f_start_hz", positive=True)
        self._float("step_hz", nonzero=True)
        self._int("steps", 2)
        self._int("sweeps", 1)
        self._int("settle_ticks", 0)
        self._elements()
        self._int("flyback_ticks", 0)

    def tick_plan(self) -> TickPlan:
        """Per-tick plan of one frame (see the class docstring for the layout)."""

        def sweep() -> dict[str, np.ndarray]:
            per_step = self.settle_ticks + 1
            step = np.concatenate([np.zeros(self.flyback_ticks, dtype=np.int64),
                                   np.repeat(np.arange(self.steps), per_step)])
            gate = np.concatenate([np.zeros(self.flyback_ticks, dtype=bool),
                                   np.tile(np.arange(per_step) == per_step - 1, self.steps)])
            return {
                "freq_hz": self.f_start_hz + step * self.step_hz,
                "gate": gate,
                "ramp": np.zeros(step.size, dtype=np.int8),
                "index_in_chirp": np.where(gate, step, -1).astype(np.int32),
            }

        return _frame(sweep, self.sweeps, self.elements)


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
