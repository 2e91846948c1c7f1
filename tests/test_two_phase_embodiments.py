"""Embodiments of US 7,928,897 B2 as fields of the two_phase kind, each against the same
scene without the feature: wide velocity span (Eq. 9), unequal spacing (FIG. 12, claims 7,
16), virtual spacing (FIG. 8-9, Expression B, claims 9, 15), high-speed mode (FIG. 7)."""
from __future__ import annotations

import numpy as np
import pytest

from two_phase_world import KMH, LAM, frames, run, seed_waveform
from hil.methods import processing_plan

D = 1.46 * LAM


def row_near(rows, r):
    return rows[np.argmin(np.abs(rows["range_m"] - r))]


def test_wide_velocity_span_needs_the_short_dt():
    """-190 and +150 km/h: dt = 17 us (Eq. 9 for +-200 km/h) measures them; the seed's
    dt = 50 us with its -40..100 km/h range aliases them by multiples of 141 km/h."""
    targets = [(15.0, -190 * KMH, 8.0, 0.1), (40.0, 150 * KMH, -15.0, 0.05)]
    pos = np.arange(5) * D
    wide = run(seed_waveform(delta_ticks=17, v_min_mps=-200 * KMH, v_max_mps=200 * KMH), targets, pos)
    narrow = run(seed_waveform(), targets, pos)
    for r, v, az, _ in targets:
        got = row_near(wide, r)
        assert got["velocity_mps"] == pytest.approx(v, abs=1.0 * KMH)
        assert got["azimuth_deg"] == pytest.approx(az, abs=0.5)
        assert abs(row_near(narrow, r)["velocity_mps"] - v) > 100 * KMH  # aliased


UNEQUAL = np.array([0, 2, 4, 7, 10]) * D


def test_unequal_spacing_with_proportional_intervals():
    """2d, 2d, 3d, 3d switched at 2T, 2T, 3T, 3T with the mode vector at the real positions:
    correct; switched at equal intervals as if equally spaced: wrong azimuths."""
    targets = [(25.0, 60 * KMH, -6.0, 0.1), (50.0, -30 * KMH, 11.0, 0.05)]
    good = run(seed_waveform(slots=[0, 2, 4, 7, 10]), targets, UNEQUAL)
    for r, v, az, _ in targets:
        row = row_near(good, r)
        assert row["velocity_mps"] == pytest.approx(v, abs=0.3 * KMH)
        assert row["azimuth_deg"] == pytest.approx(az, abs=0.3)
    # equal intervals and the equal-spacing mode vector on the unequal array: the velocity
    # term is still linear in the switching order, the direction term is not, so the
    # azimuth comes out wrong
    naive = run(seed_waveform(), targets, UNEQUAL)
    errors = [abs(row_near(naive, r)["azimuth_deg"] - az) for r, _, az, _ in targets]
    assert not (np.array(errors) < 1.0).any(), naive


def test_unequal_spacing_sharpens_the_spectrum_peak():
    """The wider aperture (10 d instead of 4 d) narrows the beamformer peak (3rd embodiment)."""
    widths = {}
    for name, slots, pos in (("equal", [0, 1, 2, 3, 4], np.arange(5) * D), ("unequal", [0, 2, 4, 7, 10], UNEQUAL)):
        sched, iq = frames(seed_waveform(slots=slots, spectrum="beamformer"), [(20.0, 0.0, 3.0, 0.1)], pos)
        plan = processing_plan(sched, min_range_m=2.0)
        plan.process(iq[0], 0)
        spec = plan.last_spectra[0]["phase1"]
        widths[name] = np.count_nonzero(spec > 0.5 * spec.max())
    assert widths["unequal"] < 0.6 * widths["equal"]


VIRTUAL_D = 0.4 * LAM


