"""``hil selftest``: start the three mock boards, one on each kind of link, and greet each.

It stays afterwards as the bench's diagnostic: with ``--url`` it greets real boards.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable

from drivers.client import Client
from drivers.errors import DeviceError
from drivers.links import open_link
from firmware_protocol.messages import BoardKind, HelloResponse, PingRequest


@dataclass
class SelftestResult:
    """What one board answered."""

    name: str
    url: str
    hello: HelloResponse | None
    ping_ok: bool
    error: str = ""


def greet(name: str, url: str, *, timeout: float = 1.0, **open_kwargs: Any) -> SelftestResult:
    """Open ``url``, exchange HELLO and one PING; report instead of raising."""
    try:
        client = Client(open_link(url, **open_kwargs), timeout=timeout, retries=1)
    except DeviceError as exc:
        return SelftestResult(name, url, None, False, str(exc))
    try:
        hello = client.connect()
        ping = client.request(PingRequest(nonce=0x5E1F7E57, data=b"radar-hil"))
        return SelftestResult(name, url, hello, ping.nonce == 0x5E1F7E57 and ping.data == b"radar-hil")
    except DeviceError as exc:
        return SelftestResult(name, url, None, False, str(exc))
    finally:
        client.close()


def run_mock_selftest() -> list[SelftestResult]:
    """Serve the modulator on serial, the RF switch on CAN and the ADC board on USB; greet each."""
    from hil.mockbench import start_selftest_boards

    boards = start_selftest_boards()
    try:
        return [greet(name, b.url, **b.open_kwargs) for name, b in boards.items()]
    finally:
        for b in boards.values():
            b.stop()


def format_results(results: Iterable[SelftestResult]) -> str:
    """A table a person reads at the bench."""
    lines = []
    for r in results:
        lines.append(f"{r.name}: {r.url}")
        if r.hello is None:
            lines.append(f"  FAILED: {r.error}")
            continue
        h = r.hello
        try:
            kind = BoardKind(h.board_kind).name
        except ValueError:
            kind = f"kind {h.board_kind}"
        lines += [
            f"  board     {h.board_name} ({kind}), serial {h.serial}",
            f"  firmware  {h.fw_major}.{h.fw_minor}.{h.fw_patch}, protocol {h.proto_min}..{h.proto_max},"
            f" schema 0x{h.schema_hash:016x}",
            f"  tables    {h.table_slots} x {h.table_capacity} entries, max payload {h.max_payload} B,"
            f" capabilities 0x{h.capabilities:08x}",
            f"  ping      {'ok' if r.ping_ok else 'WRONG ECHO'}",
        ]
    return "\n".join(lines)
