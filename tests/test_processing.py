"""Range FFT, CFAR detection and sub-bin interpolation on synthesized frames.

The I/Q is synthesized here from the closed form of docs/conventions.md for a static
point target, ``s = A exp(j 2 pi f tau)``, ``tau = 2 R / c``, with ``f`` the schedule's
commanded per-sample frequency (so the V-f table's DAC quantisation is in the signal),
plus seeded circular complex Gaussian noise. Nothing of the processing is mocked.

SNR below is the per-chirp range-profile SNR at the peak: ``A^2`` over the noise power
per bin, ``sigma^2 * sum(w^2) / sum(w)^2 = 1.5 sigma^2 / N`` for a periodic Hann window.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pytest
from scipy.signal.windows import hann

from hil.constants import C
from hil.errors import ConfigError
from hil.processing import TARGET_DTYPE, ProcessingPlan, RangePlan, ca_cfar_alpha, os_cfar_alpha
from hil.schedule import FmcwSawtooth, SteppedSweep, TickPlan, compile_schedule
from hil.vf_table import VfTable

CODES = np.linspace(0, 65535, 33).round()
U = CODES / 65535
VF = VfTable(CODES, 76e9 + 1e9 * (U + 0.12 * U * (1 - U)))  # nonlinear VCO, 76-77 GHz

FMCW = FmcwSawtooth(76.2e9, 300e6, 256, 16, flyback_ticks=4)
FMCW_BIN = C / (2 * 300e6)
STEPPED = SteppedSweep(76.3e9, 4e6, 64, sweeps=8, settle_ticks=1)
STEPPED_BIN = C / (2 * 64 * 4e6)
CASES = {"fmcw": (FMCW, FMCW_BIN, 256), "stepped": (STEPPED, STEPPED_BIN, 64)}


def schedule_of(waveform):
    return compile_schedule(waveform, vf_table=VF, sample_rate_hz=1e6, gate_delay_s=0.6e-6)


SCHEDULES = {name: schedule_of(w) for name, (w, _, _) in CASES.items()}


def synthesize(schedule, targets, noise_sigma, rng):
    """Closed-form beat samples of static point targets [(range_m, amplitude), ...] + noise."""
    iq = np.zeros(schedule.n_samples, dtype=np.complex128)
    for range_m, amplitude in targets:
        tau = 2.0 * range_m / C
        iq += amplitude * np.exp(2j * np.pi * schedule.freq_hz * tau)
    re, im = rng.standard_normal((2, schedule.n_samples))
    noise = (re + 1j * im) * noise_sigma / np.sqrt(2.0)
    return (iq + noise).astype(np.complex64)


def sigma_for(snr_db, amplitude, n):
    """Noise sigma giving the per-chirp profile SNR ``snr_db`` (see module docstring)."""
    return amplitude * np.sqrt(n / (1.5 * 10 ** (snr_db / 10)))


@pytest.mark.parametrize("case", CASES)
def test_range_axis_from_labels(case):
    _, bin_m, n = CASES[case]
    plan = RangePlan(SCHEDULES[case])
    assert plan.mode == case and (plan.n_chirps, plan.samples_per_chirp) == ((16, 256) if case == "fmcw" else (8, n))
    assert plan.bin_m == pytest.approx(bin_m, rel=1e-4)  # the fit sees the DAC-quantised frequencies
    padded = RangePlan(SCHEDULES[case], n_fft=4 * n)
    assert padded.bin_m == pytest.approx(bin_m / 4, rel=1e-4)
    if case == "fmcw":  # R = f_beat c / (2 S) with S = B / (N T)
        np.testing.assert_allclose(plan.beat_hz * C / (2 * 300e6 / 256e-6), plan.range_m, rtol=1e-4)


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("zero_pad", [1, 2])
def test_sub_bin_range_and_power_at_high_snr(case, zero_pad):
    """Window-aware interpolation: plain log-parabola would be off by up to 0.016 bin and
    uncorrected scalloping by up to 1.42 dB, both beyond these tolerances."""
    _, bin_m, n = CASES[case]
    schedule = SCHEDULES[case]
    plan = ProcessingPlan(schedule, n_fft=zero_pad * n)
    rng = np.random.default_rng(7)
    amplitude = 0.1
    sigma = sigma_for(50.0, amplitude, n)
    for offset in (0.0, 0.12, 0.25, 0.37, 0.5, 0.81):
        range_m = (23 + offset) * bin_m
        out = plan.process(synthesize(schedule, [(range_m, amplitude)], sigma, rng), frame_index=5)
        assert out.dtype == TARGET_DTYPE and out.size == 1, out
        assert abs(out["range_m"][0] - range_m) < 0.01 * plan.range_plan.bin_m
        assert abs(out["power_db"][0] - 20 * np.log10(amplitude)) < 0.1
        assert out["frame"][0] == 5 and np.isnan(out["velocity_mps"][0]) and np.isnan(out["azimuth_deg"][0])


@pytest.mark.parametrize("case", CASES)
def test_range_within_005_bin_and_power_within_05_db_at_30_db_snr(case):
    _, bin_m, n = CASES[case]
    schedule = SCHEDULES[case]
    plan = ProcessingPlan(schedule)
    rng = np.random.default_rng(11)
    amplitude = 0.05
    sigma = sigma_for(30.0, amplitude, n)
    for range_m in rng.uniform(5 * bin_m, (n - 5) * bin_m, size=12):
        out = plan.process(synthesize(schedule, [(range_m, amplitude)], sigma, rng), 0)
        assert out.size == 1, out
        assert abs(out["range_m"][0] - range_m) < 0.05 * bin_m
        assert abs(out["power_db"][0] - 20 * np.log10(amplitude)) < 0.5


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("separation, second_amplitude", [(3.0, 0.1), (3.4, 0.05), (5.5, 0.025)])
def test_two_targets_three_or_more_bins_apart_both_found(case, separation, second_amplitude):
    _, bin_m, n = CASES[case]
    schedule = SCHEDULES[case]
    truth = np.array([17.3, 17.3 + separation]) * bin_m
    rng = np.random.default_rng(3)
    iq = synthesize(schedule, [(truth[0], 0.1), (truth[1], second_amplitude)], sigma_for(40.0, 0.1, n), rng)
    out = ProcessingPlan(schedule).process(iq, 1)
    assert out.size == 2, out
    assert np.all(np.abs(out["range_m"] - truth) < 0.1 * bin_m)
    assert np.all(np.abs(out["power_db"] - 20 * np.log10([0.1, second_amplitude])) < 0.5)


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("cfar", ["os", "ca"])
def test_pure_noise_false_alarms_within_cfar_bound(case, cfar):
    """Raw CFAR exceedances match pfa; reported detections stay below the bound."""
    schedule = SCHEDULES[case]
    trials, pfa = 150, 1e-2
    loose = ProcessingPlan(schedule, pfa=pfa, cfar=cfar)
    default = ProcessingPlan(schedule, cfar=cfar)  # pfa = 1e-6
    rng = np.random.default_rng(2024)
    exceed = detections = default_detections = 0
    for frame in range(trials):
        iq = synthesize(schedule, [], 0.05, rng)
        detections += loose.process(iq, frame).size
        profile = loose.last_profile
        exceed += int(np.count_nonzero(profile.power > profile.threshold))
        default_detections += default.process(iq, frame).size
    cells = trials * loose.range_plan.n_fft
    expected = cells * pfa
    assert 0.7 * expected < exceed < 1.4 * expected  # two-sided: the threshold is calibrated
    assert detections <= expected + 5 * np.sqrt(expected)
    # Default pfa: expected cells * 1e-6 << 1; three or more would have probability < 1e-4.
    assert default_detections <= 2


def test_cfar_alpha_matches_single_look_closed_forms():
    for n_train in (4, 16, 32):
        for pfa in (1e-2, 1e-6):
            assert ca_cfar_alpha(pfa, n_train) == pytest.approx(n_train * (pfa ** (-1 / n_train) - 1), rel=1e-9)
            rank = 3 * n_train // 4
            alpha = os_cfar_alpha(pfa, n_train, rank)
            closed = np.prod([(n_train - i) / (n_train - i + alpha) for i in range(rank)])
            assert closed == pytest.approx(pfa, rel=1e-6)
    assert ca_cfar_alpha(1e-6, 16, 16) < ca_cfar_alpha(1e-6, 16, 1)  # integration lowers the threshold
    assert os_cfar_alpha(1e-6, 16, 12, 16) < os_cfar_alpha(1e-6, 16, 12, 1)


def test_zero_padded_sidelobes_are_not_reported():
    schedule = SCHEDULES["fmcw"]
    iq = synthesize(schedule, [(20.3, 0.5)], sigma_for(60.0, 0.5, 256), np.random.default_rng(0))
    out = ProcessingPlan(schedule, n_fft=1024).process(iq, 0)
    assert out.size == 1 and abs(out["range_m"][0] - 20.3) < 0.01 * FMCW_BIN
    assert abs(out["power_db"][0] - 20 * np.log10(0.5)) < 0.1
    # Without the sidelobe check the resolved Hann sidelobes (about -31 dB) are detected.
    assert ProcessingPlan(schedule, n_fft=1024, sidelobe_margin_db=None).process(iq, 0).size > 1


class BitReversedSweep(SteppedSweep):
    """Test-only waveform kind: the steps of each sweep transmitted in bit-reversed order
    (US 8,232,914, seventh embodiment), built on the public extension point."""

    kind: ClassVar[str] = "test_bit_reversed"

    def tick_plan(self) -> TickPlan:
        plan = super().tick_plan()
        bits = int(np.log2(self.steps))
        slots = np.arange(self.steps)
        order = np.array([int(format(m, f"0{bits}b")[::-1], 2) for m in slots])
        per_step = self.settle_ticks + 1
        freq = plan.freq_hz.reshape(self.sweeps, self.steps, per_step)[:, order, :].ravel()
        return TickPlan(freq_hz=freq, element=plan.element, gate=plan.gate, phase=plan.phase,
                        chirp=plan.chirp, ramp=plan.ramp, index_in_chirp=plan.index_in_chirp)


def test_permuted_step_order_is_rearranged_by_the_labels():
    ordered, permuted = STEPPED, BitReversedSweep(76.3e9, 4e6, 64, sweeps=8, settle_ticks=1)
    s_perm = schedule_of(permuted)
    assert not np.all(np.diff(s_perm.freq_hz[:64]) > 0)  # really transmitted out of order
    rng = np.random.default_rng(5)
    truth = [(12.34, 0.1), (20.0, 0.05)]
    found = [ProcessingPlan(s).process(synthesize(s, truth, 0.01, rng), 0)
             for s in (schedule_of(ordered), s_perm)]
    for out in found:
        np.testing.assert_allclose(out["range_m"], [r for r, _ in truth], atol=0.05 * STEPPED_BIN)


def test_element_cycling_integrates_all_chirps():
    schedule = schedule_of(FmcwSawtooth(76.2e9, 300e6, 256, 16, elements=(0, 1, 2, 3)))
    plan = ProcessingPlan(schedule)
    np.testing.assert_array_equal(plan.range_plan.chirp_element, np.arange(16) % 4)
    out = plan.process(synthesize(schedule, [(30.0, 0.1)], 0.01, np.random.default_rng(9)), 2)
    assert out.size == 1 and abs(out["range_m"][0] - 30.0) < 0.01 * FMCW_BIN


def test_last_profile_and_range_limits():
    schedule = SCHEDULES["fmcw"]
    iq = synthesize(schedule, [(10.0, 0.1), (40.0, 0.1)], 0.01, np.random.default_rng(1))
    plan = ProcessingPlan(schedule, max_range_m=25.0)
    out = plan.process(iq, 4)
    assert out.size == 1 and abs(out["range_m"][0] - 10.0) < 0.01 * FMCW_BIN
    profile = plan.last_profile
    assert profile.frame == 4 and profile.spectrum.shape == (16, 256) and profile.spectrum.dtype == np.complex64
    k = int(np.argmax(profile.power))
    assert profile.range_m[k] == pytest.approx(10.0, abs=FMCW_BIN)
    assert profile.power_db[k] > profile.threshold_db[k]
    strongest = ProcessingPlan(schedule, max_targets=1).process(iq, 0)
    assert strongest.size == 1


def test_frame_of_wrong_length_is_refused():
    plan = ProcessingPlan(SCHEDULES["stepped"])
    with pytest.raises(ConfigError, match="512 samples"):
        plan.process(np.zeros(511, dtype=np.complex64), 0)
    with pytest.raises(ConfigError, match="n_fft"):
        RangePlan(SCHEDULES["stepped"], n_fft=32)


def reference_spectrum(schedule, iq, n_fft):
    """Float64 reference of the range FFT: samples grouped by chirp, ordered by time (FMCW)
    or frequency (stepped), periodic Hann, numpy FFT divided by the window sum."""
    key = schedule.index_in_chirp if np.all(schedule.ramp == 1) else schedule.freq_hz
    order = np.lexsort((key, schedule.chirp))
    x = iq.astype(np.complex128)[order].reshape(np.unique(schedule.chirp).size, -1)
    w = hann(x.shape[1], sym=False)
    return np.fft.fft(x * (w / w.sum()), n=n_fft, axis=-1)


def reference_threshold(plan, power):
    """Straightforward float64 CFAR threshold: the plan's cells by np.roll, mean or sorted rank."""
    cfar = plan.detector.cfar
    cells = np.stack([np.roll(power, -offset) for offset in cfar.offsets], axis=-1)  # power[k + offset]
    statistic = cells.mean(axis=-1) if cfar.rank is None else np.sort(cells, axis=-1)[:, cfar.rank - 1]
    return cfar.alpha * statistic


