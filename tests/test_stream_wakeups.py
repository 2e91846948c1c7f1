"""The host's wake-ups per frame: the stream queue wakes its consumer for a frame's last
block only (or a full batch, or the consumer's own timeout), the block status is read
without decoding, and a socket link's waiting read ends when the link is interrupted."""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from drivers.boards.adc import _ends_a_frame
from drivers.client import Client
from drivers.errors import LinkError
from drivers.links import open_link
from drivers.stream_queue import StreamQueue
from firmware_protocol import decode_body
from firmware_protocol.codec import make_frame
from firmware_protocol.messages import BoardKind, PingRequest, SampleFormat, StreamBlock, StreamStatus, stream_block_status
from mocks.firmware.core import MockFirmware
from mocks.serve import serve


def _block(k: int, status: int) -> object:
    body = StreamBlock(sample_format=int(SampleFormat.CI16), status=status, sample_count=4, block_counter=k,
                       first_sample_index=4 * k, frame_index=k // 3, samples=np.zeros((4, 2), "<i2").tobytes())
    return make_frame(body, seq=k)


def test_the_status_glance_reads_what_decoding_reads():
    rng = np.random.default_rng(2)
    for k in range(200):
        status = int(rng.integers(0, 1 << 16))
        frame = _block(k, status)
        assert stream_block_status(frame.payload) == decode_body(frame).status == status
        assert _ends_a_frame(frame) == bool(status & StreamStatus.FRAME_END)
    assert stream_block_status(b"\x00\x01\x08") == 0  # too short to hold the field
    assert _ends_a_frame(make_frame(PingRequest(), seq=1))  # anything but a block wakes the consumer


def _consumer(queue: StreamQueue, timeout: float, got: list) -> threading.Thread:
    def run() -> None:
        t0 = time.monotonic()
        items = queue.get_many(100, timeout=timeout)
        got.append((time.monotonic() - t0, [f.seq for _, f in items]))
    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def test_a_consumer_with_wake_on_sleeps_through_blocks_until_a_frame_ends():
    queue = StreamQueue(1000, lambda: False)
    queue.wake_on(_ends_a_frame, 50)
    got: list = []
    consumer = _consumer(queue, 60.0, got)
    for k in range(2):  # a frame's first blocks: no reason to wake
        queue.put(_block(k, int(StreamStatus.FRAME_START) if k == 0 else 0), give_up=lambda: False)
    consumer.join(0.3)
    assert consumer.is_alive() and not got and not queue.has_ready()
    queue.put(_block(2, int(StreamStatus.FRAME_END)), give_up=lambda: False)  # the frame is complete
    consumer.join(30.0)
    assert got and got[0][1] == [0, 1, 2]  # every block of the frame, in one hand-over
    assert not queue.has_ready() and len(queue) == 0


def test_a_full_batch_of_blocks_or_the_consumers_timeout_also_hand_over():
    queue = StreamQueue(1000, lambda: False)
    queue.wake_on(_ends_a_frame, 5)
    got: list = []
    consumer = _consumer(queue, 60.0, got)
    for k in range(5):  # no frame end, but a batch's worth of blocks
        queue.put(_block(k, 0), give_up=lambda: False)
    consumer.join(30.0)
    assert got and got[0][1] == [0, 1, 2, 3, 4]
    queue.put(_block(5, 0), give_up=lambda: False)
    got.clear()
    _consumer(queue, 0.2, got).join(30.0)  # nothing worth waking for: the timeout hands over what is there
    assert got and got[0][1] == [5] and got[0][0] >= 0.2 - 0.01
    queue.wake_on(None)  # back to one wake-up per frame
    queue.put(_block(6, 0), give_up=lambda: False)
    assert queue.has_ready()


def test_a_full_queue_wakes_the_consumer_whatever_the_count():
    queue = StreamQueue(3, lambda: False)  # the bound is below the wake-up count
    queue.wake_on(_ends_a_frame, 50)
    got: list = []
    consumer = _consumer(queue, 60.0, got)
    for k in range(3):
        queue.put(_block(k, 0), give_up=lambda: False)
    consumer.join(30.0)
    assert got and got[0][1] == [0, 1, 2]


@pytest.fixture
def tcp_board():
    served = serve(MockFirmware(board_kind=BoardKind.ADC, serial="TCP-2", board_name="tcp board"), "tcp")
    yield served
    served.stop()


def test_interrupt_ends_a_waiting_socket_read(tcp_board):
    link = open_link(tcp_board.url)
    assert link.max_read_wait_s >= 1.0  # an idle reader on socket:// wakes about once a second
    outcome: list = []

    def read() -> None:
        try:
            outcome.append(link.read(60.0))
        except LinkError as exc:
            outcome.append(exc)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    time.sleep(0.2)  # the read is waiting now (nothing is sent); if not yet, it fails at once
    link.interrupt()
    reader.join(30.0)
    link.close()
    assert not reader.is_alive() and isinstance(outcome[0], LinkError) and "disconnected" in str(outcome[0])


def test_a_client_on_a_socket_link_still_answers_and_closes(tcp_board):
    client = Client(open_link(tcp_board.url), timeout=2.0, retries=1)
    try:
        assert client.connect().serial == "TCP-2"
        client.request(PingRequest())
    finally:
        client.close()
    assert not client._reader.is_alive() and client.channel.link.closed
