"""The bench factory's mock side: the one place in ``hil`` that starts mock boards."""
from __future__ import annotations

from types import SimpleNamespace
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


def check_boards(config: Any) -> None:
    """Refuse a config the mock boards' own capabilities (their INFO and HELLO) would refuse.

    On hardware the drivers check the same limits against the boards' INFO replies once
    connected, before any table is sent; on the mock bench the capabilities are known
    before any board starts, so a bad config is refused before a byte goes out. The
    limits are read from the mock firmware objects themselves (built, not served).

    Raises
    ------
    ConfigError
        Naming the config key, the value, the board's limit and the config file.
    """
    from drivers.boards.rf_switch import element_segments
    from hil.bench import check_switch_settling
    from mocks.boards.adc import MockAdcBoard
    from mocks.boards.modulator import MockModulator
    from mocks.boards.rf_switch import MockRfSwitch
    from mocks.rf import VcoModel

    m, src = config.mock, config.source
    mod = MockModulator(VcoModel(ideal=m.ideal_vco, **dict(m.vco)))
    sw = MockRfSwitch(len(config.array.positions))
    adc = MockAdcBoard(lambda *a: None, bits=m.adc_bits)  # never played
    mod_info, sw_info, adc_info = mod.on_info(None), sw.on_info(None), adc.on_info(None)
    plan = config.waveform.tick_plan()
    rate = config.timing.sample_rate_hz

    def limit(key: str, value: float, lo: float, hi: float, what: str, unit: str = "") -> None:
        if not lo <= value <= hi:
            raise ConfigError(f"{key} = {value:g}{unit} is outside {what} {lo:g}..{hi:g}{unit} (in {src})")

    limit("timing.sample_rate_hz", rate, adc_info.min_sample_rate_hz, adc_info.max_sample_rate_hz,
          "the mock ADC board's sample rate range", " Hz")
    limit("timing.sample_rate_hz", rate, 0.0, min(mod_info.max_tick_rate_hz, sw_info.max_tick_rate_hz),
          "the mock modulator's and RF switch's tick rate range", " Hz")
    n, kind = plan.n_ticks, config.waveform.kind
    segments = element_segments(plan.element)
    tables = (  # in the order Bench.open uploads them
        ("waveform (modulator DAC table)", n, mod.tables.capacity, "mock modulator"),
        ("waveform.elements (RF switch table)", segments.size if segments.size * 4 < n else n, sw.tables.capacity,
         "mock RF switch"),
        ("waveform (ADC gate table)", n, min(adc.tables.capacity, adc_info.max_ticks_per_frame), "mock ADC board"),
    )
    for key, entries, capacity, board in tables:
        if entries > capacity:
            raise ConfigError(f"{key} (in {src}): a {kind!r} frame of {n} ticks needs a table of {entries} entries, "
                              f"board capacity is {capacity} ({board})")
    if config.calibration.mode == "counter":
        limit("calibration.gate_time_s", config.calibration.gate_time_s, mod_info.counter_gate_min_s,
              mod_info.counter_gate_max_s, "the mock modulator's counter gate range", " s")
    ticks = SimpleNamespace(element=plan.element, sample_mask=plan.gate, tick_period_s=1.0 / rate,
                            gate_delay_s=config.timing.gate_delay_s)
    check_switch_settling(ticks, sw_info.settle_time_s, source=str(src))  # type: ignore[arg-type]


def start_mock_bench(config: Any, *, kinds: dict[str, str] | None = None, ports: dict[str, int] | None = None,
                     can_fd: bool = True):
    """The full mock bench (boards on a shared tick, RF world) described by ``config.mock``.

    ``kinds`` (board -> link kind) replaces ``config.links`` (``hil mock serve`` puts every
    board on "tcp"); ``ports`` gives "tcp" boards their port on 127.0.0.1 (default: free ports);
    ``can_fd = False`` puts "can" boards on classic CAN (a bus served through socketcand).
    """
    from mocks.bench import MockBench, MockScene
    from mocks.rf import PointTarget

    check_scene(config)
    m = config.mock
    scene = MockScene(
        targets=[PointTarget(t.range_m, t.velocity_mps, t.azimuth_deg, t.amplitude) for t in m.targets],
        positions_m=config.array.positions_m, tx_positions_m=config.array.tx_positions_m, seed=m.seed, noise_rms=m.noise_rms, ideal_vco=m.ideal_vco,
        adc_bits=m.adc_bits, if_filter_order=m.if_filter_order, if_cutoff_hz=m.if_cutoff_hz,
        vco=dict(m.vco), realtime=m.realtime,
        faults={name: f.as_dict() for name, f in m.faults.items() if f.enabled},
    )
    links = kinds or {name: getattr(config.links, name) for name in ("modulator", "switch", "adc")}
    try:
        return MockBench(scene, links, ports=ports, can_fd=can_fd)
    except RfModelError as exc:
        # The world is built before any board is served: still nothing started.
        raise ConfigError(f"[mock] (in {config.source}): the simulated world refuses the scene: {exc}") from exc
