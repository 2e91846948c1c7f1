"""Tests of the simulated RF world (mocks.rf) against closed forms and independent methods.

Tolerances come from the ADC: with ``adc_bits=16`` and no noise, each of I and Q is off
by at most half an LSB, ``2**-16``, so the phase of a tone of amplitude ``A`` is off by at
most ``asin(sqrt(2) * 2**-16 / A)`` (4.3e-5 rad for A = 0.5) and a phase *difference* by
twice that: ``PHASE_TOL = 1e-4`` rad. Tests that read the unquantised beat signal use
tolerances set by float64 rounding (stated per test).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from mocks.rf import (ArrayGeometry, CwInterferer, PointTarget, RfModelError, RfWorld,
                      TickTables, VcoModel)

C = 299_792_458.0
PHASE_TOL = 1e-4  # rad, phase difference of two 16-bit samples of amplitude 0.5 (see above)
T_TICK = 1.0e-6


def tables(codes, *, elements=None, mask=None, tick=T_TICK, gate=0.5e-6) -> TickTables:
    codes = np.asarray(codes)
    n = codes.size
    return TickTables(
        tick_period_s=tick, dac_code=codes.astype(np.uint16),
        element=np.zeros(n, np.uint8) if elements is None else np.asarray(elements, np.uint8),
        sample_mask=np.ones(n, bool) if mask is None else np.asarray(mask, bool),
        gate_delay_s=gate)


def clean_world(targets, vco, positions=(0.0,), **kw) -> RfWorld:
    """No noise, 16-bit ADC: only the half-LSB quantisation remains."""
    kw.setdefault("noise_rms", 0.0)
    kw.setdefault("adc_bits", 16)
    return RfWorld(targets=targets, array=ArrayGeometry(np.array(positions, float)), vco=vco,
                   **kw)


def wrap(phi):
    return (np.asarray(phi) + np.pi) % (2 * np.pi) - np.pi


def zeta_wn(vco: VcoModel) -> tuple[float, float]:
    return vco.damping, 2 * math.pi * vco.natural_freq_hz


# -- VCO static curve ------------------------------------------------------------------
def test_static_curve_is_monotonic_nonlinear_and_spans_the_band():
    vco = VcoModel(nonlinearity=0.12)
    codes = np.arange(vco.max_code + 1)
    f = vco.static_frequency(codes)
    assert np.all(np.diff(f) > 0)
    assert f[0] == pytest.approx(76.0e9, rel=1e-15) and f[-1] == pytest.approx(77.0e9, rel=1e-15)
    chord = 76.0e9 + 1.0e9 * codes / vco.max_code
    # Peak departure from the chord = nonlinearity * span (at mid-code), within 1 ppm.
    assert np.max(f - chord) == pytest.approx(0.12 * 1.0e9, rel=1e-6)
    # The inverse recovers the code (model ground truth used by table builders).
    np.testing.assert_allclose(vco.code_for_frequency(f[::997]), codes[::997], atol=1e-6)

    ideal = VcoModel(ideal=True)
    np.testing.assert_allclose(ideal.static_frequency(codes), chord, rtol=1e-15, atol=0)


# -- VCO dynamics ----------------------------------------------------------------------
def test_step_overshoots_and_follows_the_second_order_closed_form():
    vco = VcoModel()
    zeta, wn = zeta_wn(vco)
    wd = wn * math.sqrt(1 - zeta ** 2)
    a, b = 20000, 40000
    traj = vco.play(np.array([a, b, b, b]), T_TICK)
    fa, fb = vco.static_frequency(a), vco.static_frequency(b)
    # Settled at the first code before the step (no ringing in tick 0).
    t0 = np.linspace(-2e-6, T_TICK, 50, endpoint=False)
    np.testing.assert_allclose(traj.frequency(t0), fa, rtol=0, atol=1e-3)
    # After the step at t = T: f = fb - (fb - fa) e^{-zeta wn t'} (cos wd t' + zeta wn/wd sin wd t').
    tp = np.linspace(0, 3 * T_TICK, 30001)
    ref = fb - (fb - fa) * np.exp(-zeta * wn * tp) * (
        np.cos(wd * tp) + zeta * wn / wd * np.sin(wd * tp))
    np.testing.assert_allclose(traj.frequency(T_TICK + tp), ref, rtol=0, atol=1e-3)  # Hz
    # Peak overshoot of an underdamped 2nd-order system: exp(-pi zeta / sqrt(1 - zeta^2)).
    overshoot = (traj.frequency(T_TICK + tp).max() - fb) / (fb - fa)
    assert overshoot == pytest.approx(math.exp(-math.pi * zeta / math.sqrt(1 - zeta ** 2)),
                                      rel=1e-6)
    assert overshoot > 0.15
    # Settles: beyond the settling time the error is within the stated envelope.
    ts = vco.settling_time_s(1e-4)
    late = np.abs(traj.frequency(T_TICK + ts + tp[tp < 2e-6]) - fb)
    assert late.max() <= 1e-4 * abs(fb - fa)


def test_trajectory_over_many_short_ticks_matches_a_numerical_ode_solution():
    """Ringing carries from tick to tick; compare with DOP853 on the defining ODE."""
    vco = VcoModel()
    zeta, wn = zeta_wn(vco)
    rng = np.random.default_rng(7)
    tick = 0.2e-6  # much shorter than the ~1 us settling time
    codes = rng.integers(0, vco.max_code, 25)
    traj = vco.play(codes, tick)
    f_cmd = vco.static_frequency(codes)
    # Units MHz (deviation from f_ref) and us keep the solver well scaled.
    f0 = vco.f_ref_hz
    w = wn * 1e-6
    y = np.array([(f_cmd[0] - f0) / 1e6, 0.0])
    for i, fc in enumerate((f_cmd - f0) / 1e6):
        t_eval = np.linspace(0, tick * 1e6, 9)

        def rhs(_t, s, fc=fc):
            return [s[1], w * w * (fc - s[0]) - 2 * zeta * w * s[1]]

        sol = solve_ivp(rhs, (0, tick * 1e6), y, method="DOP853", rtol=1e-12, atol=1e-12,
                        t_eval=t_eval)
        got = (traj.frequency(i * tick + t_eval * 1e-6) - f0) / 1e6
        np.testing.assert_allclose(got, sol.y[0], rtol=0, atol=1e-6)  # 1 Hz
        y = sol.y[:, -1]


def test_closed_form_phase_integral_matches_quadrature():
    vco = VcoModel()
    codes = np.array([1000, 60000, 5000, 30000, 30000, 45000, 2000, 2000])
    tick = 0.3e-6
    traj = vco.play(codes, tick)
    t_a, t_b = 0.13 * tick, 7.4 * tick
    edges = np.concatenate(([t_a], np.arange(1, 8) * tick, [t_b]))
    ref = sum(quad(lambda u: traj.frequency(np.array([u]))[0] - traj.f_ref_hz, lo, hi,
                   epsabs=1e-12, epsrel=1e-12)[0] for lo, hi in zip(edges[:-1], edges[1:]))
    got = traj.integral_cycles(np.array([t_b]))[0] - traj.integral_cycles(np.array([t_a]))[0]
    assert got == pytest.approx(ref, abs=1e-6)  # cycles


def test_sample_after_settling_sees_the_static_frequency():
    vco = VcoModel()
    zeta, wn = zeta_wn(vco)
    sigma = zeta * wn
    tick, step = 2.0e-6, 64
    codes = 10000 + step * np.arange(200)
    r = 30.0
    tau = 2 * r / C
    f_static = vco.static_frequency(codes)
    d_f = np.max(np.abs(np.diff(f_static)))
    world = clean_world([PointTarget(r, amplitude=0.5)], vco)
    traj = vco.play(codes, tick)
    gate_late = vco.settling_time_s(1e-4)
    # Bound on the frequency error in the window [g - tau, g] of each tick: the step's
    # envelope, with the residue of all earlier equal steps summed as a geometric series.
    res = 1 / (1 - math.exp(-sigma * tick))

    def phase_err(gate):
        tt = tables(codes, tick=tick, gate=gate)
        s = world.beat_signal(traj, tt, 0.0)
        return np.abs(wrap(np.angle(s) - 2 * np.pi * f_static * tau))

    f_err = np.abs(traj.frequency(np.arange(1, 200) * tick + gate_late) - f_static[1:])
    assert f_err.max() <= d_f * vco.step_envelope(gate_late) * res
    bound = 2 * np.pi * tau * d_f * vco.step_envelope(gate_late - tau) * res
    assert phase_err(gate_late)[1:].max() <= bound
    # Without the reception gate delay the phase is visibly off: the gate matters.
    assert phase_err(0.05e-6)[1:].max() > 100 * bound


# -- beat phase: range, velocity, azimuth ----------------------------------------------
@pytest.mark.parametrize("gate", [0.5e-6, 0.1e-6], ids=["window-in-tick", "window-reaches-back"])
def test_stationary_target_stepped_sweep_phase_slope(gate):
    vco = VcoModel(ideal=True)
    r, step = 37.5, 40  # tau = 0.25 us
    codes = 5000 + step * np.arange(256)
    d_f = 1.0e9 * step / vco.max_code
    fr = clean_world([PointTarget(r, azimuth_deg=12.0, amplitude=0.5)], vco).synthesize_frame(
        tables(codes, gate=gate), 0.0)
    slope = wrap(np.diff(np.angle(fr.iq)))
    # With tau > gate the first sample's window reaches back before the frame, where the
    # VCO sat at the first code (not one step lower), so its step is skipped.
    first = 0 if gate > 2 * r / C else 1
    np.testing.assert_allclose(slope[first:], wrap(4 * np.pi * r * d_f / C), rtol=0,
                               atol=PHASE_TOL)


def test_delay_window_spanning_several_ticks_and_the_time_before_the_frame():
    """Ideal stepped sweep, tau = 3.3 ticks: exact piecewise integral as reference."""
    vco = VcoModel(ideal=True)
    tick, gate, r = 0.1e-6, 0.05e-6, 49.5
    tau = 2 * r / C
    codes = 3000 + 500 * np.arange(40)
    f_k = vco.static_frequency(codes)
    f0, d_f = f_k[0], f_k[1] - f_k[0]
    world = clean_world([PointTarget(r, amplitude=0.5)], vco)
    tt = tables(codes, tick=tick, gate=gate)
    got = np.angle(world.beat_signal(vco.play(codes, tick), tt, 0.0))

    def dev(u):  # integral_0^u (f - f0): f = f0 before the frame, f0 + k d_f in tick k
        k = np.floor(u / tick)
        return np.where(u < 0, 0.0, d_f * (tick * k * (k - 1) / 2 + k * (u - k * tick)))

    t = np.arange(40) * tick + gate
    ref = 2 * np.pi * (np.mod(f0 * tau, 1.0) + dev(t) - dev(t - tau))
    np.testing.assert_allclose(wrap(got - ref), 0.0, atol=1e-7)  # float64 rounding only


def test_delay_window_reaching_back_through_ringing_ticks_matches_quadrature():
    """Non-ideal VCO, random codes, tau = 2.3 ticks: beat phase = quadrature of f(u)."""
    vco = VcoModel()
    tick, gate, r = 0.2e-6, 0.07e-6, 70.0
    tau = 2 * r / C
    codes = np.random.default_rng(1).integers(0, vco.max_code, 12)
    traj = vco.play(codes, tick)
    tt = tables(codes, tick=tick, gate=gate)
    got = np.angle(clean_world([PointTarget(r, amplitude=0.5)], vco).beat_signal(traj, tt, 0.0))

    def f_dev(u):
        return traj.frequency(np.array([u]))[0] - traj.f_ref_hz

    ref = []
    for t in np.arange(12) * tick + gate:  # integrate tick by tick: f' jumps at tick starts
        cuts = [k * tick for k in range(-3, 13) if t - tau < k * tick < t]
        edges = [t - tau, *cuts, t]
        ref.append(traj.f_ref_hz * tau + sum(quad(f_dev, a, b, epsabs=1e-11)[0]
                                             for a, b in zip(edges[:-1], edges[1:])))
    ref = 2 * np.pi * np.mod(np.array(ref), 1.0)
    np.testing.assert_allclose(wrap(got - ref), 0.0, atol=1e-6)  # rad


def test_moving_target_phase_advance_at_fixed_frequency():
    vco = VcoModel()  # non-ideal but settled: a held code means a constant frequency
    code, r0, v = 33000, 20.0, 15.0
    f = vco.static_frequency(code)
    mask = np.arange(512) % 8 == 0
    dt, t0 = 8 * T_TICK, 0.25
    fr = clean_world([PointTarget(r0, velocity_mps=v, amplitude=0.5)], vco).synthesize_frame(
        tables(np.full(512, code), mask=mask), t0)
    adv = wrap(np.diff(np.angle(fr.iq)))
    np.testing.assert_allclose(adv, 4 * np.pi * f * v * dt / C, rtol=0, atol=PHASE_TOL)
    # Absolute phase 2 pi f tau(t) with R(t) = R0 + v t, t absolute (receding -> advancing).
    t = t0 + np.flatnonzero(mask) * T_TICK + 0.5e-6
    ref = 2 * np.pi * np.mod(f * 2 * (r0 + v * t) / C, 1.0)
    np.testing.assert_allclose(wrap(np.angle(fr.iq) - ref), 0.0, atol=PHASE_TOL / 2)


def test_element_phase_from_azimuth_with_unequal_spacing():
    vco = VcoModel()
    pos = np.array([-1.0e-3, 0.9e-3, 4.1e-3, 6.0e-3])
    theta = 20.0
    code = 12345
    f = vco.static_frequency(code)
    n = 64
    fr = clean_world([PointTarget(25.0, azimuth_deg=theta, amplitude=0.5)], vco,
                     positions=pos).synthesize_frame(
        tables(np.full(n, code), elements=np.arange(n) % 4), 0.0)
    s = fr.iq.reshape(-1, 4)
    got = wrap(np.angle(s[:, 1:] / s[:, :1]))
    ref = wrap(-2 * np.pi * f * (pos[1:] - pos[0]) * math.sin(math.radians(theta)) / C)
    np.testing.assert_allclose(got, np.broadcast_to(ref, got.shape), rtol=0, atol=PHASE_TOL)


def test_tx_position_shifts_all_element_phases_equally():
    vco = VcoModel()
    code, theta, d = 40000, -30.0, 2.5e-3
    f = vco.static_frequency(code)
    tgt = [PointTarget(25.0, azimuth_deg=theta, amplitude=0.5)]
    tt = tables(np.full(8, code), elements=np.arange(8) % 2)
    base = RfWorld(targets=tgt, array=ArrayGeometry(np.array([0.0, 2e-3])), vco=vco,
                   noise_rms=0.0, adc_bits=16).synthesize_frame(tt, 0.0)
    moved = RfWorld(targets=tgt, array=ArrayGeometry(np.array([0.0, 2e-3]), tx_position_m=d),
                    vco=vco, noise_rms=0.0, adc_bits=16).synthesize_frame(tt, 0.0)
    ref = -2 * np.pi * f * d * math.sin(math.radians(theta)) / C
    np.testing.assert_allclose(wrap(np.angle(moved.iq / base.iq) - ref), 0.0, atol=PHASE_TOL)


# -- VCO state across frames -------------------------------------------------------------
@pytest.mark.parametrize("gap_ticks", [0, 5])
def test_vco_state_carries_over_between_frames(gap_ticks):
    """Two frames back to back (or with a gap) = one long frame with the gap held."""
    vco = VcoModel()
    rng = np.random.default_rng(3)
    tick = 0.25e-6  # ringing outlasts a tick, so the carried state matters
    a, b = rng.integers(0, vco.max_code, 60), rng.integers(0, vco.max_code, 60)
    tgt = [PointTarget(60.0, velocity_mps=-7.0, amplitude=0.5)]  # tau = 1.6 ticks
    w2 = clean_world(tgt, vco)
    part_a = w2.synthesize_frame(tables(a, tick=tick, gate=0.1e-6), 0.0)
    part_b = w2.synthesize_frame(tables(b, tick=tick, gate=0.1e-6), (60 + gap_ticks) * tick)
    hold = np.full(gap_ticks, a[-1])
    mask = np.concatenate((np.ones(60, bool), np.zeros(gap_ticks, bool), np.ones(60, bool)))
    whole = clean_world(tgt, vco).synthesize_frame(
        tables(np.concatenate((a, hold, b)), mask=mask, tick=tick, gate=0.1e-6), 0.0)
    joined = np.concatenate((part_a.iq, part_b.iq))
    # Same physics; only float rounding differs, so at most one LSB (2**-15) apart.
    assert np.max(np.abs(joined.real - whole.iq.real)) <= 2.0 ** -15
    assert np.max(np.abs(joined.imag - whole.iq.imag)) <= 2.0 ** -15


def test_frames_out_of_order_are_refused():
    world = clean_world([PointTarget(10.0)], VcoModel())
    tt = tables(np.full(16, 100))
    world.synthesize_frame(tt, 1.0)
    with pytest.raises(RfModelError, match="precedes the end of the previous frame"):
        world.synthesize_frame(tt, 1.0)


# -- noise, interferer, ADC --------------------------------------------------------------
def test_noise_rms_is_per_component_and_white():
    n, rms = 1 << 16, 0.01
    world = clean_world([], VcoModel(), noise_rms=rms, seed=11)
    iq = world.synthesize_frame(tables(np.zeros(n, int)), 0.0).iq.astype(np.complex128)
    # Std of a std estimate is rms / sqrt(2 n) = 0.28 %; allow 2 % (> 7 sigma).
    assert np.std(iq.real) == pytest.approx(rms, rel=0.02)
    assert np.std(iq.imag) == pytest.approx(rms, rel=0.02)
    assert abs(np.mean(iq.real)) < 5 * rms / math.sqrt(n)
    assert abs(np.corrcoef(iq.real, iq.imag)[0, 1]) < 5 / math.sqrt(n)
    lag1 = np.mean(iq[1:] * np.conj(iq[:-1])) / np.mean(np.abs(iq) ** 2)
    assert abs(lag1) < 5 / math.sqrt(n)


def test_cw_interferer_is_added_phase_continuously():
    intf = CwInterferer(offset_hz=123.0e3, amplitude=0.2, phase_rad=0.3)
    world = clean_world([], VcoModel(), interferer=intf)
    t0 = 0.37
    fr = world.synthesize_frame(tables(np.zeros(300, int)), t0)
    t = t0 + np.arange(300) * T_TICK + 0.5e-6
    ref = 0.2 * np.exp(1j * (2 * np.pi * 123.0e3 * t + 0.3))
    assert np.max(np.abs(fr.iq - ref)) <= math.sqrt(2) * 2.0 ** -16 + 1e-9


@pytest.mark.parametrize("bits", [8, 12, 16])
def test_quantisation_step_and_ci16_codes(bits):
    vco = VcoModel()
    code, r, amp = 30000, 17.0, 0.6
    f = vco.static_frequency(code)
    fr = clean_world([PointTarget(r, amplitude=amp)], vco, adc_bits=bits).synthesize_frame(
        tables(np.full(200, code), mask=np.arange(200) % 3 == 0), 0.0)
    assert fr.codes.dtype == np.int16 and fr.codes.shape == (fr.iq.size, 2)
    assert fr.iq.dtype == np.complex64 and not fr.clipped
    assert np.all(fr.codes % (1 << (16 - bits)) == 0)  # left-aligned
    np.testing.assert_array_equal(fr.iq.real, fr.codes[:, 0] / 32768.0)
    ref = amp * np.exp(2j * np.pi * f * 2 * r / C)  # constant frequency, stationary
    lsb = 2.0 ** (1 - bits)
    assert np.max(np.abs(fr.iq.real - ref.real)) <= lsb / 2 + 1e-9
    assert np.max(np.abs(fr.iq.imag - ref.imag)) <= lsb / 2 + 1e-9


def test_clipping_saturates_at_full_scale_and_sets_the_flag():
    vco = VcoModel()
    codes = 20000 + 50 * np.arange(400)
    loud = clean_world([PointTarget(23.0, amplitude=1.3)], vco, adc_bits=12)
    fr = loud.synthesize_frame(tables(codes), 0.0)
    assert fr.clipped
    top = (2 ** 11 - 1) << 4
    assert fr.codes.max() == top and fr.codes.min() == -32768
    assert np.all(np.abs(fr.iq.real) <= 1.0) and np.all(np.abs(fr.iq.imag) <= 1.0)
    quiet = clean_world([PointTarget(23.0, amplitude=0.9)], vco, adc_bits=12)
    assert not quiet.synthesize_frame(tables(codes), 0.0).clipped


def test_same_seed_is_bit_identical_and_frames_draw_new_noise():
    rms = 0.02

    def run(seed, targets):
        w = RfWorld(targets=targets, array=ArrayGeometry(np.array([0.0, 2e-3])),
                    vco=VcoModel(), noise_rms=rms, adc_bits=12, seed=seed)
        tt = tables(np.full(4096, 2222), elements=np.arange(4096) % 2)
        return [w.synthesize_frame(tt, k * 5e-3) for k in range(2)]

    moving = [PointTarget(40.0, 3.0, 5.0, 0.3)]
    a, b, other = run(5, moving), run(5, moving), run(6, moving)
    for fa, fb in zip(a, b):
        np.testing.assert_array_equal(fa.codes, fb.codes)
        np.testing.assert_array_equal(fa.iq, fb.iq)
    assert not np.array_equal(a[0].codes, other[0].codes)
    # A stationary target at a held code looks the same in both frames, so the difference
    # of the frames is noise only: independent draws give sqrt(2) * rms (10 % allowed,
    # the estimate's spread is 1.1 %); a repeated draw would give 0.
    f0, f1 = run(5, [PointTarget(40.0, 0.0, 5.0, 0.3)])
    diff = (f1.iq - f0.iq).astype(np.complex128)
    assert np.std(diff.real) == pytest.approx(math.sqrt(2) * rms, rel=0.1)
    assert np.std(diff.imag) == pytest.approx(math.sqrt(2) * rms, rel=0.1)


# -- frequency counter ---------------------------------------------------------------------
def test_counter_reading_within_one_count_and_unbiased():
    vco = VcoModel(counter_prescaler=4096)
    rng = np.random.default_rng(2024)
    code, gate = 41234, 1.0e-3
    f = vco.static_frequency(code)
    res = 4096 / gate  # Hz per count
    reads = np.array([vco.counter_reading(code, gate, rng) for _ in range(2000)])
    assert np.all(np.abs(reads - f) < res)
    counts = reads / res
    np.testing.assert_allclose(counts, np.round(counts), rtol=0, atol=1e-6)
    assert len(np.unique(counts)) == 2  # floor and ceil of f T / N both occur
    # Each reading is f + e with |e| < res and sd(e) <= res / 2: the mean is unbiased.
    assert abs(reads.mean() - f) < 4 * (res / 2) / math.sqrt(reads.size)


# -- errors ----------------------------------------------------------------------------------
@pytest.mark.parametrize("make, match", [
    (lambda: TickTables(1e-6, np.zeros(4, np.uint16), np.zeros(4, np.uint8),
                        np.ones(4, bool), 1e-6), "gate_delay_s"),
    (lambda: TickTables(1e-6, np.zeros(4, np.uint16), np.zeros(3, np.uint8),
                        np.ones(4, bool), 0.0), "element has shape"),
    (lambda: VcoModel(nonlinearity=0.3), "nonlinearity"),
    (lambda: VcoModel(damping=1.0), "damping"),
    (lambda: PointTarget(-1.0), "range_m"),
    (lambda: clean_world([PointTarget(10.0)], VcoModel()).synthesize_frame(
        tables(np.zeros(4), elements=np.ones(4)), 0.0), "element 1 out of range"),
    (lambda: clean_world([PointTarget(20e3)], VcoModel()).synthesize_frame(
        tables(np.zeros(4)), 0.0), "two-way delay"),
])
def test_bad_inputs_raise_typed_errors_naming_the_value(make, match):
    with pytest.raises(RfModelError, match=match):
        make()


def test_a_target_passing_the_radar_stops_echoing_instead_of_failing():
    # 1 m away, approaching at 100 m/s: it reaches the radar 10 ms into the frame.
    vco = VcoModel(ideal=True)
    world = clean_world([PointTarget(1.0, velocity_mps=-100.0, amplitude=0.5)], vco)
    t = tables(np.full(20000, 30000), tick=1e-6, gate=0.5e-6)
    iq = world.synthesize_frame(t, 0.0).iq
    crossing = int(1.0 / 100.0 / 1e-6)  # sample index where the range reaches 0
    assert np.all(np.abs(iq[: crossing - 10]) > 0.4)
    assert np.all(iq[crossing + 10 :] == 0)


# ---------------------------------------------------------------- cases found by mutation testing
def test_settling_time_is_the_closed_form_of_the_second_order_envelope():
    # |step error| <= exp(-zeta w_n t) / sqrt(1 - zeta^2): below rel_tol after
    # t = ln(1 / (rel_tol sqrt(1 - zeta^2))) / (zeta w_n).
    zeta, f_n = 0.45, 3.0e6
    vco = VcoModel(damping=zeta, natural_freq_hz=f_n)
    expected = math.log(1.0 / (1e-3 * math.sqrt(1 - zeta**2))) / (zeta * 2 * math.pi * f_n)
    assert vco.settling_time_s(1e-3) == pytest.approx(expected, rel=1e-12)
    assert VcoModel(ideal=True).settling_time_s(1e-3) == 0.0


@pytest.mark.parametrize("damping", [0.0, -0.5, 1.0])
def test_a_vco_that_is_not_underdamped_is_refused(damping):
    with pytest.raises(RfModelError, match="damping"):
        VcoModel(damping=damping)


@pytest.mark.parametrize("code", [-1, 65536, 70000])
def test_dac_codes_outside_the_dac_are_refused_naming_the_code(code):
    with pytest.raises(RfModelError, match=rf"DAC code {code} outside 0..65535"):
        VcoModel().static_frequency(np.array([0, code, 5]))


def test_adc_resolution_beyond_the_wire_format_is_refused():
    from mocks.rf import quantize_ci16

    with pytest.raises(RfModelError, match="bits=17"):
        quantize_ci16(np.zeros(4, complex), 17)


def test_tick_tables_need_a_one_dimensional_code_table():
    for bad in (np.uint16(3), np.zeros((2, 2), np.uint16), np.zeros(0, np.uint16)):
        with pytest.raises(RfModelError, match="TickTables.dac_code must be non-empty 1-D"):
            TickTables(1e-6, bad, np.zeros(np.size(bad), np.uint8), np.ones(np.size(bad), bool), 0.5e-6)
