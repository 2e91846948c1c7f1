"""The bench factory's mock side: the one place in ``hil`` that starts mock boards."""
from __future__ import annotations

from typing import Any

from firmware_protocol.messages import BoardKind
from hil.config import DEFAULT_LINK_KINDS
from hil.config._reader import show
from hil.errors import ConfigError
from mocks.firmware.core import MockFirmware
from mocks.rf import MAX_DELAY_S, SPEED_OF_LIGHT, RfModelError
from mocks.serve import ServedBoard, serve

#: Farthest initial target range the simulated world models, m: its longest two-way
#: delay (``mocks.rf.MAX_DELAY_S``, the one source of this limit) times c / 2.
MAX_TARGET_RANGE_M = MAX_DELAY_S * SPEED_OF_LIGHT / 2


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


def check_scene(config: Any) -> None:
    """Refuse a ``[mock]`` scene the simulated world cannot model, before any board starts.

    ``hil.config`` cannot see the RF world's limits (``hil`` imports ``mocks`` only here),
    so :func:`hil.bench.preflight` calls this right after the config is loaded.

    Raises
    ------
    ConfigError
        Naming ``mock.targets[i].range_m``, the limit and the config file.
    """
    for i, target in enumerate(config.mock.targets):
        if target.range_m > MAX_TARGET_RANGE_M:
            raise ConfigError(
                f"mock.targets[{i}].range_m = {show(target.range_m)} must be <= {MAX_TARGET_RANGE_M:.0f} m: the "
                f"simulated world models two-way delays up to {MAX_DELAY_S:g} s (in {config.source})")


def start_mock_bench(config: Any):
    """The full mock bench (boards on a shared tick, RF world) described by ``config.mock``."""
    from mocks.bench import MockBench, MockScene
    from mocks.rf import PointTarget

    check_scene(config)
    m = config.mock
    scene = MockScene(
        targets=[PointTarget(t.range_m, t.velocity_mps, t.azimuth_deg, t.amplitude) for t in m.targets],
        positions_m=config.array.positions_m, seed=m.seed, noise_rms=m.noise_rms, ideal_vco=m.ideal_vco,
        adc_bits=m.adc_bits, vco=dict(m.vco), realtime=m.realtime,
    )
    links = {name: getattr(config.links, name) for name in ("modulator", "switch", "adc")}
    try:
        return MockBench(scene, links)
    except RfModelError as exc:
        # The world is built before any board is served: still nothing started.
        raise ConfigError(f"[mock] (in {config.source}): the simulated world refuses the scene: {exc}") from exc
