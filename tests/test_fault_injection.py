"""Seeded faults on every link (``[mock.faults.<board>]``): every corrupted frame is detected
and counted, no intact frame is lost, and no damaged frame is ever taken as valid."""
from __future__ import annotations

import numpy as np
import pytest

from benchutil import config_with
from hil.bench import Bench
from hil.constants import C
from hil.recording import open_recording

TARGET = {"range_m": 18.0, "velocity_mps": 0.0, "azimuth_deg": 10.0, "amplitude": 0.2}
MIX = {"bit_error_rate": 1e-6, "drop_prob": 0.02, "duplicate_prob": 0.02, "reorder_prob": 0.02,
       "garbage_prob": 0.02}
FOLLOWER_MIX = {"bit_error_rate": 1e-6, "drop_prob": 0.01, "garbage_prob": 0.02}


def _closed_form(rec, k):
    lab = rec.schedule.labels
    x = rec.positions_m[lab["element"].astype(int)]
    tau = (2 * TARGET["range_m"] - x * np.sin(np.radians(TARGET["azimuth_deg"]))) / C
    return TARGET["amplitude"] * np.exp(2j * np.pi * lab["freq_hz"] * tau)


@pytest.mark.parametrize("links", [{"modulator": "serial", "switch": "can", "adc": "usb"},
                                   {"modulator": "can", "switch": "usb", "adc": "serial"},
                                   {"modulator": "usb", "switch": "serial", "adc": "can"}],
                         ids=lambda d: "-".join(d.values()))
def test_injected_faults_are_all_detected_and_only_damaged_frames_are_invalid(tmp_path, links):
    n_frames = 30
    cfg = config_with(
        links=links, waveform={"chirps": 8}, timing={"block_samples": 512},
        mock={"noise_rms": 0.0, "ideal_vco": True, "targets": [TARGET],
              "faults": {"adc": MIX, "modulator": FOLLOWER_MIX, "switch": FOLLOWER_MIX}},
        calibration={"mode": "linear", "f_min_hz": 76.0e9, "f_max_hz": 77.0e9},
    )
    with Bench.open(cfg) as bench:
        result = bench.acquire(n_frames, out_path=tmp_path / "r.h5")
        injected = {name: inj.counters for name, inj in bench.mock.injectors.items()}
        damaged_blocks = {tag[1] for tag in bench.mock.injectors["adc"].damaged if tag is not None}
        board_rx_errors = {name: bench.mock.served[name].firmware.counters["rx_errors"] for name in injected}
        blocks_per_frame = -(-bench.schedule.n_samples // bench.adc.config.block_samples)
    assert result.ok, result.error
    assert result.frames == n_frames
    for name, c in injected.items():
        # One decoder error per corrupted frame or garbage run, on each side of every link.
        assert result.fault_counts[name]["corrupted_detected"] == c.tx_corrupted + c.garbage, (name, c, result.fault_counts[name])
        assert board_rx_errors[name] == c.rx_corrupted, (name, c)
    assert injected["adc"].tx_corrupted + injected["adc"].tx_dropped > 0  # the mix did damage blocks
    # Stream blocks carry seq = block_counter & 0xFFFF; frame k has blocks k*b .. k*b + b - 1.
    damaged_frames = {seq // blocks_per_frame for seq in damaged_blocks}
    with open_recording(tmp_path / "r.h5") as rec:
        for k in range(rec.n_frames):
            if k in damaged_frames:
                assert not rec.valid[k], f"frame {k} had a damaged block but is valid"
                assert rec.n_targets[k] == 0  # never a target from damaged data
            else:
                assert rec.valid[k], f"intact frame {k} lost: {rec.status[k]}"
                iq = np.asarray(rec.iq[k])
                ref = _closed_form(rec, k)
                corr = abs(np.vdot(ref, iq)) / (np.linalg.norm(ref) * np.linalg.norm(iq))
                assert corr > 0.9999, (k, corr)
