"""Classic CAN frame lengths on the wire: the worst-case bound and the exact stuffed length.

Worst case (the budget): a classic data frame with an 11-bit identifier and ``n`` data
bytes occupies at most

    ``C(n) = 8 n + 47 + floor((34 + 8 n - 1) / 4)`` bit times,

47 bits of frame overhead (SOF, identifier, RTR, IDE, r0, DLC, 15-bit CRC, CRC delimiter,
ACK slot and delimiter, 7-bit EOF, 3-bit interframe space) plus the largest number of
stuff bits the ``34 + 8 n`` bits from SOF to the end of the CRC can need. Source: R. I.
Davis, A. Burns, R. J. Bril, J. J. Lukkien, "Controller Area Network (CAN) schedulability
analysis: Refuted, revisited and revised", Real-Time Systems 35(3), 2007, eq. (1) with
g = 34 for standard identifiers. ``C(8) = 135``, ``C(4) = 95``.

Exact length (the measurement): :func:`frame_bits` builds the frame's bit sequence from
SOF to the CRC (ISO 11898-1 CRC-15, polynomial 0x4599), counts the stuff bits actually
inserted (one complementary bit after five equal bits, stuff bits counting towards the
next run) and adds the 13 fixed-form bits after the CRC (delimiters, ACK, EOF) and the 3-bit
interframe space. This is arithmetic on the frame, not an encoder: the product's payloads
come from cantools.
"""
from __future__ import annotations

import re

__all__ = ["worst_case_bits", "worst_case_cycle_bits", "frame_bits", "crc15"]

_CRC15_POLY = 0x4599
_LONG_RUNS = re.compile(r"0{4,}|1{4,}")  # shorter runs never get a stuff bit, even with one carried in


def worst_case_bits(n_bytes: int) -> int:
    """Largest bit time count of a classic CAN data frame, 11-bit ID, ``n_bytes`` data bytes."""
    if not 0 <= n_bytes <= 8:
        raise ValueError(f"classic CAN carries 0..8 data bytes, got {n_bytes}")
    return 8 * n_bytes + 47 + (34 + 8 * n_bytes - 1) // 4


def worst_case_cycle_bits(status_bytes: int, object_bytes: list[int], n_objects: int) -> int:
    """Largest bit time count of one object-list cycle: the status message plus ``n_objects``
    times the per-object messages (payload lengths ``object_bytes``), each at :func:`worst_case_bits`.

    The one rule of the output's budget (:func:`hil.output.can_output.object_cap`), of its
    summary's ``worst_case_bus_load`` and of ``hil config show``'s CAN bus load.
    """
    return worst_case_bits(status_bytes) + n_objects * sum(worst_case_bits(n) for n in object_bytes)


def crc15(value: int, n_bits: int) -> int:
    """ISO 11898-1 CRC-15 of the ``n_bits``-bit sequence ``value`` (MSB first).

    With the register starting at 0 and no final XOR, the CAN CRC is the remainder of
    ``M(x) x^15`` divided by the generator polynomial; the leading ``n_bits % 8`` bits are
    shifted through one at a time, the rest a byte at a time through a 256-entry table.
    """
    crc = 0
    lead = n_bits % 8
    for i in range(lead - 1, -1, -1):
        top = ((crc >> 14) ^ (value >> (n_bits - lead + i))) & 1
        crc = (crc << 1) & 0x7FFF
        if top:
            crc ^= _CRC15_POLY
    for i in range((n_bits - lead) // 8 - 1, -1, -1):
        crc = ((crc << 8) & 0x7FFF) ^ _CRC15_TABLE[((crc >> 7) ^ (value >> (8 * i))) & 0xFF]
    return crc


def _crc15_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 7  # the byte aligned with the register's top 8 bits
        for _ in range(8):
            crc = ((crc << 1) ^ _CRC15_POLY) if crc & 0x4000 else crc << 1
        table.append(crc & 0x7FFF)
    return tuple(table)


_CRC15_TABLE = _crc15_table()


def frame_bits(arbitration_id: int, data: bytes) -> int:
    """Exact bit time count of a classic CAN data frame with an 11-bit ID, interframe space included."""
    if not 0 <= arbitration_id < 0x800:
        raise ValueError(f"11-bit identifier expected, got 0x{arbitration_id:x}")
    n = len(data)
    if n > 8:
        raise ValueError(f"classic CAN carries 0..8 data bytes, got {n}")
    # SOF(0) | ID(11) | RTR, IDE, r0 (0 0 0) | DLC(4) | data: SOF is the leading zero of 19 + 8n bits
    head = (((arbitration_id << 7) | n) << (8 * n)) | int.from_bytes(data, "big")
    n_head = 19 + 8 * n
    bits = format((head << 15) | crc15(head, n_head), f"0{n_head + 15}b")
    # After five equal bits the controller inserts one complementary bit, which counts
    # towards the next run; a run therefore gets floor(L / 5) stuff bits for its length L
    # (plus one carried-in stuff bit when the previous run's length was a multiple of 5).
    stuff, carry_at = 0, -1
    for run in _LONG_RUNS.finditer(bits):
        length = run.end() - run.start() + (run.start() == carry_at)
        k = length // 5
        stuff += k
        carry_at = run.end() if k and length % 5 == 0 else -1
    return len(bits) + stuff + 13  # CRC delimiter, ACK slot + delimiter, 7-bit EOF, 3-bit IFS
