"""Stateful fuzzing of the protocol client against a mock board, over a real link.

A hypothesis :class:`RuleBasedStateMachine` opens a :class:`drivers.client.Client` on a
pty (serial) or on the mock pyusb backend, to a mock RF switch, and drives a random mix of
PING, STATUS, table uploads (valid, refused, corrupted on the way), TABLE_SELECT, ARM and
ABORT, while the board loses responses, falls silent, and its transmit path flips bits and
drops bytes (``FaultyByteEnd``). After every step it checks against a model of the board
kept by the test:

* every command runs on the board at most once per sequence number, and exactly once when
  the host got an answer; a retry is answered from the replay cache (HELLO, which starts a
  session, runs on every attempt by design: docs/protocol.md 7);
* a silent board gives :class:`LinkTimeoutError` naming the link URL and the command, and
  runs nothing; the client is usable again once the board speaks;
* a refused command is a :class:`NakError` with the code the board's rules give;
* the tables committed on the board are the ones the host uploaded (bytes and CRC-32),
  and a refused upload leaves the previous table of its slot in place;
* no step takes longer than its attempts' timeouts allow, and teardown stops every
  thread (``tests/conftest.py`` fails the test otherwise).
"""
from __future__ import annotations

import time
import zlib

import numpy as np
import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

from drivers.client import Client
from drivers.errors import LinkTimeoutError, NakError
from drivers.links import open_link
from drivers.tables import TableCapacityError, upload_table
from firmware_protocol.boards import TableKind
from firmware_protocol.messages import (
    AbortRequest,
    ArmRequest,
    DeviceState,
    MsgId,
    NakCode,
    PingRequest,
    StatusRequest,
    TableBeginRequest,
    TableChunkRequest,
    TableCommitRequest,
    TableSelectRequest,
)
from mocks.boards.rf_switch import MockRfSwitch
from mocks.phy.faults import FaultyByteEnd
from mocks.serve import serve

N_ELEMENTS = 4
SLOTS = 4
# A lost response costs one short timeout; many retries give a loaded machine seconds to
# answer before it looks like a silent board (extra retries are harmless replays).
TIMEOUT_S, RETRIES = 0.05, 60
SILENT_TIMEOUT_S, SILENT_RETRIES = 0.05, 1
#: A step never takes longer than all its attempts plus this (a hang fails, a slow machine does not).
SLACK_S = 10.0


class CountingSwitch(MockRfSwitch):
    """The mock switch, recording which sequence numbers it executed and how many frames it saw."""

    def __init__(self) -> None:
        super().__init__(N_ELEMENTS, serial="FUZZ-0001")
        self.executed_seqs: list[int] = []
        self.seen = 0

    def handle_frame(self, frame):
        self.seen += 1
        return super().handle_frame(frame)

    def _execute(self, frame):
        if frame.msg_id != MsgId.HELLO:  # HELLO starts a session: always executed (docs/protocol.md 7)
            self.executed_seqs.append(frame.seq)
        return super()._execute(frame)


