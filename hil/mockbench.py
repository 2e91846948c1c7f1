"""The bench factory's mock side: the one place in ``hil`` that starts mock boards."""
from __future__ import annotations

from typing import Any

from firmware_protocol.messages import BoardKind
from hil.config import DEFAULT_LINK_KINDS
from mocks.firmware.core import MockFirmware
from mocks.serve import ServedBoard, serve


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
            boards[name] = serve(fw, DEFAULT_LINK_KINDS[name], role=name)
    except BaseException:
        for b in boards.values():
            b.stop()
        raise
    return boards


def start_mock_bench(config: Any, *, kinds: dict[str, str] | None = None, ports: dict[str, int] | None = None):
    """The full mock bench (boards on a shared tick, RF world) described by ``config.mock``.

    ``kinds`` (board -> link kind) replaces ``config.links`` (``hil mock serve`` puts every
    board on "tcp"); ``ports`` gives "tcp" boards their port on 127.0.0.1 (default: free ports).
    """
    from mocks.bench import MockBench, MockScene
    from mocks.rf import PointTarget

    m = config.mock
    scene = MockScene(
        targets=[PointTarget(t.range_m, t.velocity_mps, t.azimuth_deg, t.amplitude) for t in m.targets],
        positions_m=config.array.positions_m, seed=m.seed, noise_rms=m.noise_rms, ideal_vco=m.ideal_vco,
        adc_bits=m.adc_bits, vco=dict(m.vco), realtime=m.realtime,
        faults={name: f.as_dict() for name, f in m.faults.items() if f.enabled},
    )
    links = kinds or {name: getattr(config.links, name) for name in ("modulator", "switch", "adc")}
    return MockBench(scene, links, ports=ports)