@pytest.mark.parametrize("v_kmh, lost_without", [(2.0, False), (4.0, True)])
def test_virtual_spacing_keeps_the_peak_of_fig8(v_kmh, lost_without):
    """d = 0.4 lambda, target at 5 deg: at 2 km/h (FIG. 8(A)) the real-angle spectrum has its
    peak, at 4 km/h (FIG. 8(B)) it has none; with d' = 0.8 lambda (FIG. 9(B)) both are found
    and mapped back by Expression B."""
    targets = [(20.0, v_kmh * KMH, 5.0, 0.1)]
    pos = np.arange(5) * VIRTUAL_D
    kw = dict(element_spacing_m=VIRTUAL_D)
    with_virtual = run(seed_waveform(virtual_spacing_m=2 * VIRTUAL_D, **kw), targets, pos)
    assert with_virtual.size == 1
    assert with_virtual["velocity_mps"][0] == pytest.approx(v_kmh * KMH, abs=0.3 * KMH)
    assert with_virtual["azimuth_deg"][0] == pytest.approx(5.0, abs=0.5)
    without = run(seed_waveform(**kw), targets, pos)  # the rules would refuse this config
    right = (np.abs(without["velocity_mps"] - v_kmh * KMH) < 0.3 * KMH) & (np.abs(without["azimuth_deg"] - 5.0) < 0.5)
    if lost_without:  # no peak where the target is: what is left are side maxima, none right
        assert not right.any(), without
    else:
        assert without.size == 1 and right.all(), without


def test_high_speed_mode_switches_a_subset_for_a_shorter_frame():
    """FIG. 7: three of five elements, 3/5 of the frame, velocity and azimuth still measured."""
    targets = [(30.0, 45 * KMH, -7.0, 0.1)]
    pos = np.arange(5) * D
    normal, fast = seed_waveform(cycles=2), seed_waveform(cycles=2, high_speed=3)
    assert fast.tick_plan().n_ticks == pytest.approx(0.6 * normal.tick_plan().n_ticks)
    assert set(fast.tick_plan().element) == {0, 1, 2}
    rows = {name: run(w, targets, pos) for name, w in (("normal", normal), ("fast", fast))}
    for got in rows.values():
        assert got["velocity_mps"][0] == pytest.approx(45 * KMH, abs=0.5 * KMH)
        assert got["azimuth_deg"][0] == pytest.approx(-7.0, abs=0.5)


# Two targets in one range cell (5th embodiment, FIG. 13): different azimuths and
# velocities. Up beat S tau + f_D: B sits where its up beat equals A's, 0.545 m farther for
# 30 km/h less (range-Doppler coupling). The azimuths are chosen so that the two apparent
# directions are 0.27 apart in both phases (with 5 elements, peaks closer than the
# beamwidth lambda / (M d) = 0.14 in sine merge whatever the method).
SAME_CELL = {
    "fig13": [(30.0, 20 * KMH, 17.0, 0.1), (30.545, -10 * KMH, -17.2, 0.04)],
    "fig13-swapped-levels": [(30.0, 20 * KMH, 17.0, 0.04), (30.545, -10 * KMH, -17.2, 0.1)],
}


@pytest.mark.parametrize("scene", SAME_CELL)
def test_several_targets_in_one_range_cell_are_paired_by_level(scene):
    """Capon on 6 cycles (6 snapshots per phase in the first pass: two sources need more
    than one; the targets' Doppler difference decorrelates them from cycle to cycle)."""
    targets = SAME_CELL[scene]
    rows = run(seed_waveform(cycles=6), targets, np.arange(5) * D)
    assert rows.size == 2, rows
    for r, v, az, amp in targets:
        row = rows[np.argmin(np.abs(rows["azimuth_deg"] - az))]
        assert row["range_m"] == pytest.approx(r + v * 61.5e-3 / 2, abs=0.3), rows
        assert row["velocity_mps"] == pytest.approx(v, abs=0.5 * KMH), rows
        assert row["azimuth_deg"] == pytest.approx(az, abs=0.5), rows
        assert row["power_db"] == pytest.approx(20 * np.log10(amp), abs=1.5), rows


