"""ADC data rate and link capacities (hil.config.rates) against hand-worked figures."""
from __future__ import annotations

import pytest

from benchutil import FMCW_BENCH

from hil.config import load_config
from hil.config.rates import adc_data_rate, link_capacity


def test_the_fmcw_bench_rate_is_4_bytes_per_sample_over_one_frame():
    cfg = load_config(str(FMCW_BENCH))  # the FMCW bench that was the built-in default
    plan = cfg.waveform.tick_plan()
    rate = adc_data_rate(samples_per_frame=int(plan.gate.sum()), ticks_per_frame=plan.n_ticks,
                         sample_rate_hz=cfg.timing.sample_rate_hz, frame_interval_s=0.0)
    # 128 chirps x 256 samples every 128 x 260 ticks at 1 MHz: 4 x 32768 / 33.28 ms.
    assert rate.bytes_per_s == pytest.approx(4 * 32768 / 33.28e-3, rel=1e-12)
    assert rate.bytes_per_s < link_capacity("usb", mock=True).bytes_per_s  # why the default loads
    assert rate.bytes_per_s > link_capacity("can", mock=True).bytes_per_s  # why ADC on CAN is refused
    paced = adc_data_rate(samples_per_frame=32768, ticks_per_frame=33280, sample_rate_hz=1e6, frame_interval_s=0.1)
    assert paced.bytes_per_s == pytest.approx(4 * 32768 / 0.1) and "bench.frame_interval_s" in paced.how


@pytest.mark.parametrize("url, expected", [
    ("serial:///dev/ttyACM0", 92_160.0),                        # 921600 baud / 10 bit times
    ("serial:///dev/ttyUSB0?baud=115200", 11_520.0),
    ("usb://1209:4d03", 13 * 512 * 8000),                       # 53.248 MB/s
    ("can://socketcan/can0?tx=0x610&rx=0x611", 7 * 1e6 / 111),  # classic, 1 Mbit/s default
    ("can://socketcan/can0?tx=0x610&rx=0x611&bitrate=500000", 7 * 500e3 / 111),
    ("can://socketcan/can0?tx=0x610&rx=0x611&ext=1&bitrate=500000", 7 * 500e3 / 131),
    ("can://socketcan/can0?tx=0x610&rx=0x611&fd=1", 63 / (29 / 1e6 + 548 / 8e6)),
    ("can://socketcan/can0?tx=0x610&rx=0x611&fd=1&bitrate=500000", 63 / (29 / 5e5 + 548 / 8e6)),
])
def test_hardware_link_capacities_are_the_nominal_figures(url, expected):
    assert link_capacity(url, mock=False).bytes_per_s == pytest.approx(expected, rel=1e-12)


def test_config_show_states_the_adc_link_capacity_next_to_its_rate(capsys):
    from hil import derived
    from hil.cli import main

    # The built-in default runs its mock boards in their own process: every board on loopback TCP.
    cfg = load_config()
    assert derived.adc_link_capacity(cfg).bytes_per_s == link_capacity("tcp", mock=True).bytes_per_s
    # A hardware serial link carries baud / 10 bytes/s (8N1).
    hw = load_config(str(FMCW_BENCH), overrides=['bench.mode="hardware"', 'links.modulator="serial:///dev/ttyACM0"',
                                                  'links.switch="can://socketcan/can0?tx=0x610&rx=0x611"',
                                                  'links.adc="serial:///dev/ttyACM1?baud=3000000"',
                                                  "bench.allow_overflow=true"])
    assert derived.adc_link_capacity(hw).bytes_per_s == pytest.approx(3_000_000 / 10)
    assert main(["config", "show"]) == 0
    out = capsys.readouterr().out
    assert "ADC link capacity" in out and "ADC sample data (tcp link)" in out
