"""``[mock]``: the simulated RF world behind the mock boards (ignored in hardware mode).

No import of ``mocks`` here (imports point ``hil -> drivers``); the bench factory turns
this section into the RF world. The VCO defaults mirror ``mocks.rf.vco.VcoModel``'s
(a test checks they agree).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, ClassVar

from hil.config._reader import TableReader, plain
from hil.errors import ConfigError
from hil.config.faults import BoardFaults, read_faults

__all__ = ["VCO_DEFAULTS", "MOCK_PROCESSES", "MockTarget", "MockSection"]

#: ``[mock] process``: the mock boards in the host's process, or in a server process of their own.
MOCK_PROCESSES = ("separate", "inline")

VCO_DEFAULTS: Mapping[str, float] = MappingProxyType({
    "f_min_hz": 76.0e9,
    "f_max_hz": 77.0e9,
    "nonlinearity": 0.12,
    "natural_freq_hz": 3.0e6,
    "damping": 0.45,
})
"""``[mock.vco]`` keys and their defaults (those of ``mocks.rf.vco.VcoModel``)."""


@dataclass(frozen=True)
class MockTarget:
    """One ``[[mock.targets]]`` point reflector.

    Attributes
    ----------
    range_m : float
        Range at ``t = 0`` (first tick of frame 0), m (> 0).
    velocity_mps : float
        Radial velocity, m/s, positive = receding: ``R(t) = range_m + velocity_mps * t``.
    azimuth_deg : float
        Azimuth, degrees, positive = left of boresight, in (-90, 90).
    amplitude : float
        Beat tone amplitude at the ADC input, fraction of full scale (>= 0).
    """

    KEYS: ClassVar[tuple[str, ...]] = ("range_m", "velocity_mps", "azimuth_deg", "amplitude")

    range_m: float
    velocity_mps: float = 0.0
    azimuth_deg: float = 0.0
    amplitude: float = 0.1

    @classmethod
    def from_reader(cls, t: TableReader) -> MockTarget:
        """Validate one target table."""
        return cls(range_m=t.number("range_m", gt=0.0),
                   velocity_mps=t.number("velocity_mps", cls.velocity_mps),
                   azimuth_deg=t.number("azimuth_deg", cls.azimuth_deg, gt=-90.0, lt=90.0),
                   amplitude=t.number("amplitude", cls.amplitude, ge=0.0))


@dataclass(frozen=True)
class MockSection:
    """``[mock]``: seed, noise, ADC, VCO model and targets of the simulated world.

    Attributes
    ----------
    seed : int
        Seed of every random draw (>= 0); the same seed gives bit-identical frames.
    noise_rms : float
        Thermal noise, RMS of each of I and Q, fraction of ADC full scale (>= 0).
    ideal_vco : bool
        Linear V-f curve and instantaneous frequency steps.
    adc_bits : int
        ADC resolution, 4..16 bits.
    if_filter_order : int
        Poles of the ADC board's analog anti-alias low-pass (Butterworth), 0..12; 0 = no
        filter (every beat tone at full amplitude, aliasing at full level).
    if_cutoff_hz : float
        Its -3 dB frequency, Hz; required (> 0) when ``if_filter_order > 0``, else 0.
    realtime : bool
        The mock ADC board streams each frame when its last tick has passed on the wall
        clock, as hardware does; false: as fast as the simulation runs.
    vco : Mapping[str, float]
        VCO model parameters (keys of :data:`VCO_DEFAULTS`, all filled in).
    targets : tuple of MockTarget
        Point reflectors of the scene (may be empty).
    faults : Mapping[str, BoardFaults]
        ``[mock.faults.<board>]``: seeded link faults per board (absent = none).
    process : {"separate", "inline"}
        Where the mock boards and the RF world run: a ``hil mock serve`` child process
        whose boards are all reached over TCP (``socket://`` URLs, whatever ``[links]``
        says; the default), or threads of the host's process on the ``[links]`` kinds
        (what tests of content and of the USB and CAN links ask for).
    """

    KEYS: ClassVar[tuple[str, ...]] = ("seed", "noise_rms", "ideal_vco", "adc_bits", "if_filter_order",
                                       "if_cutoff_hz", "realtime", "vco", "targets", "faults", "process")

    seed: int = 1
    noise_rms: float = 1e-3
    ideal_vco: bool = False
    adc_bits: int = 12
    if_filter_order: int = 0
    if_cutoff_hz: float = 0.0
    realtime: bool = True
    vco: Mapping[str, float] = field(default_factory=lambda: MappingProxyType(dict(VCO_DEFAULTS)))
    targets: tuple[MockTarget, ...] = ()
    faults: Mapping[str, BoardFaults] = field(default_factory=lambda: MappingProxyType({}))
    process: str = "separate"

    @classmethod
    def from_table(cls, data: Any) -> MockSection:
        """Validate ``[mock]``, ``[mock.vco]`` and ``[[mock.targets]]``."""
        t = TableReader(data, "mock", cls.KEYS)
        targets = tuple(MockTarget.from_reader(r) for r in t.tables("targets", MockTarget.KEYS))
        order = t.integer("if_filter_order", cls.if_filter_order, ge=0, le=12)
        if order:
            cutoff = t.number("if_cutoff_hz", gt=0.0) if t.has("if_cutoff_hz") else None
            if cutoff is None:
                raise ConfigError(f"{t.key('if_cutoff_hz')} is missing: required when "
                                  f"{t.key('if_filter_order')} = {order} (> 0)")
        else:
            cutoff = t.number("if_cutoff_hz", cls.if_cutoff_hz, ge=0.0)  # unused without a filter
        return cls(seed=t.integer("seed", cls.seed, ge=0),
                   noise_rms=t.number("noise_rms", cls.noise_rms, ge=0.0),
                   ideal_vco=t.boolean("ideal_vco", cls.ideal_vco),
                   adc_bits=t.integer("adc_bits", cls.adc_bits, ge=4, le=16),
                   if_filter_order=order, if_cutoff_hz=cutoff,
                   realtime=t.boolean("realtime", cls.realtime),
                   vco=_vco(t.table("vco", VCO_DEFAULTS)),
                   targets=targets,
                   faults=read_faults(t),
                   process=t.string("process", cls.process, choices=MOCK_PROCESSES))

    def to_dict(self) -> dict[str, Any]:
        """The resolved table (VCO defaults filled in, targets as an array of tables)."""
        return plain(self)


def _vco(t: TableReader) -> Mapping[str, float]:
    """Validate ``[mock.vco]`` with the VCO model's own limits."""
    f_min = t.number("f_min_hz", VCO_DEFAULTS["f_min_hz"], gt=0.0)
    values = {
        "f_min_hz": f_min,
        "f_max_hz": t.number("f_max_hz", VCO_DEFAULTS["f_max_hz"], gt=f_min),
        # below 1/4 the static curve stays monotonic
        "nonlinearity": t.number("nonlinearity", VCO_DEFAULTS["nonlinearity"], ge=0.0, lt=0.25),
        "natural_freq_hz": t.number("natural_freq_hz", VCO_DEFAULTS["natural_freq_hz"], gt=0.0),
        # the step response model is underdamped
        "damping": t.number("damping", VCO_DEFAULTS["damping"], gt=0.0, lt=1.0),
    }
    return MappingProxyType(values)
