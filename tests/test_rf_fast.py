"""The RF world's fast path against a plain evaluation of the documented model, and the
batch entry point against frame-by-frame synthesis.

The reference below is written from ``docs/simulation.md`` alone, as plainly as possible:
one Python loop over the whole timeline for the VCO state (``c_i = c_{i-1} e^{p dt} -
kappa dF_i`` at every step of the command, gaps included), and, per sample and target,
a loop over the segments inside ``[t - tau, t]`` summing the closed-form integral of
``f(u) = F_k + Re(c_k e^{p (u - t_k)})``, all in float64 and absolute time relative to
the first tick. It shares no code with ``mocks.rf.plan`` / ``mocks.rf.beat``. With an IF
filter, each tone is multiplied by the Butterworth response written from its poles,
``prod_k 1 / (j f / f_c - p_k)``, at ``f = f(t) - (1 - 2 v / c) f(t - tau)``.

Tolerances: the fast path's phase is exact to ~1e-10 cycles (float64), so with the
float64 path (16-bit ADC) a code is off the reference's rounding by no more than the
reference's own half LSB plus 1e-9 of full scale; with the float32 sines (12-bit ADC)
(and the IF filter's gain in float32, relative error ~1e-7)
the ADC input is within 2e-6 of full scale of the reference (docs: "Error bounds"), so
the code is within half an LSB + 2e-6 of the reference value, and it equals the
reference's code wherever the reference value is more than 2e-6 from a rounding edge.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from mocks.rf import ArrayGeometry, CwInterferer, IfFilter, PointTarget, RfWorld, TickTables, VcoModel

C = 299_792_458.0


def butterworth(order, cutoff_hz, f_hz):
    """``H(f)`` of the analog Butterworth low-pass from its poles on the unit circle."""
    k = np.arange(1, order + 1)
    poles = np.exp(1j * np.pi * (2 * k + order - 1) / (2 * order))
    return 1.0 / np.prod(1j * f_hz / cutoff_hz - poles)


def reference_frames(vco, targets, centres, frames, noise_rms, bits, seed, interferer=None,
                     if_filter=None):
    """Plain float64 evaluation of the documented model; ``frames`` = [(tables, t0), ...]."""
    p = vco.pole
    kappa = vco.step_coupling
    # The command as segments on one timeline: (start, F). Before frame 0 the VCO sat
    # settled at its first code; between frames it holds the last code.
    seg_t, seg_f = [-1.0], [vco.static_frequency(int(frames[0][0].dac_code[0]))]
    for tt, t0 in frames:
        for i, code in enumerate(tt.dac_code):
            seg_t.append(t0 + i * tt.tick_period_s)
            seg_f.append(vco.static_frequency(int(code)))
    seg_c = [0j]
    for k in range(1, len(seg_t)):
        seg_c.append(seg_c[-1] * np.exp(p * (seg_t[k] - seg_t[k - 1])) - kappa * (seg_f[k] - seg_f[k - 1]))
    seg_t = np.array(seg_t)

    def integral(a, b):  # integral_a^b f(u) du in cycles, a <= b
        k = int(np.searchsorted(seg_t, a, side="right")) - 1
        total = 0.0
        while True:
            lo = max(a, seg_t[k])
            hi = b if k + 1 == len(seg_t) else min(b, seg_t[k + 1])
            base = seg_t[k]
            total += seg_f[k] * (hi - lo) + (seg_c[k] * (np.exp(p * (hi - base)) - np.exp(p * (lo - base))) / p).real
            if k + 1 == len(seg_t) or seg_t[k + 1] >= b:
                return total
            k += 1

    def freq(u):  # f(u), Hz
        k = int(np.searchsorted(seg_t, u, side="right")) - 1
        return seg_f[k] + (seg_c[k] * np.exp(p * (u - seg_t[k]))).real

    out = []
    for n_frame, (tt, t0) in enumerate(frames):
        ticks = np.flatnonzero(tt.sample_mask)
        x = np.zeros(ticks.size, complex)
        for s, i in enumerate(ticks):
            t = t0 + i * tt.tick_period_s + tt.gate_delay_s
            for tgt in targets:
                tau = (2 * (tgt.range_m + tgt.velocity_mps * t)
                       - centres[tt.element[i]] * math.sin(math.radians(tgt.azimuth_deg))) / C
                gain = 1.0
                if if_filter is not None:
                    f_b = freq(t) - (1.0 - 2.0 * tgt.velocity_mps / C) * freq(t - tau)
                    gain = butterworth(if_filter.order, if_filter.cutoff_hz, f_b)
                x[s] += gain * tgt.amplitude * np.exp(2j * np.pi * math.fmod(integral(t - tau, t), 1.0))
        if interferer is not None:
            x += interferer.baseband(t0, ticks * tt.tick_period_s + tt.gate_delay_s)
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(n_frame,)))
        noise = rng.standard_normal((ticks.size, 2))
        scale = 2.0 ** (bits - 1)
        out.append(np.stack((x.real, x.imag), axis=-1) * scale + noise_rms * scale * noise)
    return out  # ADC input in LSB units, before rounding and clipping


def _tables(rng, n, tick, gate, n_elements):
    codes = np.cumsum(rng.integers(-4000, 4000, n)) % 65536  # big random steps: ringing
    return TickTables(tick, codes.astype(np.uint16), rng.integers(0, n_elements, n).astype(np.uint8),
                      rng.random(n) < 0.8, gate)


@pytest.mark.parametrize("filt", [None, (4, 1.1e6)], ids=["no_filter", "if_filter"])
@pytest.mark.parametrize("bits, tol_fs", [(16, 1e-9), (12, 2e-6)], ids=["float64", "float32"])
def test_fast_path_matches_a_plain_evaluation_of_the_documented_integral(bits, tol_fs, filt):
    rng = np.random.default_rng(42)
    vco = VcoModel(nonlinearity=0.2, natural_freq_hz=2.0e6, damping=0.3)  # 37 % overshoot
    tick, gate = 0.2e-6, 0.07e-6
    rx = np.array([0.0, 0.0, 0.0, 1.9e-3, 1.9e-3, 1.9e-3])
    tx = np.array([0.0, 3.1e-3, 7.0e-3, 0.0, 3.1e-3, 7.0e-3])  # TX switched too
    centres = rx + tx
    t_a, t_b = _tables(rng, 48, tick, gate, 6), _tables(rng, 560, tick, gate, 6)  # b: longer than the kept history
    # Window start exactly on a tick boundary mid-frame (slow path), 2 ticks back through
    # ringing into the previous frame, a fast mover, and one inside the sampled tick.
    r_edge = C * (gate + 3 * tick) / 2 - 30.0 * 0.5 * 48 * tick
    targets = [PointTarget(60.0, -40.0, 20.0, 0.3), PointTarget(9.0, 250.0, -35.0, 0.25),
               PointTarget(r_edge, 30.0, 0.0, 0.2), PointTarget(2.0, 3.0, 10.0, 0.1)]
    frames = [(t_a, 0.0), (t_a, 48 * tick), (t_b, 96 * tick + 3.3e-6), (t_a, 656 * tick + 3.3e-6)]
    intf = CwInterferer(offset_hz=321e3, amplitude=0.05, phase_rad=1.0)
    # The filter (fs = 5 MHz) acts on beat frequencies spread over +-MHz by the ringing.
    filt = None if filt is None else IfFilter(*filt)
    world = RfWorld(targets=targets, array=ArrayGeometry(rx, tx_positions_m=tx), vco=vco,
                    noise_rms=0.003, adc_bits=bits, seed=9, interferer=intf, if_filter=filt)
    got = [world.synthesize_frame(tt, t0) for tt, t0 in frames]
    ref = reference_frames(vco, targets, centres, frames, 0.003, bits, 9, intf, filt)
    shift = 2 ** (16 - bits)
    tol = tol_fs * 2.0 ** (bits - 1)  # in LSB
    for fr, x in zip(got, ref):
        q = fr.codes.astype(np.float64) / shift
        assert np.max(np.abs(q - x)) <= 0.5 + tol
        away = np.abs(np.abs(x - np.floor(x)) - 0.5) > tol  # not within tol of a rounding edge
        np.testing.assert_array_equal(q[away], np.rint(x[away]))


def _world(bits, seed=4, ideal=False, if_filter=None):
    targets = [PointTarget(8.0, 0.0, 0.0, 0.2), PointTarget(45.0, 3.0, -15.0, 0.05),
               PointTarget(90.0, -12.0, 5.0, 0.02), PointTarget(0.5, -20.0, 0.0, 0.1)]
    return RfWorld(targets=targets, array=ArrayGeometry(np.arange(4) * 1.96e-3),
                   vco=VcoModel(ideal=ideal), noise_rms=0.002, adc_bits=bits, seed=seed,
                   interferer=CwInterferer(offset_hz=-77e3, amplitude=0.01), if_filter=if_filter)


@pytest.mark.parametrize("bits, ideal, filt", [(12, False, None), (16, False, None), (12, True, None),
                                              (12, False, (4, 0.8e6)), (16, True, (2, 0.3e6))])
def test_a_batch_is_bit_identical_to_frame_by_frame_synthesis(bits, ideal, filt, monkeypatch):
    n, tick = 1000, 0.5e-6
    codes = (20000 + 37 * (np.arange(n) % 250)).astype(np.uint16)
    tt = TickTables(tick, codes, (np.arange(n) // 250 % 4).astype(np.uint8), np.arange(n) % 250 >= 3, 0.3e-6)
    # Back to back, a gap, a rounding-level overlap, and a target passing the radar
    # (0.5 m at -20 m/s: gone after 25 ms) so the slow path is in the batch too.
    d = n * tick
    t0s = [0.0, d, 2 * d, 3 * d + 1.7e-4, 4 * d + 1.7e-4 - 1e-19, 0.0245, 0.0245 + d, 0.0245 + 2 * d, 0.03]
    filt = None if filt is None else IfFilter(*filt)
    one = _world(bits, ideal=ideal, if_filter=filt)
    singles = [one.synthesize_frame(tt, t) for t in t0s]
    for split in ([9], [1, 3, 5], [4, 4, 1]):
        world = _world(bits, ideal=ideal, if_filter=filt)
        batch, i = [], 0
        for size in split:
            batch += world.synthesize_frames(tt, t0s[i:i + size])
            i += size
        assert world.frames_synthesized == len(t0s)
        for a, b in zip(singles, batch):
            np.testing.assert_array_equal(a.codes, b.codes)
            np.testing.assert_array_equal(a.iq, b.iq)
            assert a.clipped == b.clipped
    monkeypatch.setattr("mocks.rf.synth._BATCH_SAMPLES", 2500)  # a long batch goes in passes
    world = _world(bits, ideal=ideal, if_filter=filt)
    for a, b in zip(singles, world.synthesize_frames(tt, t0s)):
        np.testing.assert_array_equal(a.codes, b.codes)
    assert np.any(singles[0].codes != singles[1].codes)  # frames draw new noise


def test_a_bad_time_in_a_batch_refuses_the_whole_batch():
    from mocks.rf import RfModelError

    world = _world(12)
    tt = TickTables(1e-6, np.full(16, 100, np.uint16), np.zeros(16, np.uint8), np.ones(16, bool), 0.5e-6)
    with pytest.raises(RfModelError, match="precedes the end of the previous frame"):
        world.synthesize_frames(tt, [0.0, 16e-6, 20e-6])
    assert world.frames_synthesized == 0
    assert world.synthesize_frames(tt, []) == []
    closed = TickTables(1e-6, np.full(16, 100, np.uint16), np.zeros(16, np.uint8), np.zeros(16, bool), 0.5e-6)
    frames = world.synthesize_frames(closed, [0.0, 16e-6])  # gate never open: empty frames
    assert [f.codes.shape for f in frames] == [(0, 2), (0, 2)] and world.frames_synthesized == 2
