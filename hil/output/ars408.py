"""Target rows -> one ARS 408 object-list cycle of CAN messages, encoded by cantools from our DBC.

Mapping (docs/can-output.md): for a row with range ``R``, azimuth ``theta`` (+ left) and
radial velocity ``v`` (+ receding)

* ``Obj_DistLong = R cos theta``, ``Obj_DistLat = R sin theta`` (left positive);
* ``Obj_VrelLong = v cos theta``, ``Obj_VrelLat = v sin theta``;
* a NaN azimuth (the method does not measure it) is sent as ``theta = 0``: the target is
  put on the boresight at its range;
* a NaN velocity is sent as 0 m/s with ``Obj_DynProp = 4`` (unknown);
* ``Obj_RCS`` = the detection level (dB full scale) + ``rcs_offset_db``.

Values outside a signal's DBC range are clipped to it and counted per signal
(:attr:`ObjectListEncoder.clipped`); encoding never raises on a value.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from functools import lru_cache
from importlib.resources import files

import can
import cantools
import numpy as np

from hil.output.dbc_pack import MessagePacker

__all__ = ["dbc_path", "load_dbc", "ObjectListEncoder", "DynProp", "dyn_prop", "INTERFACE_VERSION",
           "STATUS_ID", "GENERAL_ID", "QUALITY_ID", "EXTENDED_ID", "SPEED_ID", "RMS_INVALID"]

STATUS_ID, GENERAL_ID, QUALITY_ID, EXTENDED_ID, SPEED_ID = 0x60A, 0x60B, 0x60C, 0x60D, 0x300
INTERFACE_VERSION = 1
RMS_INVALID = 31  #: 0x60C standard-deviation code "invalid" (not filled by radar-hil)
_PROB_TENTATIVE, _PROB_CONFIRMED = 3, 5  # "< 75 %", "< 99 %"
_MEAS_NEW, _MEAS_MEASURED = 1, 2


def dbc_path():
    """The project's DBC file (package data ``hil/output/ars408.dbc``) as a Traversable."""
    return files("hil.output").joinpath("ars408.dbc")


@lru_cache(maxsize=1)
def load_dbc() -> cantools.database.can.Database:
    """The project's ARS 408 DBC, loaded by cantools in strict mode (cached)."""
    return cantools.database.load_string(dbc_path().read_text(encoding="utf-8"), database_format="dbc", strict=True)


class DynProp:
    """``Obj_DynProp`` values used by radar-hil (the DBC lists all eight)."""

    MOVING = 0
    STATIONARY = 1
    ONCOMING = 2
    UNKNOWN = 4


def dyn_prop(v_mps: float, azimuth_rad: float, ego_speed_mps: float | None, threshold_mps: float) -> int:
    """Dynamic property of one target from its radial velocity and the ego speed.

    The target's own velocity along the line of sight is ``v + u cos theta`` for the ego
    speed ``u`` (forward positive): within ``threshold_mps`` of 0 it is stationary, away
    from the sensor it is moving (same direction), towards the sensor oncoming. Without an
    ego speed (``None``: no 0x300 SpeedInformation on the bus) the sensor is taken to stand
    still (``u = 0``), which is the bench's case. NaN ``v`` gives unknown.
    """
    if not math.isfinite(v_mps):
        return DynProp.UNKNOWN
    ground = v_mps + (ego_speed_mps or 0.0) * math.cos(azimuth_rad)
    if abs(ground) <= threshold_mps:
        return DynProp.STATIONARY
    return DynProp.MOVING if ground > 0 else DynProp.ONCOMING


@dataclass(frozen=True)
class _Limits:
    lo: float
    hi: float


