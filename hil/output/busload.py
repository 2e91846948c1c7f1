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

__all__ = ["worst_case_bits", "frame_bits", "crc15"]

_CRC15_POLY = 0x4599


def worst_case_bits(n_bytes: int) -> int:
    """Largest bit time count of a classic CAN data frame, 11-bit ID, ``n_bytes`` data bytes."""
    if not 0 <= n_bytes <= 8:
        raise ValueError(f"classic CAN carries 0..8 data bytes, got {n_bytes}")
    return 8 * n_bytes + 47 + (34 + 8 * n_bytes - 1) // 4


def crc15(bits: list[int]) -> int:
    """ISO 11898-1 CRC-15 of a bit sequence (MSB first), as the CAN controller computes it."""
    crc = 0
    for b in bits:
        nxt = b ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= _CRC15_POLY
    return crc


def _bits(value: int, width: int) -> list[int]:
    return [(value >> (width - 1 - i)) & 1 for i in range(width)]


def frame_bits(arbitration_id: int, data: bytes) -> int:
    """Exact bit time count of a classic CAN data frame with an 11-bit ID, interframe space included."""
    if not 0 <= arbitration_id < 0x800:
        raise ValueError(f"11-bit identifier expected, got 0x{arbitration_id:x}")
    n = len(data)
    if n > 8:
        raise ValueError(f"classic CAN carries 0..8 data bytes, got {n}")
    # SOF(0), ID, RTR(0), IDE(0), r0(0), DLC, data
    head = [0, *_bits(arbitration_id, 11), 0, 0, 0, *_bits(n, 4)]
    for byte in data:
        head += _bits(byte, 8)
    stuffed = head + _bits(crc15(head), 15)
    stuff = 0
    run_bit, run_len = stuffed[0], 1
    for b in stuffed[1:]:
        if b == run_bit:
            run_len += 1
        else:
            run_bit, run_len = b, 1
        if run_len == 5:
            stuff += 1
            run_bit, run_len = 1 - run_bit, 1  # the stuff bit starts the next run
    return len(stuffed) + stuff + 1 + 2 + 7 + 3  # CRC delimiter, ACK slot+delimiter, EOF, IFS
