"""Helpers for the two-phase tests: a schedule and frames from the mock RF world directly.

The schedule is compiled with the V-f table the mock VCO really has (its static curve on
a fine code grid, as a counter calibration would measure it), and the frames come from
:class:`mocks.rf.RfWorld` (exact delay phase with the element positions, moving targets,
VCO step response, noise, 12-bit ADC). Nothing of the processing is replaced.
"""
from __future__ import annotations

import numpy as np

from hil.constants import C
from hil.methods import processing_plan
from hil.schedule import compile_schedule, waveform_from_dict
from hil.vf_table import VfTable
from mocks.rf import ArrayGeometry, PointTarget, RfWorld, TickTables, VcoModel

LAM = C / 76.5e9
KMH = 1 / 3.6
D_SEED = 1.46 * LAM
SAMPLE_RATE = 1e6
GATE = 0.6e-6


def seed_waveform(**overrides):
    """The seed's parameters: 5 RX elements, d = 1.46 lambda, T1 = 1 ms, T2 = 1.05 ms."""
    d = dict(kind="two_phase", f_start_hz=76.35e9, bandwidth_hz=300e6, samples_per_ramp=256,
             interval_ticks=1000, delta_ticks=50, element_spacing_m=1.46 * LAM)
    d.update(overrides)
    return waveform_from_dict(d)


def make_world(targets, positions, *, noise_rms=1e-3, seed=1, ideal_vco=False, tx_positions=None):
    vco = VcoModel(ideal=ideal_vco)
    geometry = ArrayGeometry(np.asarray(positions, float), tx_positions_m=tx_positions)
    world = RfWorld(targets=[PointTarget(*t) for t in targets], array=geometry,
                    vco=vco, noise_rms=noise_rms, adc_bits=12, seed=seed)
    codes = np.linspace(0, vco.max_code, 257).round()
    vf = VfTable(codes, vco.static_frequency(codes))
    return world, vf


def frames(waveform, targets, positions, *, n_frames=1, **world_kw):
    """(schedule, [iq of each frame]) for point targets [(range, velocity, azimuth, amplitude)]."""
    world, vf = make_world(targets, positions, **world_kw)
    sched = compile_schedule(waveform, vf_table=vf, sample_rate_hz=SAMPLE_RATE, gate_delay_s=GATE)
    tables = TickTables(tick_period_s=sched.tick_period_s, dac_code=sched.dac_code, element=sched.element,
                        sample_mask=sched.sample_mask, gate_delay_s=sched.gate_delay_s)
    out = [world.synthesize_frame(tables, k * tables.duration_s).iq for k in range(n_frames)]
    return sched, out


def run(waveform, targets, positions, **kw):
    """Target rows of one frame of the scene."""
    sched, iq = frames(waveform, targets, positions, **kw)
    return processing_plan(sched, min_range_m=2.0).process(iq[0], 0)
