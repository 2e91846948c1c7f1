"""CAN object-list output: DBC, encoding (checked by an independent bit-level decoder), clipping,
bus-load cap, queue-full and bus-error behaviour, stable IDs, DynProp with and without ego speed."""
from __future__ import annotations

import math
import threading
import time
from dataclasses import replace

import can
import cantools
import numpy as np
import pytest

from hil.config import CanOutputSection
from hil.output import CanObjectOutput, ObjectListEncoder, decode_log, dbc_path, dyn_prop, load_dbc, object_cap
from hil.output.ars408 import DynProp
from hil.output.busload import frame_bits, worst_case_bits
from hil.output.decode import decode_messages
from hil.output.sender import CanSender
from hil.processing import make_targets

PERIOD = 0.03328

# The byte layout of the issue (ARS 408 object list), written out here independently of the DBC:
# name -> (start bit of the MSB in DBC numbering, length, factor, offset)
GENERAL_LAYOUT = {
    "Obj_ID": (7, 8, 1, 0), "Obj_DistLong": (15, 13, 0.2, -500.0), "Obj_DistLat": (18, 11, 0.2, -204.6),
    "Obj_VrelLong": (39, 10, 0.25, -128.0), "Obj_VrelLat": (45, 9, 0.25, -64.0), "Obj_DynProp": (50, 3, 1, 0),
    "Obj_RCS": (63, 8, 0.5, -64.0),
}
STATUS_LAYOUT = {"Obj_NofObjects": (7, 8, 1, 0), "Obj_MeasCounter": (15, 16, 1, 0), "Obj_InterfaceVersion": (31, 4, 1, 0)}