def test_pairing_follows_level_and_shape_within_eq18():
    from hil.processing.angle import pair_peaks

    kw = dict(spacing_m=D, delta_t_s=50e-6, wavelength_m=LAM, v_min_mps=-40 * KMH, v_max_mps=100 * KMH)
    # phase 2 lists the same two targets in the other order: the levels pair them back
    u1, u2 = [0.10, -0.20], [-0.25, 0.05]  # each pair's difference gives ~ +14 m/s
    pairs = pair_peaks(u1, [1.0, 0.1], [1.0, 1.0], u2, [0.1, 0.98], [1.0, 1.0], **kw)
    assert pairs == [(0, 1), (1, 0)]
    # Eq. 18: a partner whose velocity candidates all miss [v_min, v_max] is not admissible.
    # At the Eq. 9 limit (dt = 50 us) the inadmissible band is only 0.3 m/s wide; with a
    # shorter dt = 20 us the candidates are 98 m/s apart and most differences are excluded.
    kw["delta_t_s"] = 20e-6
    v_out = 0.5 * (100 * KMH + (-40 * KMH + LAM / (2 * 20e-6)))  # between v_max and the next candidate
    du = v_out * 2 * 20e-6 / D
    assert pair_peaks([0.1], [1.0], [1.0], [0.1 - du], [1.0], [1.0], **kw) == []
    assert pair_peaks([0.1], [1.0], [1.0], [0.1 - 10 * 2 * 20e-6 / D], [1.0], [1.0], **kw) == [(0, 0)]


def test_fig14_sawtooth_sections_range_corrected_with_eq1():
    """FIG. 14: up ramps only, phases differing in the unmodulated length; range from the up
    beat minus the Doppler of the Eq. 1 velocity (without the correction 80 km/h would
    read 0.53 m off)."""
    w = seed_waveform(shape="sawtooth", cycles=2)
    plan = w.tick_plan()
    assert set(plan.ramp[plan.gate]) == {1} and plan.gate.sum() == 2 * 2 * 5 * 256
    targets = [(35.0, 80 * KMH, -12.0, 0.1), (12.0, -30 * KMH, 6.0, 0.05)]
    rows = run(w, targets, np.arange(5) * D)
    assert rows.size == 2
    t_mid = plan.n_ticks * 1e-6 / 2
    for r, v, az, _ in targets:
        row = row_near(rows, r)
        assert row["range_m"] == pytest.approx(r + v * t_mid, abs=0.1)
        assert row["velocity_mps"] == pytest.approx(v, abs=0.3 * KMH)
        assert row["azimuth_deg"] == pytest.approx(az, abs=0.3)


def test_fig15_no_unmodulated_sections_in_phase_one():
    """FIG. 15: T1 = the section itself (settle + up + down), unmodulated time only in phase 2."""
    w = seed_waveform(interval_ticks=4 + 512, delta_ticks=50, cycles=2)
    plan = w.tick_plan()
    phase1 = plan.phase == 1
    assert np.count_nonzero(phase1 & ~plan.gate) == 2 * 5 * 4  # only the settle ticks
    assert np.count_nonzero((plan.phase == 2) & ~plan.gate) == 2 * 5 * (4 + 50)
    rows = run(w, [(22.0, 45 * KMH, 9.0, 0.1)], np.arange(5) * D)
    assert rows["velocity_mps"][0] == pytest.approx(45 * KMH, abs=0.3 * KMH)
    assert rows["azimuth_deg"][0] == pytest.approx(9.0, abs=0.3)


