"""``[calibration]``: where the V-f table (DAC code <-> VCO frequency) comes from."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from hil.config._reader import TableReader, plain, show
from hil.errors import ConfigError
from hil.vf_table import VfTable

__all__ = ["CALIBRATION_MODES", "CalibrationSection"]

CALIBRATION_MODES = ("counter", "table", "linear", "file")
_DAC_BITS = 16  # DAC codes are uint16 on the wire


@dataclass(frozen=True)
class CalibrationSection:
    """``[calibration]``: how the V-f table is obtained.

    Attributes
    ----------
    mode : {"counter", "table", "linear"}
        ``"counter"``: measure the curve with the modulator's frequency counter at
        session start (``points`` codes, ``gate_time_s`` each); ``"table"``: use
        ``codes`` / ``freqs_hz``; ``"linear"``: straight line ``f_min_hz`` (code 0) to
        ``f_max_hz`` (full-scale code).
    points : int
        Counter mode: DAC codes measured (>= 2).
    gate_time_s : float
        Counter mode: counter gate time, s (> 0).
    f_min_hz, f_max_hz : float
        Linear mode: frequency at code 0 and at the full-scale code, Hz.
    codes, freqs_hz : tuple or None
        Table mode: calibration points (same length >= 2, strictly increasing).
    file : str or None
        File mode: a calibration file written by ``hil calibrate`` (relative paths from
        the config file's folder).

    Notes
    -----
    Every key is validated in every mode (a file can switch modes by one line); each
    mode uses only its own keys.
    """

    KEYS: ClassVar[tuple[str, ...]] = ("mode", "points", "gate_time_s", "f_min_hz", "f_max_hz", "codes",
                                       "freqs_hz", "file")

    mode: str = "counter"
    points: int = 33
    gate_time_s: float = 0.1
    f_min_hz: float = 76.0e9
    f_max_hz: float = 77.0e9
    codes: tuple[int, ...] | None = None
    freqs_hz: tuple[float, ...] | None = None
    file: str | None = None

    @classmethod
    def from_table(cls, data: Any) -> CalibrationSection:
        """Validate ``[calibration]``."""
        t = TableReader(data, "calibration", cls.KEYS)
        mode = t.string("mode", cls.mode, choices=CALIBRATION_MODES)
        f_min = t.number("f_min_hz", cls.f_min_hz, gt=0.0)
        codes = t.integers("codes", None, min_len=2, ge=0, le=(1 << _DAC_BITS) - 1)
        freqs = t.numbers("freqs_hz", None, min_len=2, gt=0.0)
        if mode == "table" and (codes is None or freqs is None):
            missing = " and ".join(t.key(k) for k, v in (("codes", codes), ("freqs_hz", freqs)) if v is None)
            raise ConfigError(f"{missing} missing: calibration.mode = 'table' needs codes and freqs_hz")
        file = t.string("file") if "file" in (data or {}) else None
        if mode == "file" and file is None:
            raise ConfigError(f"{t.key('file')} missing: calibration.mode = 'file' needs the file `hil calibrate` wrote")
        if (codes is None) != (freqs is None):
            raise ConfigError("calibration.codes and calibration.freqs_hz go together; give both or neither")
        if codes is not None and freqs is not None:
            if len(codes) != len(freqs):
                raise ConfigError(f"calibration.codes has {len(codes)} values but calibration.freqs_hz has "
                                  f"{len(freqs)}; they must be the same length")
            _check_increasing("codes", codes)
            _check_increasing("freqs_hz", freqs)
        return cls(mode=mode,
                   points=t.integer("points", cls.points, ge=2, le=1 << _DAC_BITS),
                   gate_time_s=t.number("gate_time_s", cls.gate_time_s, gt=0.0),
                   f_min_hz=f_min,
                   f_max_hz=t.number("f_max_hz", cls.f_max_hz, gt=f_min),
                   codes=codes,
                   freqs_hz=freqs,
                   file=file)

    def to_dict(self) -> dict[str, Any]:
        """The resolved table (``codes``/``freqs_hz`` only when given)."""
        return plain(self)

    @property
    def span_hz(self) -> tuple[float, float] | None:
        """Frequency span the V-f table will cover, Hz; ``None`` in counter mode (measured)."""
        if self.mode == "linear":
            return self.f_min_hz, self.f_max_hz
        if self.mode == "table" and self.freqs_hz is not None:
            return self.freqs_hz[0], self.freqs_hz[-1]
        return None

    def static_vf_table(self, *, dac_bits: int = _DAC_BITS) -> VfTable | None:
        """The V-f table of table or linear mode; ``None`` in counter mode (measured at session start) and
        file mode (read by the bench, which knows the config's folder and the board)."""
        if self.mode == "linear":
            return VfTable.linear(self.f_min_hz, self.f_max_hz, dac_bits=dac_bits)
        if self.mode == "table":
            return VfTable(self.codes, self.freqs_hz, dac_bits=dac_bits)  # type: ignore[arg-type]
        return None


def _check_increasing(name: str, values: tuple[float, ...] | tuple[int, ...]) -> None:
    """The V-f characteristic is monotonic: refuse a point not above its predecessor."""
    unit = " Hz" if name.endswith("_hz") else ""
    for i in range(1, len(values)):
        if not values[i] > values[i - 1]:
            raise ConfigError(f"calibration.{name}[{i}] = {show(values[i])}{unit} is not above "
                              f"calibration.{name}[{i - 1}] = {show(values[i - 1])}{unit}; the V-f table "
                              "must be strictly increasing")
