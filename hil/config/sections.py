"""The plain sections of the bench config: bench, links, timing, array, processing, recording.

Each section is a frozen dataclass with ``KEYS`` (the keys its table accepts),
``from_table(data, ...)`` (validate a parsed TOML table, filling defaults) and
``to_dict()`` (the resolved table). Keys and defaults are documented in
``docs/configuration.md``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from scipy.signal import get_window

from drivers.errors import LinkError
from drivers.links import parse_link_url
from hil.config._reader import TableReader, plain, show
from hil.errors import ConfigError

__all__ = [
    "MODES",
    "BOARDS",
    "LINK_KINDS",
    "LINK_SCHEMES",
    "DEFAULT_LINK_KINDS",
    "COMPRESSIONS",
    "BenchSection",
    "LinksSection",
    "TimingSection",
    "ArraySection",
    "ProcessingSection",
    "RecordingSection",
]

MODES = ("mock", "hardware")
BOARDS = ("modulator", "switch", "adc")
LINK_KINDS = ("serial", "usb", "can", "tcp")  #: mock mode: what a mock board is served on
LINK_SCHEMES = ("serial", "usb", "can", "socket")  #: hardware mode: URL schemes of drivers.links
DEFAULT_LINK_KINDS: Mapping[str, str] = {"modulator": "serial", "switch": "can", "adc": "usb"}
COMPRESSIONS = ("none", "gzip", "lzf")

_MAX_ELEMENTS = 256  # element index is uint8 on the switch board
_DEFAULT_GATE_FRACTION = 0.6  # default gate delay, fraction of the tick period


class _Section:
    """Shared ``to_dict`` of the sections (fields as plain TOML data, ``None`` omitted)."""

    def to_dict(self) -> dict[str, Any]:
        """The resolved table of this section."""
        return plain(self)


@dataclass(frozen=True)
class BenchSection(_Section):
    """``[bench]``: what the bench is and how many frames a run takes.

    Attributes
    ----------
    mode : {"mock", "hardware"}
        Mock boards on a simulated RF world, or real boards at link URLs.
    frames : int
        Default number of frames of ``hil acquire`` (>= 1).
    frame_interval_s : float
        Start-to-start frame interval, s; 0 runs frames back to back.
    stall_timeout_s : float
        How long the ADC stream may stay silent while the board should be streaming
        before the session calls its link lost, s (> 0).
    reconnect_s : float
        How long the session keeps trying to reconnect a lost board (with backoff) before
        it stops with an error, s; 0 = stop at once.
    allow_overflow : bool
        Accept a config whose ADC sample data rate exceeds what its link carries (the
        board then drops samples and marks those frames OVERFLOW); false refuses it at
        load (:mod:`hil.config.rates`).
    """

    KEYS: ClassVar[tuple[str, ...]] = ("mode", "frames", "frame_interval_s", "stall_timeout_s", "reconnect_s",
                                       "allow_overflow")

    mode: str = "mock"
    frames: int = 20
    frame_interval_s: float = 0.0
    stall_timeout_s: float = 2.0
    reconnect_s: float = 10.0
    allow_overflow: bool = False

    @classmethod
    def from_table(cls, data: Any) -> BenchSection:
        """Validate ``[bench]`` (``None``: all defaults)."""
        t = TableReader(data, "bench", cls.KEYS)
        return cls(mode=t.string("mode", cls.mode, choices=MODES),
                   frames=t.integer("frames", cls.frames, ge=1),
                   frame_interval_s=t.number("frame_interval_s", cls.frame_interval_s, ge=0.0),
                   stall_timeout_s=t.number("stall_timeout_s", cls.stall_timeout_s, gt=0.0, le=600.0),
                   reconnect_s=t.number("reconnect_s", cls.reconnect_s, ge=0.0, le=3600.0),
                   allow_overflow=t.boolean("allow_overflow", cls.allow_overflow))

    @property
    def is_mock(self) -> bool:
        """Whether the bench runs on mock boards."""
        return self.mode == "mock"


@dataclass(frozen=True)
class LinksSection(_Section):
    """``[links]``: how each board is reached.

    In mock mode each value is a link kind (``"serial"``, ``"usb"``, ``"can"`` or
    ``"tcp"``) the mock board is served on; in hardware mode it is the board's link URL
    (``serial:///dev/ttyACM0?baud=921600``, ``usb://1209:4d03?serial=SN1``,
    ``can://socketcan/can0?tx=0x610&rx=0x611``, ``socket://127.0.0.1:40123``).
    """

    KEYS: ClassVar[tuple[str, ...]] = BOARDS

    modulator: str
    switch: str
    adc: str

    @classmethod
    def from_table(cls, data: Any, *, mode: str) -> LinksSection:
        """Validate ``[links]`` for bench ``mode`` (mock: kinds with defaults; hardware: URLs, required)."""
        t = TableReader(data, "links", cls.KEYS)
        values: dict[str, str] = {}
        for board in BOARDS:
            if mode == "mock":
                given = t.data.get(board)
                if isinstance(given, str) and "://" in given:
                    raise t.fail(board, given, "is a link URL, but bench.mode = 'mock' takes a link kind: "
                                 f"{', '.join(map(repr, LINK_KINDS))} (URLs are for bench.mode = 'hardware')")
                values[board] = t.string(board, DEFAULT_LINK_KINDS[board], choices=LINK_KINDS)
                continue
            if not t.has(board):
                raise ConfigError(f"{t.key(board)} is missing: hardware mode needs the {board} board's link URL, "
                                  f"e.g. {board} = \"serial:///dev/ttyACM0?baud=921600\"")
            values[board] = url = t.string(board)
            try:
                scheme, target, _ = parse_link_url(url)
            except LinkError as exc:
                raise t.fail(board, url, f"is not a link URL: {exc}") from exc
            if scheme not in LINK_SCHEMES:
                raise t.fail(board, url, f"has scheme {scheme!r}; expected one of {', '.join(LINK_SCHEMES)}")
            if not target:
                raise t.fail(board, url, f"names no device after {scheme}://")
        return cls(**values)

    def as_dict(self) -> dict[str, str]:
        """Board name -> link kind (mock) or URL (hardware)."""
        return {board: getattr(self, board) for board in BOARDS}


@dataclass(frozen=True)
class TimingSection(_Section):
    """``[timing]``: the shared sample clock.

    Attributes
    ----------
    sample_rate_hz : float
        ADC sample clock = tick rate, Hz (> 0).
    gate_delay_s : float
        Sampling instant after each tick start, s, in ``[0, 1 / sample_rate_hz)``.
        Default 0.6 of the tick period.
    block_samples : int
        Samples per stream block (>= 1).
    """

    KEYS: ClassVar[tuple[str, ...]] = ("sample_rate_hz", "gate_delay_s", "block_samples")

    sample_rate_hz: float = 1.0e6
    gate_delay_s: float = 0.6e-6
    block_samples: int = 1024

    @classmethod
    def from_table(cls, data: Any) -> TimingSection:
        """Validate ``[timing]`` (the gate delay must fall within one tick)."""
        t = TableReader(data, "timing", cls.KEYS)
        rate = t.number("sample_rate_hz", cls.sample_rate_hz, gt=0.0)
        period = 1.0 / rate
        delay = t.number("gate_delay_s", _DEFAULT_GATE_FRACTION * period, ge=0.0)
        if not delay < period:
            raise t.fail("gate_delay_s", delay, f"must be < 1/sample_rate_hz = {show(period)} s "
                         "(the sample is taken within its tick)")
        blocks = t.integer("block_samples", cls.block_samples, ge=1)
        return cls(sample_rate_hz=rate, gate_delay_s=delay, block_samples=blocks)

    @property
    def tick_period_s(self) -> float:
        """Tick period ``1 / sample_rate_hz``, s."""
        return 1.0 / self.sample_rate_hz


@dataclass(frozen=True)
class ArraySection:
    """``[array]``: receive element positions along the array axis (+ = left), m.

    Written either as ``positions_m = [...]`` or as ``spacing_m`` and ``n_elements``
    (equal spacing from 0); the resolved form is always ``positions_m``. With
    ``tx_positions_m`` the RF switch selects the transmit element too (transmit-side or
    both-side switching, US 7,928,897): switch element ``m`` transmits from
    ``tx_positions_m[m]`` and receives on ``positions_m[m]``.

    Attributes
    ----------
    positions : tuple of float
        Receive position of element ``m`` of the RF switch, m (finite).
    tx_positions : tuple of float or None
        Transmit position of element ``m``, m; ``None``: one fixed TX element at 0.
    """

    KEYS: ClassVar[tuple[str, ...]] = ("positions_m", "spacing_m", "n_elements", "tx_positions_m")

    positions: tuple[float, ...] = (0.0,)
    tx_positions: tuple[float, ...] | None = None

    @classmethod
    def from_table(cls, data: Any) -> ArraySection:
        """Validate ``[array]`` (one of the two forms, not both)."""
        t = TableReader(data, "array", cls.KEYS)
        equal = t.has("spacing_m") or t.has("n_elements")
        if equal and t.has("positions_m"):
            raise ConfigError("array.positions_m and array.spacing_m/array.n_elements are alternatives; give one")
        tx = t.numbers("tx_positions_m", None)
        if equal:
            spacing = t.number("spacing_m", gt=0.0)
            n = t.integer("n_elements", ge=1, le=_MAX_ELEMENTS)
            positions = tuple(i * spacing for i in range(n))
        else:
            positions = t.numbers("positions_m", cls.positions)
        if len(positions) > _MAX_ELEMENTS:
            raise ConfigError(f"array.positions_m has {len(positions)} elements; the switch selects at most "
                              f"{_MAX_ELEMENTS}")
        if tx is not None and len(tx) != len(positions):
            raise ConfigError(f"array.tx_positions_m has {len(tx)} entries, array.positions_m {len(positions)}: "
                              "one transmit position per switch element")
        # what must differ is the phase centre x_tx + x_rx of each switch element
        centres = positions if tx is None else tuple(a + b for a, b in zip(positions, tx))
        what = "array.positions_m" if tx is None else "array.positions_m + array.tx_positions_m"
        for i, x in enumerate(centres):
            if x in centres[:i]:
                j = centres.index(x)
                raise ConfigError(f"{what}[{i}] = {show(x)} m repeats {what}[{j}]; "
                                  "element positions must be distinct")
        return cls(positions, tx)

    @property
    def positions_m(self) -> np.ndarray:
        """Element positions as a read-only float64 array, m."""
        arr = np.array(self.positions, dtype=np.float64)
        arr.flags.writeable = False
        return arr

    @property
    def n_elements(self) -> int:
        """Number of elements the RF switch selects."""
        return len(self.positions)

    @property
    def tx_positions_m(self) -> np.ndarray | None:
        """Transmit positions as a read-only float64 array, m, or ``None`` (fixed TX at 0)."""
        if self.tx_positions is None:
            return None
        arr = np.array(self.tx_positions, dtype=np.float64)
        arr.flags.writeable = False
        return arr

    @property
    def phase_centres_m(self) -> np.ndarray:
        """``x_tx + x_rx`` of each switch element, m: what the far-field phase depends on."""
        arr = self.positions_m if self.tx_positions is None else self.positions_m + self.tx_positions_m
        arr.flags.writeable = False
        return arr

    def to_dict(self) -> dict[str, Any]:
        """The resolved table (``positions_m`` form)."""
        out: dict[str, Any] = {"positions_m": list(self.positions)}
        if self.tx_positions is not None:
            out["tx_positions_m"] = list(self.tx_positions)
        return out


@dataclass(frozen=True)
class ProcessingSection(_Section):
    """``[processing]``: range FFT and CA-CFAR detection (see :mod:`hil.processing`).

    Attributes
    ----------
    window : str
        scipy.signal window name for the range FFT.
    n_fft : int or None
        FFT length (zero padding); ``None`` = samples per chirp.
    pfa : float
        CFAR false-alarm probability per range cell, in (0, 1).
    guard_cells, train_cells, train_spacing : int
        CFAR geometry in unpadded bins.
    min_range_m, max_range_m : float
        Report peaks only in this range interval (``max_range_m`` ``None``: no limit).
    max_targets : int or None
        Keep only the strongest peaks (``None``: all).
    dac_spur_screen : bool or None
        ``False`` turns off the detector's screen of peaks explained by a stronger peak's
        DAC-quantisation spurs (``None``: on; see :mod:`hil.processing.spurs`).
    """

    KEYS: ClassVar[tuple[str, ...]] = ("window", "n_fft", "pfa", "guard_cells", "train_cells", "train_spacing",
                                       "min_range_m", "max_range_m", "max_targets", "dac_spur_screen")

    window: str = "hann"
    n_fft: int | None = None
    pfa: float = 1e-6
    guard_cells: int = 2
    train_cells: int = 8
    train_spacing: int = 2
    min_range_m: float = 0.0
    max_range_m: float | None = None
    max_targets: int | None = None
    dac_spur_screen: bool | None = None

    @classmethod
    def from_table(cls, data: Any) -> ProcessingSection:
        """Validate ``[processing]``."""
        t = TableReader(data, "processing", cls.KEYS)
        window = t.string("window", cls.window)
        try:
            get_window(window, 16, fftbins=True)
        except (ValueError, TypeError) as exc:
            raise t.fail("window", window, f"is not a scipy.signal window: {exc}") from exc
        min_range = t.number("min_range_m", cls.min_range_m, ge=0.0)
        return cls(window=window,
                   n_fft=t.integer("n_fft", None, ge=2),
                   pfa=t.number("pfa", cls.pfa, gt=0.0, lt=1.0),
                   guard_cells=t.integer("guard_cells", cls.guard_cells, ge=0),
                   train_cells=t.integer("train_cells", cls.train_cells, ge=1),
                   train_spacing=t.integer("train_spacing", cls.train_spacing, ge=1),
                   min_range_m=min_range,
                   max_range_m=t.number("max_range_m", None, gt=min_range),
                   max_targets=t.integer("max_targets", None, ge=1),
                   dac_spur_screen=None if t.boolean("dac_spur_screen", True) else False)

    def plan_options(self) -> dict[str, Any]:
        """Keyword arguments of :class:`hil.processing.ProcessingPlan` (``None`` values omitted)."""
        return self.to_dict()


@dataclass(frozen=True)
class RecordingSection(_Section):
    """``[recording]``: where and how ``hil acquire`` records.

    Attributes
    ----------
    out_dir : str
        Directory of ``recording.h5`` unless ``--out`` is given.
    compression : {"none", "gzip", "lzf"}
        HDF5 compression of the I/Q data.
    flush_interval_s : float
        Longest time a recorded frame waits for its commit, i.e. the most a crash can lose
        (0 commits every batch of frames); at most 10 s.
    """

    KEYS: ClassVar[tuple[str, ...]] = ("out_dir", "compression", "flush_interval_s")

    out_dir: str = "runs"
    compression: str = "none"
    flush_interval_s: float = 0.1

    @classmethod
    def from_table(cls, data: Any) -> RecordingSection:
        """Validate ``[recording]``."""
        t = TableReader(data, "recording", cls.KEYS)
        return cls(out_dir=t.string("out_dir", cls.out_dir),
                   compression=t.string("compression", cls.compression, choices=COMPRESSIONS),
                   flush_interval_s=t.number("flush_interval_s", cls.flush_interval_s, ge=0.0, le=10.0))

    @property
    def h5_compression(self) -> str | None:
        """``compression`` as :class:`hil.recording.RecordingWriter` takes it (``None`` for "none")."""
        return None if self.compression == "none" else self.compression