def reference_peak(schedule, iq, near_bin, n_fft):
    """Float64 peak of the chirp-integrated power spectrum, found on the windowed DTFT itself.

    ``P(nu) = mean_chirps |sum_n w_n x_n exp(-j 2 pi nu n / n_fft)|^2 / (sum w)^2`` is
    evaluated directly at continuous ``nu`` (in FFT bins) and maximised within one bin of
    ``near_bin`` (bounded Brent search to 1e-9 bin). No interpolation table and no
    scalloping correction of the implementation is used: at its maximum the DTFT has no
    scalloping loss. Returns ``(nu, 10 log10 P(nu))``.
    """
    from scipy.optimize import minimize_scalar

    key = schedule.index_in_chirp if np.all(schedule.ramp == 1) else schedule.freq_hz
    order = np.lexsort((key, schedule.chirp))
    x = iq.astype(np.complex128)[order].reshape(np.unique(schedule.chirp).size, -1)
    n = x.shape[1]
    w = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(n) / n)  # periodic Hann, written out
    xw = x * (w / w.sum())

    def power(nu: float) -> float:
        return float(np.mean(np.abs(xw @ np.exp(-2j * np.pi * nu * np.arange(n) / n_fft)) ** 2))

    best = minimize_scalar(lambda nu: -power(nu), bounds=(near_bin - 1, near_bin + 1), method="bounded",
                           options={"xatol": 1e-9})
    return best.x, 10 * np.log10(power(best.x))