class ObjectListEncoder:
    """Build object-list cycles: one ``Obj_0_Status`` then one ``Obj_1_General`` per object.

    Parameters
    ----------
    quality, extended : bool
        Also send ``Obj_2_Quality`` / ``Obj_3_Extended`` after each object's general message.
    rcs_offset_db : float
        Added to a row's ``power_db`` for ``Obj_RCS``.
    stationary_mps : float
        Speed threshold of :func:`dyn_prop`.

    Attributes
    ----------
    clipped : collections.Counter
        Values clipped to their signal's range, per signal name, since construction.
    """

    def __init__(self, *, quality: bool = False, extended: bool = False, rcs_offset_db: float = 0.0,
                 stationary_mps: float = 0.5) -> None:
        db = load_dbc()
        self.quality, self.extended = bool(quality), bool(extended)
        self.rcs_offset_db = float(rcs_offset_db)
        self.stationary_mps = float(stationary_mps)
        self.clipped: Counter[str] = Counter()
        self._status = db.get_message_by_frame_id(STATUS_ID)
        self._general = db.get_message_by_frame_id(GENERAL_ID)
        self._quality = db.get_message_by_frame_id(QUALITY_ID)
        self._extended = db.get_message_by_frame_id(EXTENDED_ID)
        # packed without cantools' per-call generality (MessagePacker is held to cantools' bytes)
        self._pack_status, self._pack_general, self._pack_quality, self._pack_extended = (
            MessagePacker(m).encode for m in (self._status, self._general, self._quality, self._extended))
        self._limits = {s.name: _Limits(float(s.minimum), float(s.maximum)) for s in self._general.signals}
        self._extended_values = {"Obj_ArelLong": 0.0, "Obj_ArelLat": 0.0, "Obj_Class": 0,
                                 "Obj_OrientationAngle": 0.0, "Obj_Length": 0.0, "Obj_Width": 0.0}

    @property
    def messages_per_object(self) -> list[int]:
        """Payload lengths of the messages sent per object (for the bus-load budget)."""
        out = [self._general.length]
        if self.quality:
            out.append(self._quality.length)
        if self.extended:
            out.append(self._extended.length)
        return out

    @property
    def status_length(self) -> int:
        """Payload length of ``Obj_0_Status``."""
        return self._status.length

    def _clip(self, name: str, value: float) -> float:
        lim = self._limits[name]
        if value < lim.lo:
            self.clipped[name] += 1
            return lim.lo
        if value > lim.hi:
            self.clipped[name] += 1
            return lim.hi
        return value

    def cycle(self, rows: np.ndarray, ids: np.ndarray, meas_counter: int, *, ego_speed_mps: float | None = None,
              confirmed: np.ndarray | None = None, new: np.ndarray | None = None) -> list[can.Message]:
        """Encode one cycle.

        Parameters
        ----------
        rows : numpy.ndarray of TARGET_DTYPE
            The objects to send, in the order to send them (already capped and sorted).
        ids : array_like of int
            ``Obj_ID`` per row (0..255).
        meas_counter : int
            ``Obj_MeasCounter`` (taken modulo 65536).
        ego_speed_mps : float, optional
            Ego speed for :func:`dyn_prop` (forward positive).
        confirmed, new : array_like of bool, optional
            Track state per row for ``Obj_2_Quality`` (probability of existence, measurement state).
        """
        n = len(rows)
        msgs = [can.Message(arbitration_id=STATUS_ID, is_extended_id=False, data=self._pack_status(
            {"Obj_NofObjects": n, "Obj_MeasCounter": int(meas_counter) & 0xFFFF,
             "Obj_InterfaceVersion": INTERFACE_VERSION}))]
        # per-object arithmetic on Python floats (numpy costs more per call than a cycle's work)
        r, v, power = rows["range_m"].tolist(), rows["velocity_mps"].tolist(), rows["power_db"].tolist()
        az = [math.radians(a) if math.isfinite(a) else 0.0 for a in rows["azimuth_deg"].tolist()]
        cos, sin = [math.cos(a) for a in az], [math.sin(a) for a in az]
        ids = [int(i) for i in ids]
        general, clip, ego, thr = self._pack_general, self._clip, ego_speed_mps, self.stationary_mps
        for k in range(n):
            oid, vk = ids[k], v[k]
            v_known = math.isfinite(vk)
            data = general({
                "Obj_ID": oid,
                "Obj_DistLong": clip("Obj_DistLong", r[k] * cos[k]),
                "Obj_DistLat": clip("Obj_DistLat", r[k] * sin[k]),
                "Obj_VrelLong": clip("Obj_VrelLong", vk * cos[k]) if v_known else 0.0,
                "Obj_VrelLat": clip("Obj_VrelLat", vk * sin[k]) if v_known else 0.0,
                "Obj_DynProp": dyn_prop(vk, az[k], ego, thr),
                "Obj_RCS": clip("Obj_RCS", power[k] + self.rcs_offset_db),
            })
            msgs.append(can.Message(arbitration_id=GENERAL_ID, is_extended_id=False, data=data))
            if self.quality:
                msgs.append(can.Message(arbitration_id=QUALITY_ID, is_extended_id=False, data=self._pack_quality({
                    "Obj_ID": oid,
                    **{s: RMS_INVALID for s in ("Obj_DistLong_rms", "Obj_DistLat_rms", "Obj_VrelLong_rms",
                                                "Obj_VrelLat_rms", "Obj_ArelLong_rms", "Obj_ArelLat_rms",
                                                "Obj_Orientation_rms")},
                    "Obj_MeasState": _MEAS_NEW if new is not None and new[k] else _MEAS_MEASURED,
                    "Obj_ProbOfExist": _PROB_CONFIRMED if confirmed is None or confirmed[k] else _PROB_TENTATIVE,
                })))
            if self.extended:
                msgs.append(can.Message(arbitration_id=EXTENDED_ID, is_extended_id=False, data=self._pack_extended(
                    {"Obj_ID": oid, **self._extended_values})))
        return msgs
