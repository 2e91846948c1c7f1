"""The reference boards' firmware behaviour a host relies on, through the real drivers."""
from __future__ import annotations

import numpy as np
import pytest

from benchutil import config_with
from drivers.client import Client
from drivers.errors import NakError
from drivers.links import open_link
from firmware_protocol.boards import TableKind
from firmware_protocol.messages import ArmRequest, MsgId, NakCode, PingRequest
from hil.bench import Bench
from mocks.boards.rf_switch import MockRfSwitch
from mocks.serve import serve


@pytest.fixture
def switch():
    fw = MockRfSwitch(4)
    served = serve(fw, "serial")
    from drivers.boards import RFSwitch

    board = RFSwitch(Client(open_link(served.url), timeout=1.0))
    board.connect()
    yield fw, board
    board.close()
    served.stop()


def test_a_refused_table_leaves_the_committed_one_in_place(switch):
    fw, board = switch
    board.upload(0, np.array([0, 1, 2, 3], dtype=np.uint8), table_kind=TableKind.ELEMENT_PER_TICK)
    with pytest.raises(NakError, match="element 7 >= 4") as info:
        board.upload(0, np.array([0, 7], dtype=np.uint8), table_kind=TableKind.ELEMENT_PER_TICK)
    assert info.value.code == NakCode.OUT_OF_RANGE
    np.testing.assert_array_equal(fw.tables.committed[0].as_array("u1"), [0, 1, 2, 3])


def test_tables_cannot_change_while_the_board_is_armed(switch):
    fw, board = switch
    board.upload(0, np.zeros(8, dtype=np.uint8), table_kind=TableKind.ELEMENT_PER_TICK)
    board.select(0)
    board.client.request(ArmRequest(n_frames=1))
    with pytest.raises(NakError, match="not allowed while ARMED"):
        board.upload(0, np.ones(8, dtype=np.uint8), table_kind=TableKind.ELEMENT_PER_TICK)
    np.testing.assert_array_equal(fw.tables.committed[0].as_array("u1"), np.zeros(8))


def test_a_firmware_bug_is_an_internal_nak_and_the_board_keeps_answering(switch):
    fw, board = switch

    def broken(req):
        raise ZeroDivisionError("division by zero")

    fw.handlers[MsgId.PING] = broken
    with pytest.raises(NakError, match="ZeroDivisionError") as info:
        board.client.request(PingRequest(nonce=1))
    assert info.value.code == NakCode.INTERNAL and info.value.detail == MsgId.PING
    assert board.status().naks == 1  # still serving


def test_a_faulting_adc_ends_the_session_at_once_with_the_recording_intact(tmp_path):
    cfg = config_with(waveform={"chirps": 8})
    with Bench.open(cfg) as bench:
        world = bench.mock.world
        bench.mock.adc.MAX_BATCH = 2  # the board synthesises frames two at a time
        calls = {"n": 0}
        real = world.synthesize_frames

        def fail_on_second_run(tables, t0s):  # frames 0 and 1 fine, then the simulator fails
            calls["n"] += 1
            if calls["n"] == 2:
                raise RuntimeError("simulated ADC fault")
            return real(tables, t0s)

        world.synthesize_frames = fail_on_second_run
        result = bench.acquire(10, out_path=tmp_path / "r.h5", stall_timeout_s=30.0)
    assert not result.ok and "went to FAULT after 2 of 10 frames" in result.error
    from hil.recording import open_recording

    with open_recording(tmp_path / "r.h5") as rec:
        assert rec.n_frames == 2 and rec.valid.all() and not rec.closed_cleanly
