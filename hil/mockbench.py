"""The bench factory's mock side: the one place in ``hil`` that starts mock boards."""
from __future__ import annotations

from firmware_protocol.messages import BoardKind
from mocks.firmware.core import MockFirmware
from mocks.serve import ServedBoard, serve

#: Each board's usual link on the mock bench.
DEFAULT_LINKS = {"modulator": "serial", "switch": "can", "adc": "usb"}


def start_selftest_boards() -> dict[str, ServedBoard]:
    """Protocol-core mock boards on their usual links (serial, CAN, USB)."""
    specs = {
        "modulator": (BoardKind.MODULATOR, "MOD-0001", "mock VCO/DAC modulator"),
        "switch": (BoardKind.RF_SWITCH, "RFS-0001", "mock RF antenna switch"),
        "adc": (BoardKind.ADC, "ADC-0001", "mock ADC board"),
    }
    boards: dict[str, ServedBoard] = {}
    try:
        for name, (kind, serial, label) in specs.items():
            fw = MockFirmware(board_kind=kind, serial=serial, board_name=label)
            boards[name] = serve(fw, DEFAULT_LINKS[name], role=name)
    except BaseException:
        for b in boards.values():
            b.stop()
        raise
    return boards
