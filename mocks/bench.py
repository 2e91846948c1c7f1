"""The mock bench: three mock boards wired to one trigger/clock line and one RF world.

The ADC board is the clock master. For each frame it plays its gate table and asks the
tick line what the modulator and the RF switch play on the same ticks, exactly as the
hardware's shared trigger wiring would; the RF world turns that into samples.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from mocks.boards.adc import MockAdcBoard
from mocks.boards.modulator import MockModulator
from mocks.boards.rf_switch import MockRfSwitch
from mocks.rf import ArrayGeometry, PointTarget, RfWorld, TickTables, VcoModel
from mocks.rf.synth import FrameSamples
from mocks.serve import LINK_KINDS, ServedBoard, serve, unique_can_channel

BOARD_NAMES = ("modulator", "switch", "adc")


@dataclass(frozen=True)
class MockScene:
    """What the simulated RF world contains (from the config's ``[mock]`` section)."""

    targets: Sequence[PointTarget]
    positions_m: np.ndarray
    seed: int = 1
    noise_rms: float = 1e-3
    ideal_vco: bool = False
    adc_bits: int = 12
    vco: Mapping[str, Any] | None = None
    realtime: bool = True  #: stream each frame once its ticks have passed on the wall clock
    tx_positions_m: np.ndarray | None = None  #: switched TX element per switch element (None: fixed TX)


class MockBench:
    """Starts the three mock boards on their links and serves them until :meth:`close`.

    Parameters
    ----------
    scene : MockScene
    links : mapping
        Board name -> link kind ("serial", "usb", "can"); the usual assignment is
        modulator on serial, switch on CAN, ADC board on USB.
    """

    def __init__(self, scene: MockScene, links: Mapping[str, str]) -> None:
        for name in BOARD_NAMES:
            if links.get(name) not in LINK_KINDS:
                raise ValueError(f"mock link for {name} is {links.get(name)!r}; expected one of {', '.join(LINK_KINDS)}")
        self.scene = scene
        vco_kwargs = dict(scene.vco or {})
        self.vco = VcoModel(ideal=scene.ideal_vco, **vco_kwargs)
        self.world = RfWorld(
            targets=list(scene.targets),
            array=ArrayGeometry(np.asarray(scene.positions_m, dtype=float), tx_positions_m=scene.tx_positions_m),
            vco=self.vco, noise_rms=scene.noise_rms, adc_bits=scene.adc_bits, seed=scene.seed,
        )
        self.modulator = MockModulator(self.vco, seed=scene.seed)
        self.switch = MockRfSwitch(len(scene.positions_m))
        self.adc = MockAdcBoard(self._play_frame, bits=scene.adc_bits, realtime=scene.realtime)
        self.adc.on_armed = self.world.restart_scene
        self.served: dict[str, ServedBoard] = {}
        usb_backend = None
        can_channel = unique_can_channel("mock-bench")
        try:
            for name, fw in (("modulator", self.modulator), ("switch", self.switch), ("adc", self.adc)):
                board = serve(fw, links[name], role=name, usb_backend=usb_backend, can_channel=can_channel)
                usb_backend = board.open_kwargs.get("usb_backend", usb_backend)
                self.served[name] = board
        except BaseException:
            self.close()
            raise

    def _play_frame(self, mask: np.ndarray, tick_s: float, gate_delay_s: float, t0_s: float) -> FrameSamples:
        n = mask.size
        tables = TickTables(
            tick_period_s=tick_s, dac_code=self.modulator.codes_for_frame(n),
            element=self.switch.elements_for_frame(n), sample_mask=mask, gate_delay_s=gate_delay_s,
        )
        return self.world.synthesize_frame(tables, t0_s)

    def url(self, name: str) -> str:
        """Link URL of board ``name`` for :func:`drivers.links.open_link`."""
        return self.served[name].url

    def open_kwargs(self, name: str) -> dict[str, Any]:
        """Extra arguments of :func:`drivers.links.open_link` for board ``name`` (the USB backend)."""
        return dict(self.served[name].open_kwargs)

    def close(self) -> None:
        """Stop any run and every board's link."""
        self.adc.stop_run()
        for board in self.served.values():
            board.stop()
        self.served.clear()

    def __enter__(self) -> "MockBench":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
