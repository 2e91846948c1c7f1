"""Variable dt with tracking (US 7,928,897 B2, claims 4 and 12): once tracked, the largest
preloaded dt within Eq. 9's second form; the velocity and azimuth errors shrink with it."""
from __future__ import annotations

import numpy as np
import pytest

from hil.errors import ConfigError
from hil.methods.two_phase_variable import VariableDeltaT
from hil.schedule import compile_schedule
from mocks.rf import TickTables
from two_phase_world import D_SEED, KMH, make_world, seed_waveform

TARGETS = [(25.0, 40 * KMH, 6.0, 0.05), (70.0, -20 * KMH, -12.0, 0.05)]


def play(deltas, frames, *, noise=0.03):
    world, vf = make_world(TARGETS, np.arange(5) * D_SEED, noise_rms=noise, seed=3)
    scheds = [compile_schedule(seed_waveform(cycles=4, delta_ticks=dt), vf_table=vf, sample_rate_hz=1e6,
                               gate_delay_s=0.6e-6) for dt in deltas]
    ctl = VariableDeltaT(scheds, min_range_m=2.0)
    t0, log = 0.0, []
    for k in range(frames):
        s = scheds[ctl.current]
        t_mid = t0 + s.t_s.mean()
        choice = ctl.process(world.synthesize_frame(
            TickTables(s.tick_period_s, s.dac_code, s.element, s.sample_mask, s.gate_delay_s), t0).iq, k, t_mid)
        t0 += s.frame_duration_s
        errs = []
        for r0, v0, az0, _ in TARGETS:
            row = choice.rows[np.argmin(np.abs(choice.rows["range_m"] - (r0 + v0 * t_mid)))]
            errs.append((row["velocity_mps"] - v0, row["azimuth_deg"] - az0))
        log.append((choice.delta_t_s, np.array(errs)))
    return ctl, log


def test_tracked_targets_get_the_large_dt_and_its_accuracy():
    ctl, tracked = play((50, 250, 1000), 8)
    _, fixed = play((50,), 8)
    dts = [round(dt * 1e6) for dt, _ in tracked]  # us
    assert dts[:2] == [50, 50] and set(dts[2:]) == {1000}  # confirmed after 2 frames (2 of 3)
    # limit: lambda / (2 x 15 m/s^2 x 60 ms) = 2.2 ms, so 1 ms is admissible
    assert ctl.dt_limit_s(60e-3) == pytest.approx(ctl.wavelength_m / (2 * 15 * 60e-3))
    big = np.concatenate([e for dt, e in tracked if round(dt * 1e6) == 1000])
    base = np.concatenate([e for _, e in fixed])
    assert np.all(np.abs(big[:, 0]) < 0.05)  # no candidate ambiguity: they are 1.96 m/s apart
    rms = lambda a: float(np.sqrt(np.mean(a ** 2)))  # noqa: E731
    assert rms(big[:, 0]) < rms(base[:, 0]) / 8  # dt 20 times larger (expected gain 20)
    assert rms(big[:, 1]) < rms(base[:, 1]) / 5  # true azimuth (expected gain ~13)


def test_detection_without_a_track_is_ambiguous_and_brings_back_the_base_dt():
    ctl, log = play((50, 1000), 3)
    assert ctl.current == 1
    ctl.tracker.reset()  # as if the targets were new: no velocity window at dt = 1 ms
    world, vf = make_world(TARGETS, np.arange(5) * D_SEED, noise_rms=0.03, seed=4)
    s = ctl.plans[1].schedule
    iq = world.synthesize_frame(TickTables(s.tick_period_s, s.dac_code, s.element, s.sample_mask,
                                           s.gate_delay_s), 0.0).iq
    choice = ctl.process(iq, 3, 10.0)
    assert choice.schedule_index == 1 and np.isnan(choice.rows["velocity_mps"]).all()
    assert ctl.current == 0


def test_first_schedule_must_cover_the_velocity_range():
    world, vf = make_world([], [0.0])
    s = compile_schedule(seed_waveform(delta_ticks=60), vf_table=vf, sample_rate_hz=1e6, gate_delay_s=0.6e-6)
    with pytest.raises(ConfigError, match="Eq. 9"):
        VariableDeltaT([s])


def test_ambiguous_pairing_narrows_dt_then_tracking_widens_it():
    """5th embodiment: two equal-level targets in one range cell (FIG. 13 geometry): at the
    base dt level and shape cannot pair the peaks (the cell reports no velocity and is
    flagged), the next frame uses the next shorter dt; once both are confirmed tracks the
    largest dt measures both."""
    targets = [(30.0, 20 * KMH, 17.0, 0.07), (30.545, -10 * KMH, -17.2, 0.07)]
    world, vf = make_world(targets, np.arange(5) * D_SEED, noise_rms=0.003, seed=3)
    scheds = [compile_schedule(seed_waveform(cycles=4, delta_ticks=dt), vf_table=vf, sample_rate_hz=1e6,
                               gate_delay_s=0.6e-6) for dt in (12, 25, 50, 1000)]
    ctl = VariableDeltaT(scheds, base=2, min_range_m=2.0)
    t0, used, last = 0.0, [], None
    for k in range(7):
        s = scheds[ctl.current]
        t_mid = t0 + s.t_s.mean()
        choice = ctl.process(world.synthesize_frame(
            TickTables(s.tick_period_s, s.dac_code, s.element, s.sample_mask, s.gate_delay_s), t0).iq, k, t_mid)
        t0 += s.frame_duration_s
        used.append(round(choice.delta_t_s * 1e6))
        if k == 0:
            assert ctl.plans[2].last_ambiguous
            # the up-ramp cell claims no velocity; the down ramps' separate beats and the
            # joint fit of the merged up beats (two_phase_close) measure both, or nothing
            for row in choice.rows[np.isfinite(choice.rows["velocity_mps"])]:
                assert min(abs(row["velocity_mps"] - t[1]) for t in targets) < 0.1, row
        last = (choice.rows, t_mid)
    assert used[0] == 50 and used[1] == 25 and used[-1] == 1000
    rows, t_mid = last
    assert rows.size == 2
    for r, v, az, _ in targets:
        row = rows[np.argmin(np.abs(rows["azimuth_deg"] - az))]
        assert row["velocity_mps"] == pytest.approx(v, abs=0.05)
        assert row["azimuth_deg"] == pytest.approx(az, abs=0.2)


def test_the_tables_share_one_wrap_memory():
    """Review 8, 4.3: each table's plan kept its own previous frame (with variable dt that
    is the last frame played with that table, possibly seconds old). The tables differ in
    dt only, so "the previous frame" must be the frame before, whichever table played it:
    a row remembered through one table's plan is seen by the next table's."""
    _, vf = make_world(TARGETS, np.arange(5) * D_SEED, noise_rms=0.03, seed=3)
    scheds = [compile_schedule(seed_waveform(cycles=4, delta_ticks=dt), vf_table=vf, sample_rate_hz=1e6,
                               gate_delay_s=0.6e-6) for dt in (50, 100)]
    ctl = VariableDeltaT(scheds, min_range_m=2.0)
    first, second = ctl.plans[0].wrap, ctl.plans[1].wrap
    first.resolve([(25.0, 11.0, 19.9, -30.0)], 0)
    # the frame after, through the other table's plan: the row taken from the shared memory
    # keeps its history (two frames), where a memory of its own would have started afresh
    second.resolve([(25.5, 11.0, 19.9, -30.0)], 1)
    assert [k for *_, k in first._prev] == [2]