REFERENCE_SCHEDULES = {**SCHEDULES, "bit_reversed": schedule_of(BitReversedSweep(76.3e9, 4e6, 64, sweeps=8,
                                                                                settle_ticks=1))}


@pytest.mark.parametrize("case", REFERENCE_SCHEDULES)
@pytest.mark.parametrize("zero_pad", [1, 2])
@pytest.mark.parametrize("cfar", ["os", "ca"])
def test_single_precision_plan_matches_float64_reference(case, zero_pad, cfar):
    """The single-precision plan (gather, window, FFT, integration, screened CFAR, peak
    interpolation) against float64 references written here, on a reused plan (its buffers
    hold the previous frame): the spectrum (numpy FFT, bound: complex64 rounding, ~1e-7 of
    its peak), the CFAR threshold, and each target's range and level against the maximum
    of the windowed DTFT evaluated directly (no table of the implementation)."""
    schedule = REFERENCE_SCHEDULES[case]
    n = 256 if case == "fmcw" else 64
    bin_m = FMCW_BIN if case == "fmcw" else STEPPED_BIN
    plan = ProcessingPlan(schedule, n_fft=zero_pad * n, cfar=cfar)
    rng = np.random.default_rng(17)
    truth = [(17.3 * bin_m, 0.1), (22.8 * bin_m, 0.025), (40.6 * bin_m, 0.05)]
    sigma = sigma_for(40.0, 0.1, n)
    plan.process(synthesize(schedule, [(31.7 * bin_m, 0.3)], sigma, rng), 0)
    iq = synthesize(schedule, truth, sigma, rng)
    out = plan.process(iq, 1)
    spectrum = reference_spectrum(schedule, iq, zero_pad * n)
    power = np.mean(np.abs(spectrum) ** 2, axis=0)
    profile = plan.last_profile
    np.testing.assert_allclose(profile.spectrum, spectrum, rtol=0, atol=1e-6 * np.abs(spectrum).max())
    np.testing.assert_allclose(profile.power, power, rtol=1e-5, atol=1e-7 * power.max())
    np.testing.assert_allclose(profile.threshold, reference_threshold(plan, power), rtol=1e-5)
    # Detections: exactly the scene's targets (CA's training cells mask the weak one).
    nearest = [int(np.argmin([abs(r["range_m"] - t) for t, _ in truth])) for r in out]
    assert len(set(nearest)) == out.size and set(nearest) >= ({0, 1, 2} if cfar == "os" else {0, 2}), out
    for row, j in zip(out, nearest):
        assert abs(row["range_m"] - truth[j][0]) < 0.05 * bin_m
        k = row["range_m"] / plan.range_plan.bin_m
        nu, level_db = reference_peak(schedule, iq, round(k), plan.range_plan.n_fft)
        # Isolated targets: the interpolated peak is the DTFT's to 1e-3 bin and 5e-3 dB.
        # The weak one, 5.5 bins from a 12 dB stronger one, sees that one's sidelobe bend
        # the three bins the estimator uses: 1e-2 bin and 5e-2 dB (measured up to 8.5e-3
        # bin and 3.4e-2 dB on these seeds).
        tol_bin, tol_db = (1e-3, 5e-3) if truth[j][1] >= 0.05 else (1e-2, 5e-2)
        assert abs(k - nu) < tol_bin and abs(row["power_db"] - level_db) < tol_db, (case, k, nu, row, level_db)


