"""Contract suite of the protocol client, run against a mock board on each kind of link.

The driver opens the link from its URL exactly as on hardware; only the physical layer
(pty, pyusb backend object, python-can virtual bus) is a stand-in.
"""
from __future__ import annotations

import zlib

import numpy as np
import pytest

from drivers.client import Client
from drivers.errors import HandshakeError, LinkTimeoutError, NakError
from drivers.links import open_link
from drivers.tables import TableCapacityError, upload_table
from firmware_protocol import schema_hash
from firmware_protocol.messages import (
    BoardKind,
    MsgId,
    NakCode,
    PingRequest,
    StatusRequest,
    TableBeginRequest,
    TableChunkRequest,
    TableCommitRequest,
)
from mocks.firmware.core import MockFirmware
from mocks.serve import LINK_KINDS, serve


@pytest.fixture(params=LINK_KINDS)
def board(request):
    firmware = MockFirmware(board_kind=BoardKind.ADC, serial=f"CT-{request.param}", board_name="contract board")
    served = serve(firmware, request.param)
    client = Client(open_link(served.url, **served.open_kwargs), timeout=1.0, retries=2)
    yield served, client
    client.close()
    served.stop()


def test_handshake_reports_the_board(board):
    served, client = board
    hello = client.connect(expect_kind=BoardKind.ADC)
    assert hello.serial == served.firmware.serial
    assert hello.board_kind == BoardKind.ADC
    assert hello.schema_hash == schema_hash()
    assert hello.table_capacity == 65536
    assert client.max_payload <= hello.max_payload


def test_wrong_board_kind_is_refused(board):
    _, client = board
    with pytest.raises(HandshakeError, match="expected a MODULATOR board, found ADC"):
        client.connect(expect_kind=BoardKind.MODULATOR)


def test_ping_echoes_nonce_and_data(board):
    _, client = board
    client.connect()
    data = bytes(range(256)) * 4
    reply = client.request(PingRequest(nonce=0xC0FFEE, data=data))
    assert reply.nonce == 0xC0FFEE and reply.data == data


def test_upload_and_commit_of_a_65536_entry_table(board):
    served, client = board
    client.connect()
    rng = np.random.default_rng(7)
    table = rng.integers(0, 2**16, size=65536, dtype=np.uint16)
    crc = upload_table(client, 2, table, table_kind=1)
    stored = served.firmware.tables.committed[2]
    assert crc == zlib.crc32(table.astype("<u2").tobytes())
    assert stored.n_entries == 65536 and stored.table_kind == 1
    np.testing.assert_array_equal(stored.as_array("<u2"), table)


def test_corrupt_table_is_refused_with_a_nak(board):
    served, client = board
    client.connect()
    table = np.arange(4096, dtype=np.uint16).astype("<u2").tobytes()
    client.request(TableBeginRequest(table_id=1, entry_size=2, n_entries=2048 * 2))
    corrupted = bytearray(table)
    corrupted[1000] ^= 0x10  # what the board received differs from what the host meant
    for off in range(0, len(table), 1024):
        client.request(TableChunkRequest(table_id=1, offset=off, data=bytes(corrupted[off : off + 1024])))
    with pytest.raises(NakError, match="TABLE_CRC_MISMATCH") as info:
        client.request(TableCommitRequest(table_id=1, crc32=zlib.crc32(table)))
    assert info.value.code == NakCode.TABLE_CRC_MISMATCH
    assert info.value.detail == zlib.crc32(bytes(corrupted))
    assert 1 not in served.firmware.tables.committed


def test_incomplete_table_is_refused(board):
    _, client = board
    client.connect()
    client.request(TableBeginRequest(table_id=0, entry_size=2, n_entries=100))
    client.request(TableChunkRequest(table_id=0, offset=0, data=bytes(100)))
    with pytest.raises(NakError, match="byte 100 never written") as info:
        client.request(TableCommitRequest(table_id=0, crc32=0))
    assert info.value.code == NakCode.TABLE_INCOMPLETE


def test_table_over_capacity_is_refused_before_sending(board):
    served, client = board
    client.connect()
    before = served.firmware.counters["requests"]
    with pytest.raises(TableCapacityError, match="65537 entries, board capacity is 65536"):
        upload_table(client, 0, np.zeros(65537, dtype=np.uint16))
    assert served.firmware.counters["requests"] == before


def test_timeout_when_the_board_is_silent(board):
    served, client = board
    client.connect()
    served.firmware.faults.silent = True
    with pytest.raises(LinkTimeoutError, match=r"no response to STATUS .* after 2 attempt\(s\) of 0.1 s") as info:
        client.request(StatusRequest(), timeout=0.1, retries=1)
    # It names the board (from HELLO), its link and the command.
    assert served.url in str(info.value) and f"serial {served.firmware.serial}" in str(info.value)
    assert served.firmware.board_name in str(info.value)
    served.firmware.faults.silent = False
    assert client.request(PingRequest(nonce=1)).nonce == 1  # the link is still usable


def test_dropped_response_is_retried_without_running_twice(board):
    served, client = board
    client.connect()
    fw = served.firmware
    fw.faults.drop_responses = 1
    reply = client.request(TableBeginRequest(table_id=3, entry_size=4, n_entries=10), timeout=0.2, retries=2)
    assert reply.n_bytes == 40
    assert fw.executed[MsgId.TABLE_BEGIN] == 1
    assert fw.counters["replays"] == 1
    assert client.stats.retries == 1


def test_schema_mismatch_is_refused_with_both_hashes(board):
    served, client = board
    served.firmware.faults.schema_hash = 0x1234
    with pytest.raises(HandshakeError) as info:
        client.connect()
    text = str(info.value)
    assert "0x0000000000001234" in text and f"0x{schema_hash():016x}" in text and served.firmware.serial in text


def test_unknown_message_is_a_typed_nak(board):
    served, client = board
    client.connect()
    del served.firmware.handlers[MsgId.STATUS]  # a board that does not implement STATUS
    with pytest.raises(NakError, match="UNKNOWN_MESSAGE") as info:
        client.request(StatusRequest())
    assert info.value.code == NakCode.UNKNOWN_MESSAGE


def test_reconnect_does_not_replay_the_previous_session(board):
    served, client = board
    client.connect()
    first = client.request(PingRequest(nonce=1))
    url, kwargs = served.url, served.open_kwargs
    client.close()
    # A new host session starts its sequence numbers again from 1.
    again = Client(open_link(url, **kwargs), timeout=1.0)
    try:
        again.connect()
        assert again.request(PingRequest(nonce=2)).nonce == 2
        assert served.firmware.executed[MsgId.HELLO] == 2
    finally:
        again.close()
    assert first.nonce == 1
