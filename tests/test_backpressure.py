"""A host slower than an unpaced board loses nothing, on every link (issue: unpaced runs lost
frames). The board waits for the host (USB NAKs, the tty fills, ISO-TP buffers); nothing is
dropped on the host either: a full stream queue makes the reader wait."""
from __future__ import annotations

import time

import numpy as np
import pytest

from drivers.boards import ADCBoard
from drivers.client import Client
from drivers.links import open_link
from mocks.boards.adc import MockAdcBoard
from mocks.rf.synth import FrameSamples
from mocks.serve import serve

TICKS = 600  # 500 gated samples per frame
MASK = np.arange(TICKS) % 6 != 0


def _codes(t0_s: float, n: int) -> np.ndarray:
    """Frame content that names its frame: I = sample number, Q = frame start in us."""
    codes = np.empty((n, 2), np.int16)
    codes[:, 0] = np.arange(n)
    codes[:, 1] = int(round(t0_s * 1e6)) % 32768
    return codes


def _player(mask, tick_s, gate_delay_s, t0s_s):
    out = []
    for t0_s in t0s_s:
        codes = _codes(t0_s, int(mask.sum()))
        out.append(FrameSamples(iq=(codes[:, 0] + 1j * codes[:, 1]).astype(np.complex64) / 32768, codes=codes,
                                clipped=False))
    return out


@pytest.mark.parametrize("kind", ["serial", "usb", "can"])
def test_a_slow_host_gets_every_frame_of_an_unpaced_board_intact(kind):
    fw = MockAdcBoard(_player, realtime=False)
    served = serve(fw, kind, role="adc")
    n_frames = 150
    board = ADCBoard(Client(open_link(served.url, **served.open_kwargs), timeout=2.0, stream_queue_size=4))
    try:
        board.connect()
        board.configure(sample_rate_hz=1e6, gate_delay_s=0.5e-6, ticks_per_frame=TICKS, block_samples=100)
        board.upload_gate_mask(0, MASK)
        board.select(0)
        board.arm(n_frames)
        board.trigger(n_frames)
        got = []
        time.sleep(0.2)  # the host is busy: the board is far ahead before it reads at all
        for frame in board.frames(n_frames, int(MASK.sum()), timeout=10.0):
            time.sleep(0.002)  # and slower than the board from then on
            got.append(frame)
        waits = board.client.stats.stream_waits
    finally:
        board.close()
        served.stop()
    assert [f.index for f in got] == list(range(n_frames))
    bad = [(f.index, f.problems) for f in got if not f.valid]
    assert not bad, bad
    for f in got:  # content exact: frame k started at k * 600 us
        expected = _codes(f.index * TICKS * 1e-6, int(MASK.sum()))
        np.testing.assert_array_equal(np.round(f.iq.view(np.float32).reshape(-1, 2) * 32768), expected)
    assert waits > 0  # the queue of 4 did fill: the reader waited instead of dropping