@pytest.mark.parametrize("cfar", ["os", "ca"])
@pytest.mark.parametrize("zero_pad", [1, 4])
def test_cfar_shortcuts_equal_the_full_threshold(cfar, zero_pad):
    """threshold_at is the full threshold at the asked cells, floor never exceeds it, and
    peaks() (screened by floor) reports what detect() does."""
    schedule = SCHEDULES["fmcw"]
    plan = ProcessingPlan(schedule, n_fft=256 * zero_pad, cfar=cfar, pfa=1e-2)
    cfar_, detector = plan.detector.cfar, plan.detector
    rng = np.random.default_rng(4)
    for trial in range(20):
        targets = [(rng.uniform(5, 120), 10 ** rng.uniform(-2.5, -1)) for _ in range(trial % 4)]
        plan.process(synthesize(schedule, targets, 0.02, rng), trial)
        power = plan.last_profile.power
        full = cfar_.threshold(power)
        bins = rng.choice(power.size, size=17, replace=False)
        np.testing.assert_array_equal(cfar_.threshold_at(power, bins), full[bins])
        assert cfar_.floor(power) <= full.min()
        found, threshold = detector.detect(power)
        np.testing.assert_array_equal(threshold, full)
        for fast, slow in zip(detector.peaks(power), found):
            np.testing.assert_array_equal(fast, slow)
    assert cfar_.floor(np.full(power.size, np.nan)) == -np.inf


