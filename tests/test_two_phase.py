"""The two_phase kind (US 7,928,897 B2): schedule (claims 1-2, 10, FIG. 2) and processing
(range, Eq. 1 velocity, Eq. 12 true azimuth) on frames of the mock RF world."""
from __future__ import annotations

import numpy as np
import pytest

from hil.errors import ConfigError
from hil.methods.two_phase import TwoPhaseSwitched
from two_phase_world import KMH, LAM, run, seed_waveform

D = 1.46 * LAM
POS5 = np.arange(5) * D


def switch_ticks(plan):
    """Ticks where a modulated section starts: the first settle tick after an ungated stretch."""
    gated = plan.gate.astype(int)
    starts = np.flatnonzero(np.diff(np.concatenate(([0], gated))) == 1)
    return starts - 4  # settle_ticks = 4 before the first gated tick of a section


def test_schedule_two_phases_fixed_pattern_intervals_t1_t2():
    w = seed_waveform(cycles=2)
    plan = w.tick_plan()
    starts = switch_ticks(plan)
    assert starts.size == 2 * 2 * 5  # 2 phases x 2 cycles x 5 elements
    np.testing.assert_array_equal(np.diff(starts[:10]), 1000)  # T1 = 1 ms at 1 MHz
    np.testing.assert_array_equal(np.diff(starts[10:]), 1050)  # T2 = T1 + dt
    assert starts[10] == 10 * 1000
    # element switched at the section start, same pattern in both phases
    np.testing.assert_array_equal(plan.element[starts], np.tile(np.arange(5), 4))
    assert np.all(plan.element[starts[1:] - 1] != plan.element[starts[1:]])
    g = plan.gate
    assert set(plan.phase[g][:5120]) == {1} and set(plan.phase[g][5120:]) == {2}
    # each section: 256 up then 256 down samples, then unmodulated (gated off at f_start)
    sec = slice(starts[0], starts[1])
    ramp = plan.ramp[sec][plan.gate[sec]]
    np.testing.assert_array_equal(ramp, np.repeat([1, -1], 256))
    f = plan.freq_hz[sec][plan.gate[sec]]
    assert np.all(np.diff(f[:256]) > 0) and np.all(np.diff(f[256:]) < 0)
    assert f.max() - 76.35e9 == pytest.approx(300e6)
    assert np.all(plan.freq_hz[sec][~plan.gate[sec]] == 76.35e9)
    chirps = plan.chirp[g]
    assert np.unique(chirps).size == 2 * 20 and np.all(np.diff(chirps) >= 0)


def test_unequal_slots_switch_at_intervals_in_the_spacing_proportions():
    w = seed_waveform(slots=[0, 2, 4, 7, 10])
    starts = switch_ticks(w.tick_plan())
    np.testing.assert_array_equal(np.diff(starts[:5]), np.array([2, 2, 3, 3]) * 1000)
    np.testing.assert_array_equal(np.diff(starts[5:]), np.array([2, 2, 3, 3]) * 1050)
    assert starts[5] == 11 * 1000  # a cycle is (slots[-1] + 1) T1


def test_section_must_fit_the_interval():
    with pytest.raises(ConfigError, match="waveform.interval_ticks.*must fit"):
        seed_waveform(interval_ticks=500)


def test_registered_as_a_method():
    from hil.methods import method_of

    assert method_of("two_phase").waveform is TwoPhaseSwitched


# scenes: (range m, velocity m/s, azimuth deg, amplitude); azimuth -20..20, velocities -40..100 km/h
SCENES = {
    "fig6": [(20.0, 30 * KMH, 5.0, 0.1)],
    "edges": [(60.0, -38 * KMH, -19.0, 0.1), (8.0, 97 * KMH, 19.0, 0.05)],
    "three": [(15.0, 0.0, 0.0, 0.1), (33.0, -20 * KMH, 12.0, 0.05), (75.0, 60 * KMH, -8.0, 0.08)],
}


def moved(r, v):
    """Range at the frame's centre (the processing reports the mean of the ramps' ranges)."""
    return r + v * 10.25e-3 / 2


@pytest.mark.parametrize("spectrum", ["capon", "beamformer"])
@pytest.mark.parametrize("scene", SCENES)
def test_range_velocity_true_azimuth_on_rf_world_frames(scene, spectrum):
    targets = SCENES[scene]
    rows = run(seed_waveform(spectrum=spectrum), targets, POS5)
    assert rows.size == len(targets), rows
    for r, v, az, _ in sorted(targets):
        row = rows[np.argmin(np.abs(rows["range_m"] - r))]
        assert row["range_m"] == pytest.approx(moved(r, v), abs=0.1)
        assert row["velocity_mps"] == pytest.approx(v, abs=0.3 * KMH)
        assert row["azimuth_deg"] == pytest.approx(az, abs=0.3)


def test_reported_azimuth_is_the_true_one_not_theta1():
    """At 30 km/h the phase-1 apparent direction is -5 deg (FIG. 6); the row says +5 deg."""
    from hil.methods import processing_plan
    from two_phase_world import frames

    sched, iq = frames(seed_waveform(), SCENES["fig6"], POS5)
    plan = processing_plan(sched, min_range_m=2.0)
    rows = plan.process(iq[0], 0)
    assert rows["azimuth_deg"][0] == pytest.approx(5.0, abs=0.2)
    spec = plan.last_spectra[0]
    theta1 = np.degrees(np.arcsin(spec["sine"][np.argmax(spec["phase1"])]))
    theta2 = np.degrees(np.arcsin(spec["sine"][np.argmax(spec["phase2"])]))
    assert theta1 == pytest.approx(-5.0, abs=0.6) and theta2 == pytest.approx(-13.5, abs=0.6)


def test_targets_whose_up_beats_merge_are_found_on_the_down_ramps():
    """50.2 m at +85 km/h and 54.1 m at -30 km/h: range-Doppler coupling puts both up beats
    near 53.5 m (one detection, the weaker target's apparent directions too close to the
    stronger's), but their down beats are 7 m apart; the down-ramp pass finds the second."""
    targets = [(50.21, 85.3 * KMH, 13.0, 0.053), (54.13, -29.9 * KMH, -4.6, 0.1)]
    rows = run(seed_waveform(cycles=6), targets, POS5)
    assert rows.size == 2, rows
    for r, v, az, _ in targets:
        row = rows[np.argmin(np.abs(rows["range_m"] - (r + v * 61.5e-3 / 2)))]
        assert row["range_m"] == pytest.approx(r + v * 61.5e-3 / 2, abs=0.15)
        assert row["velocity_mps"] == pytest.approx(v, abs=0.3 * KMH)
        assert row["azimuth_deg"] == pytest.approx(az, abs=0.3)