class ClientMachine(RuleBasedStateMachine):
    link_kind = "serial"

    def __init__(self) -> None:
        super().__init__()
        self.fw = CountingSwitch()
        self.served = serve(self.fw, self.link_kind, role="switch")
        self.faulty: FaultyByteEnd | None = None

        def wrap(end):
            self.faulty = FaultyByteEnd(end, seed=11)
            return self.faulty

        self.served.runner.wrap_end(wrap)
        self.client = Client(open_link(self.served.url, **self.served.open_kwargs), timeout=TIMEOUT_S, retries=RETRIES)
        self.client.connect()
        self._quiesce()  # a HELLO retried on a loaded machine runs again, by design
        # The model: what the board must hold, as far as the host can know.
        self.state = DeviceState.IDLE
        self.selected = 0
        self.committed: dict[int, bytes] = {}
        self.executions = self.fw.counters["requests"]  # HELLO, once or more
        self.silent_left = 0
        self.timeouts = 0

    def teardown(self) -> None:
        self.client.close()
        self.served.stop()
        assert not self.client._reader.is_alive(), "client reader still running after close()"

    # ------------------------------------------------------------------ one command
    def _run(self, call, *, n_requests: int, drops: int):
        """Run ``call`` (one or more requests) under the current faults; check the common invariants.

        Returns the call's result, or the NakError it raised. With the board silent it
        must raise LinkTimeoutError after its attempts, having run nothing.
        """
        fw, client = self.fw, self.client
        self._quiesce()
        executed, replays, retries = len(fw.executed_seqs), fw.counters["replays"], client.stats.retries
        seen = fw.seen
        t0 = time.monotonic()
        if self.silent_left:
            fw.faults.silent = True
            with pytest.raises(LinkTimeoutError) as info:
                call(timeout=SILENT_TIMEOUT_S, retries=SILENT_RETRIES)
            assert time.monotonic() - t0 < SILENT_TIMEOUT_S * (SILENT_RETRIES + 1) + SLACK_S
            text = str(info.value)
            assert self.served.url in text and "no response to" in text and "seq" in text, text
            self.timeouts += 1
            # Let the board take in every attempt before it wakes up, so none runs late.
            self._quiesce()
            assert fw.seen == seen + SILENT_RETRIES + 1, "the host sent more or fewer attempts than it should"
            self.silent_left -= 1
            fw.faults.silent = bool(self.silent_left)
            assert len(fw.executed_seqs) == executed, "a silent board executed a command"
            return info.value
        fw.faults.drop_responses = drops
        try:
            result = call()
        except NakError as exc:
            result = exc
        finally:
            fw.faults.drop_responses = 0
        elapsed = time.monotonic() - t0
        assert elapsed < n_requests * TIMEOUT_S * (RETRIES + 1) + SLACK_S, f"step took {elapsed:.1f} s"
        # Every request ran exactly once (the host -> board path is clean); the retries
        # that the lost responses caused were answered from the replay cache.
        assert len(fw.executed_seqs) == executed + n_requests
        assert fw.counters["replays"] - replays >= drops
        assert client.stats.retries - retries >= drops
        self.executions += n_requests
        return result

    def _quiesce(self) -> None:
        """Wait until the board has taken in every frame the host sent.

        A retry sent just before its answer arrived reaches the board after the step; it
        must not meet the next step's faults (it would use up a dropped response).
        """
        deadline = time.monotonic() + SLACK_S
        while self.fw.seen < self.client.stats.requests + self.client.stats.retries:
            assert time.monotonic() < deadline, "the board never received frames the host sent"
            time.sleep(0.002)

    def _expect_nak(self, result, code: NakCode) -> None:
        assert isinstance(result, NakError), f"expected a {code.name} NAK, got {result!r}"
        assert result.code == code, f"expected {code.name}, board said {result}"

    @initialize(preload=st.booleans())
    def start(self, preload):
        # Half the runs start with table 0 committed, so ARM has something to play.
        if preload:
            elements = np.arange(64, dtype=np.uint8) % N_ELEMENTS
            self._run(lambda: upload_table(self.client, 0, elements, table_kind=int(TableKind.ELEMENT_PER_TICK)),
                      n_requests=3, drops=0)
            self.committed[0] = elements.tobytes()

    # ------------------------------------------------------------------ faults
    @rule(n=st.integers(1, 2))
    def go_silent(self, n):
        self.silent_left = n

    @rule(ber=st.sampled_from([0.0, 1e-3, 3e-3]), drop=st.sampled_from([0.0, 5e-3, 1e-2]))
    def noise(self, ber, drop):
        assert self.faulty is not None
        self.faulty.bit_error_rate = ber
        self.faulty.byte_drop_rate = drop

    # ------------------------------------------------------------------ commands
    @rule(nonce=st.integers(0, 2**32 - 1), data=st.binary(max_size=16), drops=st.integers(0, 2))
    def ping(self, nonce, data, drops):
        reply = self._run(lambda **kw: self.client.request(PingRequest(nonce=nonce, data=data), **kw),
                          n_requests=1, drops=drops)
        if not isinstance(reply, LinkTimeoutError):
            assert (reply.nonce, reply.data) == (nonce, data)

    @rule(drops=st.integers(0, 2))
    def status(self, drops):
        reply = self._run(lambda **kw: self.client.request(StatusRequest(), **kw), n_requests=1, drops=drops)
        if not isinstance(reply, LinkTimeoutError):
            assert reply.state == self.state and reply.selected_table == self.selected
            assert reply.requests == self.executions, "the board ran more or fewer requests than the host sent"
            assert reply.rx_errors == 0  # the host's frames always arrive intact

    @rule(table_id=st.sampled_from([0, 0, 1, 2, 3, SLOTS, SLOTS + 1]), n=st.sampled_from([1, 7, 300, 20000, 40000]),
          bad_element=st.sampled_from([False, False, False, True]), seed=st.integers(0, 2**16), drops=st.integers(0, 2))
    def upload(self, table_id, n, bad_element, seed, drops):
        elements = np.random.default_rng(seed).integers(0, N_ELEMENTS, size=n, dtype=np.uint8)
        if bad_element:
            elements[n // 2] = N_ELEMENTS  # no such element: the switch refuses the table at commit
        if table_id >= SLOTS:
            before = len(self.fw.executed_seqs)
            with pytest.raises(TableCapacityError, match=f"table id {table_id} beyond"):
                upload_table(self.client, table_id, elements, table_kind=int(TableKind.ELEMENT_PER_TICK))
            assert len(self.fw.executed_seqs) == before, "refused before sending, yet the board ran something"
            return
        if self.state is not DeviceState.IDLE:
            n_requests = 1  # TABLE_BEGIN is refused
        else:
            n_requests = 2 + -(-n // min(16384, self.client.max_payload - 9))

        def call(**kw):
            if kw:  # silent board: the first request times out
                return self.client.request(TableBeginRequest(table_id=table_id, entry_size=1, n_entries=n), **kw)
            return upload_table(self.client, table_id, elements, table_kind=int(TableKind.ELEMENT_PER_TICK))

        result = self._run(call, n_requests=n_requests, drops=drops)
        if isinstance(result, LinkTimeoutError):
            return
        if self.state is not DeviceState.IDLE:
            self._expect_nak(result, NakCode.BAD_STATE)
        elif bad_element:
            self._expect_nak(result, NakCode.OUT_OF_RANGE)
            assert result.detail == N_ELEMENTS - 1
        else:
            assert result == zlib.crc32(elements.tobytes()), "upload_table returned another CRC"
            self.committed[table_id] = elements.tobytes()

    @precondition(lambda self: self.state is DeviceState.IDLE)
    @rule(table_id=st.integers(0, SLOTS - 1), flip=st.integers(0, 99))
    def corrupted_upload(self, table_id, flip):
        # What the board receives differs from what the host meant: the commit CRC catches it.
        table = np.arange(100, dtype=np.uint8) % N_ELEMENTS
        received = bytearray(table.tobytes())
        received[flip] ^= 0x01

        def call(**kw):
            self.client.request(TableBeginRequest(table_id=table_id, table_kind=int(TableKind.ELEMENT_PER_TICK),
                                                  entry_size=1, n_entries=100), **kw)
            self.client.request(TableChunkRequest(table_id=table_id, offset=0, data=bytes(received)), **kw)
            return self.client.request(TableCommitRequest(table_id=table_id, crc32=zlib.crc32(table.tobytes())), **kw)

        result = self._run(call, n_requests=3, drops=0)
        if not isinstance(result, LinkTimeoutError):
            self._expect_nak(result, NakCode.TABLE_CRC_MISMATCH)
            assert result.detail == zlib.crc32(bytes(received))

    @rule(table_id=st.integers(0, SLOTS), drops=st.integers(0, 2))
    def select(self, table_id, drops):
        result = self._run(lambda **kw: self.client.request(TableSelectRequest(table_id=table_id), **kw),
                           n_requests=1, drops=drops)
        if isinstance(result, LinkTimeoutError):
            return
        if self.state is not DeviceState.IDLE:
            self._expect_nak(result, NakCode.BAD_STATE)
        elif table_id not in self.committed:
            self._expect_nak(result, NakCode.NO_SUCH_TABLE)
            assert result.detail == table_id
        else:
            assert result.table_id == table_id
            self.selected = table_id

    @rule(n_frames=st.integers(1, 10), drops=st.integers(0, 2))
    def arm(self, n_frames, drops):
        result = self._run(lambda **kw: self.client.request(ArmRequest(n_frames=n_frames), **kw),
                           n_requests=1, drops=drops)
        if isinstance(result, LinkTimeoutError):
            return
        if self.state is not DeviceState.IDLE:
            self._expect_nak(result, NakCode.BAD_STATE)
        elif self.selected not in self.committed:
            self._expect_nak(result, NakCode.NO_SUCH_TABLE)
        else:
            assert result.state == DeviceState.ARMED
            self.state = DeviceState.ARMED

    @rule(drops=st.integers(0, 2))
    def abort(self, drops):
        result = self._run(lambda **kw: self.client.request(AbortRequest(), **kw), n_requests=1, drops=drops)
        if not isinstance(result, LinkTimeoutError):
            assert result.state == DeviceState.IDLE
            self.state = DeviceState.IDLE

    # ------------------------------------------------------------------ invariants
    @invariant()
    def each_sequence_number_runs_at_most_once(self):
        seqs = self.fw.executed_seqs
        assert len(seqs) == len(set(seqs)), f"a sequence number ran twice: {sorted(seqs)}"

    @invariant()
    def board_holds_what_the_host_committed(self):
        board = self.fw.tables.committed
        assert sorted(board) == sorted(self.committed)
        for table_id, data in self.committed.items():
            assert board[table_id].data == data and zlib.crc32(board[table_id].data) == zlib.crc32(data)
        assert self.fw.state == self.state and self.fw.selected_table == self.selected

    @invariant()
    def decoder_errors_follow_the_damage_done(self):
        # Each flipped bit or dropped byte spoils at most the frame it hit and, by making
        # or eating a delimiter, one neighbour; an undamaged link shows no error at all.
        damage = self.faulty.flipped_bits + self.faulty.dropped_bytes
        assert self.client.channel.stats.error_count <= 2 * damage

    @invariant()
    def client_counts_its_timeouts_and_stays_alive(self):
        assert self.client.stats.timeouts == self.timeouts
        assert self.client.failure is None


_SETTINGS = settings(max_examples=15, stateful_step_count=20, deadline=None, derandomize=True,
                     suppress_health_check=[HealthCheck.too_slow])


TestClientOnSerial = ClientMachine.TestCase
TestClientOnSerial.settings = _SETTINGS


class UsbClientMachine(ClientMachine):
    link_kind = "usb"


TestClientOnUsb = UsbClientMachine.TestCase
TestClientOnUsb.settings = settings(_SETTINGS, max_examples=6)