@pytest.mark.parametrize("cfar", ["os", "ca"])
def test_stacked_cfar_screen_equals_the_profile_by_profile_one(cfar):
    """peaks_many (one screen over a stack, as two_phase uses for both ramp directions)
    reports for every row exactly what peaks() reports for it alone; floors() is floor()
    per row, a NaN row included."""
    schedule = SCHEDULES["fmcw"]
    plan = ProcessingPlan(schedule, n_fft=512, cfar=cfar, pfa=1e-2)
    detector = plan.detector
    rng = np.random.default_rng(5)
    powers = []
    for trial in range(12):
        targets = [(rng.uniform(5, 120), 10 ** rng.uniform(-2.5, -1)) for _ in range(trial % 4)]
        plan.process(synthesize(schedule, targets, 0.02, rng), trial)
        powers.append(plan.last_profile.power)
    powers.append(np.full(powers[0].size, np.nan))
    stack = np.stack(powers)
    many = detector.peaks_many(stack)
    assert len(many) == stack.shape[0] and sum(d.bin.size for d in many) > 12
    for row, found in zip(stack, many):
        for fast, slow in zip(found, detector.peaks(row)):
            np.testing.assert_array_equal(fast, slow)
    np.testing.assert_array_equal(detector.cfar.floors(stack), [detector.cfar.floor(p) for p in stack])