@pytest.mark.parametrize("side", ["tx", "both"])
def test_switched_transmit_elements(side):
    """The transmission antenna as the array (end of the description): TX-side switching
    (5 TX, 1 RX: with the TX fixed the RX positions are all 0 and nothing could be
    measured) or both sides (2 TX x 3 RX = 6 phase centres 0..5 d). Only x_tx + x_rx
    matters, so the same processing measures velocity and true azimuth."""
    if side == "tx":
        rx, tx = np.zeros(5), np.arange(5) * D
    else:  # pair m = (TX m // 3, RX m % 3): TX at 0, 3d; RX at 0, d, 2d
        m = np.arange(6)
        rx, tx = (m % 3) * D, (m // 3) * 3 * D
    targets = [(28.0, 55 * KMH, -9.0, 0.1), (60.0, -15 * KMH, 14.0, 0.05)]
    w = seed_waveform(elements=list(range(rx.size)), cycles=2)
    rows = run(w, targets, rx, tx_positions=tx)
    assert rows.size == 2
    for r, v, az, _ in targets:
        row = row_near(rows, r)
        assert row["velocity_mps"] == pytest.approx(v, abs=0.3 * KMH)
        assert row["azimuth_deg"] == pytest.approx(az, abs=0.3)


def test_fig16_two_sawtooth_sections_per_cycle_with_a_growing_gap():
    """FIG. 16: per transmission cycle (one element) two up ramps, the first of phase 1, the
    second of phase 2; the gap grows by dt from element to element, so phase 2's ramps are
    T1 + dt apart while phase 1's are T1 apart."""
    w = seed_waveform(shape="sawtooth_pair", cycles=3)
    plan = w.tick_plan()
    assert plan.n_ticks == 3 * 5 * 1000
    g = plan.gate
    starts = np.flatnonzero(np.diff(np.concatenate(([0], g.astype(int)))) == 1)
    ph = plan.phase[starts]
    np.testing.assert_array_equal(ph, np.tile([1, 2], 15))
    np.testing.assert_array_equal(np.diff(starts[ph == 1])[:4], 1000)
    np.testing.assert_array_equal(np.diff(starts[ph == 2])[:4], 1050)
    assert np.all(plan.element[starts[0::2]] == plan.element[starts[1::2]])  # same element, same cycle
    targets = [(30.0, 60 * KMH, -8.0, 0.1), (55.0, -25 * KMH, 13.0, 0.05)]
    rows = run(w, targets, np.arange(5) * D)
    assert rows.size == 2
    t_mid = plan.n_ticks * 1e-6 / 2
    for r, v, az, _ in targets:
        row = row_near(rows, r)
        assert row["range_m"] == pytest.approx(r + v * t_mid, abs=0.1)
        assert row["velocity_mps"] == pytest.approx(v, abs=0.3 * KMH)
        assert row["azimuth_deg"] == pytest.approx(az, abs=0.3)


def test_fig17_rising_and_falling_sections_as_the_two_phases():
    """FIG. 17: up ramp = phase 1, down ramp = phase 2 after a gap at the top that grows by dt
    per cycle; the down beat is found where the Eq. 1 velocity puts it."""
    w = seed_waveform(shape="triangle_gap", cycles=3)
    plan = w.tick_plan()
    g = plan.gate
    assert set(plan.ramp[g & (plan.phase == 1)]) == {1} and set(plan.ramp[g & (plan.phase == 2)]) == {-1}
    starts = np.flatnonzero(np.diff(np.concatenate(([0], g.astype(int)))) == 1)
    np.testing.assert_array_equal(np.diff(starts[plan.phase[starts] == 2])[:4], 1050)
    targets = [(30.0, 60 * KMH, -8.0, 0.1), (55.0, -25 * KMH, 13.0, 0.05)]
    rows = run(w, targets, np.arange(5) * D)
    assert rows.size == 2, rows
    t_mid = plan.n_ticks * 1e-6 / 2
    for r, v, az, _ in targets:
        row = row_near(rows, r)
        assert row["range_m"] == pytest.approx(r + v * t_mid, abs=0.15)
        assert row["velocity_mps"] == pytest.approx(v, abs=0.3 * KMH)
        assert row["azimuth_deg"] == pytest.approx(az, abs=0.3)
