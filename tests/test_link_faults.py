"""Damage on the wire during an acquisition: frames hit are flagged, the rest are intact."""
from __future__ import annotations

import numpy as np
import pytest

from benchutil import config_with
from hil.bench import Bench
from hil.constants import C
from hil.recording import open_recording
from mocks.phy.faults import FaultyByteEnd

TARGET = {"range_m": 17.0, "velocity_mps": 2.0, "azimuth_deg": 5.0, "amplitude": 0.2}


def _closed_form(rec, frame):
    lab = rec.schedule.labels
    x = rec.positions_m[lab["element"].astype(int)]
    r = TARGET["range_m"] + TARGET["velocity_mps"] * (rec.t0_s[frame] + lab["t_s"])
    tau = (2 * r - x * np.sin(np.radians(TARGET["azimuth_deg"]))) / C
    return np.exp(2j * np.pi * lab["freq_hz"] * tau)


@pytest.mark.parametrize("fault", [{"bit_error_rate": 3e-7}, {"byte_drop_rate": 2e-6}], ids=["bit-flips", "byte-drops"])
def test_damaged_stream_blocks_invalidate_only_their_frames(tmp_path, fault):
    cfg = config_with(
        links={"adc": "serial"}, waveform={"chirps": 32},
        mock={"noise_rms": 0.0, "ideal_vco": True, "targets": [TARGET]},
        calibration={"mode": "linear", "f_min_hz": 76.0e9, "f_max_hz": 77.0e9},
    )
    with Bench.open(cfg) as bench:
        faulty = None

        def wrap(end):
            nonlocal faulty
            faulty = FaultyByteEnd(end, seed=3, **fault)
            return faulty

        bench.mock.served["adc"].runner.wrap_end(wrap)
        result = bench.acquire(30, out_path=tmp_path / "r.h5")
        decoder_errors = bench.adc.client.channel.stats.error_count
    damage = faulty.flipped_bits + faulty.dropped_bytes
    assert result.ok, result.error  # the session survives a noisy link
    assert result.frames == 30
    assert 1 <= result.invalid_frames <= damage
    assert decoder_errors >= 1
    with open_recording(tmp_path / "r.h5") as rec:
        for k in range(rec.n_frames):
            if rec.valid[k]:
                # Nothing damaged is ever accepted: every valid frame is the exact signal.
                iq, ref = np.asarray(rec.iq[k]), _closed_form(rec, k)
                corr = abs(np.vdot(ref, iq)) / (np.linalg.norm(ref) * np.linalg.norm(iq))
                assert corr > 0.9999, f"frame {k} accepted with correlation {corr:.6f}"
            else:
                assert rec.status[k] & 1, f"invalid frame {k} is not marked GAP"


def test_a_link_too_slow_for_the_adc_shows_as_device_overflow_not_silent_delay(tmp_path):
    # 2048 samples every 2.08 ms is ~3.9 MB/s; ISO-TP on the virtual CAN FD bus carries
    # ~2 MB/s here, so the board's FIFO overflows and it says so, as hardware would.
    # Such a config is refused at load unless it opts in (test_bad_configs).
    cfg = config_with(
        links={"adc": "can"}, waveform={"chirps": 8}, bench={"allow_overflow": True},
        mock={"noise_rms": 0.0, "ideal_vco": True, "targets": [TARGET], "realtime": True},
        calibration={"mode": "linear", "f_min_hz": 76.0e9, "f_max_hz": 77.0e9},
    )
    with Bench.open(cfg) as bench:
        result = bench.acquire(150, out_path=tmp_path / "r.h5")
    assert result.ok, result.error
    assert result.frames == 150 and result.invalid_frames >= 1
    with open_recording(tmp_path / "r.h5") as rec:
        overflow = (rec.status & 2) != 0
        assert overflow.any() and not rec.valid[overflow].any()
        # What the host could not take was lost in the board and announced, never on the link.
        assert not (rec.status & 1).any(), f"GAP frames: {np.flatnonzero(rec.status & 1)}"
        for k in np.flatnonzero(rec.valid):
            iq, ref = np.asarray(rec.iq[k]), _closed_form(rec, k)
            assert abs(np.vdot(ref, iq)) / (np.linalg.norm(ref) * np.linalg.norm(iq)) > 0.9999