def test_spectrum_into_a_buffer_equals_the_allocating_paths():
    for case in ("stepped", "fmcw"):
        schedule = SCHEDULES[case] if case == "fmcw" else REFERENCE_SCHEDULES["bit_reversed"]  # in order / permuted
        plan = RangePlan(schedule, n_fft=2 * RangePlan(schedule).samples_per_chirp)
        iq = synthesize(schedule, [(12.0, 0.1)], 0.01, np.random.default_rng(8))
        buffer = np.full((plan.n_chirps, plan.n_fft), np.nan, dtype=np.complex64)  # zero padding rewritten
        assert plan.spectrum(iq, out=buffer) is buffer
        np.testing.assert_array_equal(buffer, plan.spectrum(iq))
        np.testing.assert_array_equal(buffer, plan.spectrum(np.stack([iq, iq]))[1])
    with pytest.raises(ConfigError, match="C-contiguous complex64"):
        plan.spectrum(iq, out=np.zeros((plan.n_chirps, plan.n_fft), dtype=np.complex128))


def test_results_survive_the_next_frame():
    """Target rows and the profile's power/threshold are the frame's own; only the
    spectrum is the plan's buffer (documented)."""
    schedule = SCHEDULES["fmcw"]
    plan = ProcessingPlan(schedule)
    rng = np.random.default_rng(6)
    first = plan.process(synthesize(schedule, [(10.0, 0.1)], 0.01, rng), 0)
    kept, profile = first.copy(), plan.last_profile
    power = profile.power.copy()
    plan.process(synthesize(schedule, [(40.0, 0.2), (60.0, 0.1)], 0.01, rng), 1)
    assert first.tobytes() == kept.tobytes()
    np.testing.assert_array_equal(profile.power, power)
    np.testing.assert_array_equal(profile.threshold, plan.detector.cfar.threshold(power))  # deferred, own power
    assert profile.spectrum is plan.last_profile.spectrum


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.int16, np.bool_, object])
def test_real_or_non_numeric_iq_is_refused_at_both_entry_points(dtype):
    from hil.errors import InputError

    schedule = SCHEDULES["fmcw"]
    plan = ProcessingPlan(schedule)
    real = np.ones(schedule.n_samples, dtype=dtype)
    with pytest.raises(InputError, match=rf"frame 3: iq has dtype {np.dtype(dtype)}; expected complex"):
        plan.process(real, 3)
    with pytest.raises(InputError, match="expected complex I/Q"):
        plan.range_plan.spectrum(real)
    with pytest.raises(InputError, match="expected complex I/Q"):
        plan.range_plan.spectrum(np.ones((2, schedule.n_samples), dtype=dtype))


def test_iq_of_the_wrong_shape_is_refused_naming_the_shape():
    from hil.errors import InputError

    schedule = SCHEDULES["fmcw"]
    plan = ProcessingPlan(schedule)
    n = schedule.n_samples
    for bad in (np.zeros((2, n), np.complex64), np.zeros(n + 1, np.complex64), np.complex64(1)):
        with pytest.raises(InputError, match=r"iq has shape"):
            plan.process(bad, 0)
    with pytest.raises(InputError, match=rf"iq has shape \(3, {n - 1}\); the schedule has {n} samples"):
        plan.range_plan.spectrum(np.zeros((3, n - 1), np.complex64))
    # complex128 is accepted and gives the complex64 result.
    rng = np.random.default_rng(5)
    iq = synthesize(schedule, [(20.3 * FMCW_BIN, 0.1)], 1e-3, rng)
    wide, narrow = plan.process(iq.astype(np.complex128), 0), plan.process(iq, 0)
    assert wide.size == narrow.size == 1 and wide.tobytes() == narrow.tobytes()  # NaN fields: compare bytes


# ---------------------------------------------------------------- cases found by mutation testing
@pytest.mark.parametrize("method", ["wrong", "OS", "", "zz"])
def test_an_unknown_cfar_method_is_refused(method):
    with pytest.raises(ConfigError, match=rf"cfar = {method!r} must be 'os' or 'ca'"):
        ProcessingPlan(SCHEDULES["stepped"], cfar=method)


def test_a_cfar_window_wider_than_half_the_profile_names_its_reach():
    # 64 bins: guard 2 + 1 + 15 x 2 = 33 bins each side, more than 32.
    with pytest.raises(ConfigError, match=r"reach 33 bins each side, more than half the 64-bin profile"):
        ProcessingPlan(SCHEDULES["stepped"], guard_cells=2, train_cells=16, train_spacing=2)


