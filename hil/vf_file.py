"""V-f calibration files (US 8,232,914, claims 3 and 12: the V-f characteristic stored in advance).

``hil calibrate`` measures the curve through the modulator's frequency counter
(:func:`hil.calibration.calibrate_vf`) and stores it with the board it belongs to; a session
with ``[calibration] mode = "file"`` reuses it instead of measuring again. JSON, one object:

``{"format": "radar-hil V-f calibration", "version": 1, "board": {"serial", "board_name",
"firmware"}, "date_utc", "dac_bits", "gate_time_s", "points": {"codes", "freqs_hz"},
"fit": {"model", "straight_line_max_dev_hz", "f_min_hz", "f_max_hz"}}``.
"""
from __future__ import annotations

import datetime as _dt
import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from hil.errors import ConfigError
from hil.vf_table import VfTable

__all__ = ["CalibrationWarning", "save_vf_file", "load_vf_file", "check_board"]

FORMAT = "radar-hil V-f calibration"
VERSION = 1


class CalibrationWarning(UserWarning):
    """A stored calibration that may not fit the board it is used with."""


def save_vf_file(path: str | Path, table: VfTable, *, serial: str, board_name: str, firmware: str,
                 gate_time_s: float) -> dict[str, Any]:
    """Write ``table`` and the board it was measured on to ``path``; return the stored object."""
    codes = np.asarray(table.codes, dtype=np.int64)
    freqs = np.asarray(table.freqs_hz, dtype=np.float64)
    line = freqs[0] + (freqs[-1] - freqs[0]) * (codes - codes[0]) / (codes[-1] - codes[0])
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "board": {"serial": serial, "board_name": board_name, "firmware": firmware},
        "date_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "dac_bits": table.dac_bits,
        "gate_time_s": float(gate_time_s),
        "points": {"codes": codes.tolist(), "freqs_hz": freqs.tolist()},
        "fit": {"model": "pchip", "f_min_hz": table.f_min_hz, "f_max_hz": table.f_max_hz,
                "straight_line_max_dev_hz": float(np.max(np.abs(freqs - line)))},
    }
    Path(path).write_text(json.dumps(doc, indent=1))
    return doc


def load_vf_file(path: str | Path, *, key: str = "calibration.file") -> tuple[VfTable, dict[str, Any]]:
    """Read a calibration file: the V-f table and the stored object.

    Raises
    ------
    ConfigError
        Naming ``key`` and the path, if the file is missing, not a calibration file, or
        its points do not make a V-f table.
    """
    p = Path(path)
    try:
        doc = json.loads(p.read_text())
    except OSError as exc:
        raise ConfigError(f"{key} = {str(path)!r}: cannot read it: {exc}") from exc
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{key} = {str(path)!r} is not JSON: {exc}") from exc
    if not isinstance(doc, dict) or doc.get("format") != FORMAT or doc.get("version") != VERSION:
        raise ConfigError(f"{key} = {str(path)!r} is not a {FORMAT} file (version {VERSION}); "
                          "write one with `hil calibrate`")
    try:
        table = VfTable(doc["points"]["codes"], doc["points"]["freqs_hz"], dac_bits=int(doc["dac_bits"]))
    except (KeyError, TypeError) as exc:
        raise ConfigError(f"{key} = {str(path)!r}: missing {exc}") from exc
    except ConfigError as exc:
        raise ConfigError(f"{key} = {str(path)!r}: {exc}") from exc
    return table, doc


def check_board(doc: dict[str, Any], *, serial: str, dac_bits: int, path: str | Path) -> None:
    """Warn (:class:`CalibrationWarning`) if ``doc`` was measured on another board; refuse other DAC widths."""
    stored = doc.get("board", {}).get("serial")
    if stored != serial:
        warnings.warn(f"calibration file {str(path)!r} was measured on board {stored!r}, this modulator is "
                      f"{serial!r}: its V-f curve may differ; run `hil calibrate` for this board",
                      CalibrationWarning, stacklevel=3)
    if int(doc.get("dac_bits", -1)) != dac_bits:
        raise ConfigError(f"calibration.file = {str(path)!r} holds a {doc.get('dac_bits')}-bit DAC table, the "
                          f"modulator has {dac_bits} bits")