def motorola_raw(data: bytes, start: int, length: int) -> int:
    """Big-endian field: MSB at bit ``start`` (bit 7 = MSB of byte 0), continuing to lower bits
    and then into bit 7 of the next byte."""
    value, pos = 0, start
    for _ in range(length):
        value = (value << 1) | ((data[pos // 8] >> (pos % 8)) & 1)
        pos = pos + 15 if pos % 8 == 0 else pos - 1
    return value


def independent_decode(data: bytes, layout) -> dict[str, float]:
    return {name: motorola_raw(data, s, n) * f + o for name, (s, n, f, o) in layout.items()}


def rows_of(r, v=None, az=None, p=None, frame=0):
    r = np.atleast_1d(np.asarray(r, float))
    return make_targets(frame, r, np.full(r.size, -20.0) if p is None else p, velocity_mps=v, azimuth_deg=az)


# -- DBC ------------------------------------------------------------------------------

def test_dbc_loads_in_strict_mode_with_the_issue_layout():
    db = cantools.database.load_string(dbc_path().read_text(encoding="utf-8"), database_format="dbc", strict=True)
    assert db.dbc.attributes["Baudrate"].value == 500_000
    sizes = {m.frame_id: (m.name, m.length) for m in db.messages}
    assert sizes == {0x300: ("SpeedInformation", 2), 0x60A: ("Obj_0_Status", 4), 0x60B: ("Obj_1_General", 8),
                     0x60C: ("Obj_2_Quality", 7), 0x60D: ("Obj_3_Extended", 8)}
    for fid, layout in ((0x60B, GENERAL_LAYOUT), (0x60A, STATUS_LAYOUT)):
        msg = db.get_message_by_frame_id(fid)
        for name, (start, length, factor, offset) in layout.items():
            s = msg.get_signal_by_name(name)
            assert (s.start, s.length, s.byte_order, s.scale, s.offset) == (start, length, "big_endian", factor, offset)
    speed = db.get_message_by_frame_id(0x300)
    s = speed.get_signal_by_name("RadarDevice_Speed")
    assert (s.start, s.length, s.scale, s.byte_order) == (4, 13, 0.02, "big_endian")
    s = speed.get_signal_by_name("RadarDevice_SpeedDirection")
    assert (s.start, s.length) == (7, 2)
    assert all(sig.byte_order == "big_endian" for m in db.messages for sig in m.signals)


# -- encoding ---------------------------------------------------------------------------

_MIXED_DBC = """VERSION ""
BU_: A
BO_ 256 Mixed: 8 A
 SG_ Le_Signed : 0|12@1- (0.5,-3) [-1027|1020.5] "" A
 SG_ Le_Unsigned : 12|9@1+ (1,0) [0|511] "" A
 SG_ Be_Signed : 39|10@0- (0.25,0) [-128|127.75] "" A
 SG_ Be_Unsigned : 45|14@0+ (0.1,-100) [-100|1538.3] "" A
"""


def _random_values(msg, rng):
    """Physical values on the raw grid, anywhere in each signal's raw range."""
    out = {}
    for sig in msg.signals:
        lo, hi = (-(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1) if sig.is_signed else (0, (1 << sig.length) - 1)
        out[sig.name] = int(rng.integers(lo, hi + 1)) * sig.scale + sig.offset
    return out


def test_message_packer_gives_cantools_bytes_for_every_message_and_byte_order():
    from hil.output.dbc_pack import MessagePacker

    rng = np.random.default_rng(5)
    mixed = cantools.database.load_string(_MIXED_DBC, database_format="dbc", strict=True)
    messages = list(load_dbc().messages) + list(mixed.messages)  # ours are big-endian unsigned; Mixed has the rest
    for msg in messages:
        pack = MessagePacker(msg).encode
        for _ in range(300):
            values = _random_values(msg, rng)
            assert pack(values) == msg.encode(values, strict=False), (msg.name, values)
    general = load_dbc().get_message_by_frame_id(0x60B)
    with pytest.raises(ValueError, match="Obj_1_General.Obj_ID: .* outside 0..255"):
        MessagePacker(general).encode({**_random_values(general, rng), "Obj_ID": 256})


def test_round_trip_and_independent_bit_level_decoder_agree_within_quantisation():
    rng = np.random.default_rng(408)
    n = 40
    r = rng.uniform(1.0, 200.0, n)
    az = rng.uniform(-60.0, 60.0, n)
    v = rng.uniform(-40.0, 40.0, n)
    p = rng.uniform(-60.0, 60.0, n)
    rows = rows_of(r, v, az, p)
    ids = np.arange(n) + 7
    msgs = ObjectListEncoder().cycle(rows, ids, meas_counter=70000)
    assert [m.arbitration_id for m in msgs] == [0x60A] + [0x60B] * n
    st = independent_decode(bytes(msgs[0].data), STATUS_LAYOUT)
    assert st == {"Obj_NofObjects": n, "Obj_MeasCounter": 70000 % 65536, "Obj_InterfaceVersion": 1}
    general = load_dbc().get_message_by_frame_id(0x60B)
    th = np.deg2rad(az)
    for k, m in enumerate(msgs[1:]):
        mine = independent_decode(bytes(m.data), GENERAL_LAYOUT)
        theirs = general.decode(bytes(m.data), decode_choices=False)
        for name in GENERAL_LAYOUT:
            assert mine[name] == pytest.approx(float(theirs[name]), abs=1e-9), name
        assert mine["Obj_ID"] == ids[k]
        # within half a quantisation step (plus float slack) of the documented mapping
        assert mine["Obj_DistLong"] == pytest.approx(r[k] * np.cos(th[k]), abs=0.1 + 1e-6)
        assert mine["Obj_DistLat"] == pytest.approx(r[k] * np.sin(th[k]), abs=0.1 + 1e-6)
        assert mine["Obj_VrelLong"] == pytest.approx(v[k] * np.cos(th[k]), abs=0.125 + 1e-6)
        assert mine["Obj_VrelLat"] == pytest.approx(v[k] * np.sin(th[k]), abs=0.125 + 1e-6)
        assert mine["Obj_RCS"] == pytest.approx(p[k], abs=0.25 + 1e-6)


def test_nan_azimuth_on_boresight_and_nan_velocity_unknown():
    msgs = ObjectListEncoder().cycle(rows_of([30.0, 12.0], v=[np.nan, -3.0], az=[np.nan, np.nan]), [0, 1], 5)
    a, b = (independent_decode(bytes(m.data), GENERAL_LAYOUT) for m in msgs[1:])
    assert a["Obj_DistLong"] == pytest.approx(30.0, abs=1e-6) and a["Obj_DistLat"] == pytest.approx(0.0, abs=1e-9)
    assert a["Obj_VrelLong"] == 0.0 and a["Obj_VrelLat"] == 0.0 and a["Obj_DynProp"] == DynProp.UNKNOWN
    assert b["Obj_VrelLong"] == pytest.approx(-3.0) and b["Obj_DynProp"] == DynProp.ONCOMING


def test_values_outside_a_signal_range_are_clipped_and_counted():
    enc = ObjectListEncoder()
    rows = rows_of([2000.0, 50.0, 10.0], v=[0.0, 300.0, -0.0], az=[0.0, 0.0, 0.0], p=np.array([-20.0, 99.0, -120.0]))
    msgs = enc.cycle(rows, [0, 1, 2], 0)
    d = [independent_decode(bytes(m.data), GENERAL_LAYOUT) for m in msgs[1:]]
    assert d[0]["Obj_DistLong"] == pytest.approx(1138.2)
    assert d[1]["Obj_VrelLong"] == pytest.approx(127.75) and d[1]["Obj_RCS"] == pytest.approx(63.5)
    assert d[2]["Obj_RCS"] == pytest.approx(-64.0)
    assert enc.clipped == {"Obj_DistLong": 1, "Obj_VrelLong": 1, "Obj_RCS": 2}


def test_quality_and_extended_messages_carry_id_and_documented_values():
    enc = ObjectListEncoder(quality=True, extended=True)
    msgs = enc.cycle(rows_of([10.0, 20.0]), [3, 4], 1, confirmed=np.array([True, False]), new=np.array([False, True]))
    assert [m.arbitration_id for m in msgs] == [0x60A, 0x60B, 0x60C, 0x60D, 0x60B, 0x60C, 0x60D]
    q = bytes(msgs[5].data)  # object 4's quality: tentative and new
    assert q[0] == 4 and motorola_raw(q, 55, 3) == 3 and motorola_raw(q, 52, 3) == 1
    assert motorola_raw(q, 15, 5) == 31  # DistLong_rms "invalid": not filled
    q = bytes(msgs[2].data)
    assert motorola_raw(q, 55, 3) == 5 and motorola_raw(q, 52, 3) == 2
    cycles = decode_messages(msgs)
    assert cycles[0].objects[1]["Obj_Class"] == 0 and cycles[0].objects[1]["Obj_ProbOfExist"] == 3


# -- bus load -----------------------------------------------------------------------------

def reference_frame_bits(aid: int, data: bytes) -> int:
    """Bit by bit, as a CAN controller transmits: shift-register CRC-15, then stuffing inserted."""
    def bits(v, w):
        return [(v >> (w - 1 - i)) & 1 for i in range(w)]
    seq = [0, *bits(aid, 11), 0, 0, 0, *bits(len(data), 4)] + [b for byte in data for b in bits(byte, 8)]
    crc = 0
    for b in seq:
        top = ((crc >> 14) & 1) ^ b
        crc = (crc << 1) & 0x7FFF
        if top:
            crc ^= 0x4599
    seq += bits(crc, 15)
    out: list[int] = []
    for b in seq:
        out.append(b)
        if len(out) >= 5 and len(set(out[-5:])) == 1:
            out.append(1 - b)  # stuff bit; it belongs to the next run (the window sees it)
    return len(out) + 13       # CRC delimiter, ACK slot + delimiter, EOF, interframe space


def test_worst_case_frame_lengths_and_exact_stuffing():
    # Davis et al. 2007: 8 n + 47 + floor((34 + 8 n - 1) / 4)
    assert [worst_case_bits(n) for n in (0, 2, 4, 7, 8)] == [55, 75, 95, 125, 135]
    # ID 0, DLC 0: 34 zero bits up to the CRC (CRC of zeros is 0): a stuff bit after 5, 10, ... 30
    assert frame_bits(0x000, b"") == 34 + 6 + 13 == reference_frame_bits(0x000, b"")
    rng = np.random.default_rng(1)
    for _ in range(120):
        n = int(rng.integers(0, 9))
        data = bytes(rng.integers(0, 256, n, dtype=np.uint8))
        aid = int(rng.integers(0, 0x800))
        bits = frame_bits(aid, data)
        assert bits == reference_frame_bits(aid, data)
        assert 47 + 8 * n <= bits <= worst_case_bits(n)
    # runs of exactly 5, 10, ... equal bits: stuff bits that join the next run
    for pattern in ("0000011111", "00000111110", "1111100000000001", "0000111100001111"):
        bits = (pattern * 8)[:64]
        data = int(bits, 2).to_bytes(8, "big")
        assert frame_bits(0x555, data) == reference_frame_bits(0x555, data)
    # the frames the output sends
    for m in ObjectListEncoder(quality=True, extended=True).cycle(rows_of([10.0, 99.0], v=[1.0, -7.0]), [0, 200], 3):
        assert frame_bits(m.arbitration_id, bytes(m.data)) == reference_frame_bits(m.arbitration_id, bytes(m.data))


def test_object_cap_from_the_budget():
    # 0.6 x 500 kbit/s x 33.28 ms = 9984 bits: (9984 - 95) // 135 = 73
    assert object_cap(bitrate=500_000, frame_period_s=PERIOD, max_bus_load=0.6, status_bytes=4, object_bytes=[8]) == 73
    # with quality (7 bytes) and extended (8 bytes): (9984 - 95) // (135 + 125 + 135) = 25
    assert object_cap(bitrate=500_000, frame_period_s=PERIOD, max_bus_load=0.6, status_bytes=4,
                      object_bytes=[8, 7, 8]) == 25


def _section(**kw) -> CanOutputSection:
    return replace(CanOutputSection(), channel=f"test-can-{time.monotonic_ns()}", **kw)


@pytest.mark.parametrize("priority", ["nearest", "strongest"])
def test_cycle_capped_to_the_budget_keeps_the_highest_priority(tmp_path, priority):
    # 125 kbit/s at 10 ms, 60 %: 750 bits -> (750 - 95) // 135 = 4 objects
    sec = _section(bitrate=125_000, priority=priority)
    out = CanObjectOutput(sec, frame_period_s=0.010, log_path=tmp_path / "c.blf")
    assert out.max_objects == 4
    r = np.array([50.0, 10.0, 30.0, 20.0, 40.0, 60.0])
    p = np.array([-10.0, -50.0, -20.0, -40.0, -30.0, -5.0])
    for k in range(3):
        out.frame(k, k * 0.010, rows_of(r, p=p, frame=k))
    summary = out.close()
    assert summary["objects_capped"] == 3 * 2 and summary["max_objects"] == 4
    cycles = decode_log(tmp_path / "c.blf")
    assert len(cycles) == 3 and all(c.complete and c.n_objects == 4 for c in cycles)
    longs = [round(o["Obj_DistLong"]) for o in cycles[-1].objects]
    assert longs == ([10, 20, 30, 40] if priority == "nearest" else [60, 50, 30, 40])
    # measured load: exact frame bits over bitrate x period, never above the worst case
    assert 0 < summary["bus_load"] <= summary["worst_case_bus_load"] <= 0.6


def test_frames_shorter_than_min_cycle_feed_the_tracker_but_send_one_cycle_per_min_cycle(tmp_path):
    # 1 ms frames, min_cycle_s = 5 ms: cycles at frames 0, 5, 10, ...; the budget is that of
    # 5 ms: 0.6 x 500 kbit/s x 5 ms = 1500 bits -> (1500 - 95) // 135 = 10 objects
    out = CanObjectOutput(_section(min_cycle_s=0.005), frame_period_s=0.001, log_path=tmp_path / "m.blf")
    assert out.max_objects == 10 and out.cycle_period_s == 0.005
    for k in range(23):  # a target receding 10 m/s: the tracker follows it frame by frame
        out.frame(k, k * 0.001, rows_of([20.0 + 0.01 * k, 40.0], v=[10.0, 0.0], frame=k))
    summary = out.close()
    assert summary["frames"] == 23 and summary["cycles"] == summary["cycles_sent"] == 5
    cycles = decode_log(tmp_path / "m.blf")
    assert [c.meas_counter for c in cycles] == [0, 5, 10, 15, 20]
    assert all(c.complete and c.n_objects == 2 for c in cycles)
    assert {o["Obj_ID"] for c in cycles for o in c.objects if o["Obj_DistLong"] < 30} == {cycles[0].objects[0]["Obj_ID"]}
    assert out.tracker.tracks and max(t.age for t in out.tracker.tracks) == 23  # fed every frame
    # the cycles sit on a fixed 5 ms grid of frame time: a frame left out (invalid) does not
    # shift the later cycles, its slot is served by the next frame in it
    gappy = CanObjectOutput(_section(min_cycle_s=0.005), frame_period_s=0.001, log_path=tmp_path / "g.blf")
    for k in (0, 1, 2, 3, 4, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16):
        gappy.frame(k, k * 0.001, rows_of([20.0], frame=k))
    gappy.close()
    assert [c.meas_counter for c in decode_log(tmp_path / "g.blf")] == [0, 6, 10, 15]
    # min_cycle_s = 0: one cycle per frame, as before
    every = CanObjectOutput(_section(min_cycle_s=0.0), frame_period_s=0.010, log_path=None)
    for k in range(4):
        every.frame(k, k * 0.010, rows_of([20.0], frame=k))
    assert every.close()["cycles"] == 4


# -- sending: queue full, bus errors ------------------------------------------------------

class SlowBus(can.BusABC):
    """An interface that accepts nothing until released (a stalled bus)."""

    def __init__(self):
        super().__init__(channel="slow")
        self.release = threading.Event()
        self.sent: list[can.Message] = []

    def send(self, msg, timeout=None):
        self.release.wait(10.0)
        self.sent.append(msg)

    def _recv_internal(self, timeout):
        return None, False


class FailingBus(can.BusABC):
    """An interface whose send fails on the given call numbers (bus-off, no ACK, ...)."""

    def __init__(self, fail_calls):
        super().__init__(channel="failing")
        self.fail_calls, self.calls, self.sent = set(fail_calls), 0, []

    def send(self, msg, timeout=None):
        self.calls += 1
        if self.calls in self.fail_calls:
            raise can.CanOperationError("transmit failed: bus off")
        self.sent.append(msg)

    def _recv_internal(self, timeout):
        return None, False


def test_full_queue_drops_whole_cycles_without_waiting(tmp_path):
    bus = SlowBus()
    out = CanObjectOutput(_section(queue_cycles=2), frame_period_s=PERIOD, bus=bus, log_path=tmp_path / "q.asc")
    for k in range(8):
        out.frame(k, k * PERIOD, rows_of([10.0, 20.0], frame=k))
    assert not bus.release.is_set() and bus.sent == []   # all 8 frames handed over while the bus took nothing
    bus.release.set()
    s = out.close()
    bus.shutdown()
    assert s["dropped_queue_full"] >= 8 - 2 - 1          # at most queue + one in flight were accepted
    assert s["cycles_sent"] + s["dropped_queue_full"] == 8
    assert len(bus.sent) == 3 * s["cycles_sent"]
    cycles = decode_messages(bus.sent)
    assert all(c.complete for c in cycles) and len(cycles) == s["cycles_sent"]
    assert len(decode_log(tmp_path / "q.asc")) == s["cycles_sent"]


def test_bus_error_drops_or_truncates_the_cycle_and_is_counted(tmp_path):
    bus = FailingBus(fail_calls={1, 4})  # cycle 0 fails on its status; cycle 1 on its 2nd object
    sender = CanSender(bus, queue_cycles=8, log_path=tmp_path / "e.blf")
    enc = ObjectListEncoder()
    for k in range(3):
        sender.submit(enc.cycle(rows_of([10.0, 20.0, 30.0]), [0, 1, 2], k))
    st = sender.close()
    bus.shutdown()
    assert (st.dropped_bus_error, st.truncated_bus_error, st.cycles_sent) == (1, 1, 1)
    assert "bus off" in st.errors[0]
    cycles = decode_log(tmp_path / "e.blf")   # the log holds what went out
    assert [(c.meas_counter, len(c.objects), c.complete) for c in cycles] == [(1, 1, False), (2, 3, True)]


def test_ego_speed_from_0x300_on_the_same_bus_sets_dynprop(tmp_path):
    sec = _section()
    out = CanObjectOutput(sec, frame_period_s=PERIOD, log_path=tmp_path / "s.blf")
    vehicle = can.Bus(interface="virtual", channel=sec.channel)
    try:
        speed = load_dbc().get_message_by_frame_id(0x300)
        vehicle.send(can.Message(arbitration_id=0x300, is_extended_id=False,
                                 data=speed.encode({"RadarDevice_Speed": 10.0, "RadarDevice_SpeedDirection": 1})))
        deadline = time.monotonic() + 10.0
        while out.sender.ego_speed_mps is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert out.sender.ego_speed_mps == pytest.approx(10.0)
        # ground speed along the sight line v + u cos(theta):
        rows = rows_of([10.0, 20.0, 30.0, 40.0], v=[-10.0, 0.0, -20.0, -5.0], az=[0.0, 0.0, 0.0, 60.0])
        out.frame(0, 0.0, rows)
    finally:
        summary = out.close()
        vehicle.shutdown()
    assert summary["speed_messages"] == 1
    dyn = [o["Obj_DynProp"] for o in decode_log(tmp_path / "s.blf")[0].objects]
    assert dyn == [DynProp.STATIONARY, DynProp.MOVING, DynProp.ONCOMING, DynProp.STATIONARY]


def test_dynprop_without_ego_speed_and_backward_ego():
    thr = 0.5
    assert [dyn_prop(v, 0.0, None, thr) for v in (0.2, 3.0, -3.0, math.nan)] == [
        DynProp.STATIONARY, DynProp.MOVING, DynProp.ONCOMING, DynProp.UNKNOWN]
    # reversing at 5 m/s: a fixed object ahead recedes at +5 m/s
    assert dyn_prop(5.0, 0.0, -5.0, thr) == DynProp.STATIONARY
    assert dyn_prop(5.0, 0.0, None, thr) == DynProp.MOVING


# -- stable IDs on the bus ---------------------------------------------------------------------

def test_object_ids_are_the_tracks_and_stay_stable(tmp_path):
    out = CanObjectOutput(_section(queue_cycles=64), frame_period_s=PERIOD, log_path=tmp_path / "i.blf")
    r0, v = np.array([12.0, 25.0, 40.0]), np.array([3.0, -6.0, 0.0])
    for k in range(30):
        r = r0 + v * k * PERIOD
        rows = rows_of(r, frame=k) if k < 20 else rows_of(np.append(r, 60.0), frame=k)  # a 4th target appears
        out.frame(k, k * PERIOD, rows)
    out.close()
    cycles = decode_log(tmp_path / "i.blf")
    assert len(cycles) == 30 and [c.meas_counter for c in cycles] == list(range(30))
    for c in cycles:
        by_range = sorted(c.objects, key=lambda o: o["Obj_DistLong"])  # the targets never cross
        assert [o["Obj_ID"] for o in by_range[:3]] == [0, 1, 2]
    assert [o["Obj_ID"] for o in cycles[-1].objects if o["Obj_DistLong"] > 55] == [3]


def test_unopenable_log_or_too_many_track_ids_are_output_errors(tmp_path):
    from hil.output import OutputError
    from hil.tracking import Tracker

    with pytest.raises(OutputError, match="output.can.log: cannot open"):
        CanObjectOutput(_section(), frame_period_s=PERIOD, log_path=tmp_path / "no" / "such" / "dir" / "c.blf")
    with pytest.raises(OutputError, match="Obj_ID carries 0..255"):
        CanObjectOutput(_section(), frame_period_s=PERIOD, tracker=Tracker(max_tracks=300))
    with pytest.raises(OutputError, match="alone exceeds the budget"):
        CanObjectOutput(_section(bitrate=10_000), frame_period_s=0.001)


def test_priority_order_is_numpys_stable_argsort_with_nan_last():
    # The object cap keeps the first objects of this order: it must be the order numpy's
    # stable argsort gives (ties in row order, NaN last), on many random rows with ties.
    from hil.output.can_output import priority_order

    rng = np.random.default_rng(7)
    for _ in range(2000):
        n = int(rng.integers(0, 12))
        key = rng.choice([1.0, 2.0, 2.5, np.nan, -3.0, 40.0], size=n)
        keep = sorted(rng.choice(n, size=int(rng.integers(0, n + 1)), replace=False).tolist()) if n else []
        expected = [keep[i] for i in np.argsort(key[keep], kind="stable")] if keep else []
        assert priority_order(key.tolist(), keep) == expected, (key, keep)