def test_a_target_in_the_last_bin_of_a_circular_profile_is_found():
    # A stepped sweep's range axis wraps: 62.8 bins of 64 is a real range, its peak bin 63.
    schedule = SCHEDULES["stepped"]
    plan = ProcessingPlan(schedule)
    rng = np.random.default_rng(21)
    out = plan.process(synthesize(schedule, [(62.8 * STEPPED_BIN, 0.1)], sigma_for(40.0, 0.1, 64), rng), 0)
    assert out.size == 1 and abs(out["range_m"][0] - 62.8 * STEPPED_BIN) < 0.01 * STEPPED_BIN, out


def test_a_zero_dimensional_iq_is_refused_by_the_spectrum():
    from hil.errors import InputError

    with pytest.raises(InputError, match=r"iq has shape \(\); the schedule has 512 samples"):
        ProcessingPlan(SCHEDULES["stepped"]).range_plan.spectrum(np.complex64(1))


@pytest.mark.parametrize("gap_bins", [5, 8])
def test_a_peak_is_taken_as_a_sidelobe_exactly_within_the_6_db_margin(gap_bins):
    """The rule of the sidelobe screen, at its boundary: a weaker peak whose power is below
    a stronger peak's sidelobe envelope (the window kernel's, at their distance) plus the
    margin (6 dB by default) is not reported; 0.15 dB either side of the margin decides."""
    schedule = SCHEDULES["fmcw"]
    plan = ProcessingPlan(schedule)
    plan.process(synthesize(schedule, [(20.0 * FMCW_BIN, 0.5)], 1e-6, np.random.default_rng(1)), 0)
    base = plan.last_profile.power.astype(np.float64)
    # The strong peak's leak at the gap: the window's sidelobe envelope plus the spurs of the
    # schedule's DAC-quantised frequency grid (A 2 pi tau G[gap], hil.processing.spurs).
    from hil.constants import C
    from hil.processing.spurs import grid_spur_spectrum

    rp = plan.range_plan
    g = grid_spur_spectrum(rp.processing_freq_hz, rp.window, rp.n_fft, spread=max(1, int(round(rp.zero_pad))))
    spur = g[gap_bins] * 2 * np.pi * (2 * 20 * rp.bin_m / C)
    envelope = (plan.range_plan.kernel.sidelobe_envelope(gap_bins) ** 2 + spur**2) * base[20]
    k = 20 + gap_bins
    for above_db, reported in ((5.85, False), (6.15, True)):
        power = base.copy()
        power[k] = envelope * 10 ** (above_db / 10)
        power[k - 1] = power[k + 1] = 0.3 * power[k]  # a symmetric local maximum: no sub-bin offset
        found = plan.detector.peaks(power).range_m / FMCW_BIN
        assert np.min(np.abs(found - 20)) < 0.01 and (np.min(np.abs(found - k)) < 0.01) == reported, (above_db, found)


def test_target_rows_carry_what_a_method_measures_and_nan_for_the_rest():
    from hil.processing import make_targets

    full = make_targets(4, [10.0, 20.0], [-3.0, -9.0], velocity_mps=[1.5, -2.0], azimuth_deg=[12.0, -7.0])
    assert full.dtype == TARGET_DTYPE and list(full["frame"]) == [4, 4]
    assert list(full["velocity_mps"]) == [1.5, -2.0] and list(full["azimuth_deg"]) == [12.0, -7.0]
    assert list(full["range_m"]) == [10.0, 20.0] and list(full["power_db"]) == [-3.0, -9.0]
    bare = make_targets(5, [30.0], [-1.0])
    assert np.isnan(bare["velocity_mps"]).all() and np.isnan(bare["azimuth_deg"]).all()


def test_profile_levels_in_db_are_ten_log10_of_the_powers():
    plan = ProcessingPlan(SCHEDULES["stepped"])
    plan.process(synthesize(SCHEDULES["stepped"], [(12.4 * STEPPED_BIN, 0.2)], 1e-3, np.random.default_rng(8)), 0)
    profile = plan.last_profile
    np.testing.assert_allclose(10 ** (profile.power_db / 10), profile.power, rtol=1e-12)
    np.testing.assert_allclose(10 ** (profile.threshold_db / 10), profile.threshold, rtol=1e-12)
