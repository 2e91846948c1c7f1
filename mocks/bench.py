"""The mock bench: three mock boards wired to one trigger/clock line and one RF world.

The ADC board is the clock master. For each frame it plays its gate table and asks the
tick line what the modulator and the RF switch play on the same ticks, exactly as the
hardware's shared trigger wiring would; the RF world turns that into samples.
"""
from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from mocks.boards.adc import MockAdcBoard
from mocks.boards.modulator import MockModulator
from mocks.boards.rf_switch import MockRfSwitch
from mocks.rf import ArrayGeometry, IfFilter, PointTarget, RfWorld, TickTables, VcoModel
from mocks.phy.link_faults import LinkFaults
from mocks.rf.synth import FrameSamples
from mocks.serve import LINK_KINDS, ServedBoard, serve, unique_can_channel

log = logging.getLogger(__name__)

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
    if_filter_order: int = 0  #: ADC board's Butterworth anti-alias low-pass (0 = none)
    if_cutoff_hz: float = 0.0  #: its -3 dB frequency, Hz
    vco: Mapping[str, Any] | None = None
    realtime: bool = True  #: stream each frame once its ticks have passed on the wall clock
    #: Board name -> keyword arguments of :class:`~mocks.phy.link_faults.LinkFaults` (seed added).
    faults: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    tx_positions_m: np.ndarray | None = None  #: switched TX element per switch element (None: fixed TX)


class MockBench:
    """Starts the three mock boards on their links and serves them until :meth:`close`.

    Parameters
    ----------
    scene : MockScene
    links : mapping
        Board name -> link kind ("serial", "usb", "can", "tcp"); the usual assignment is
        modulator on serial, switch on CAN, ADC board on USB.
    ports : mapping, optional
        Board name -> TCP port on 127.0.0.1 for a "tcp" link (default 0: a free port).
    can_fd : bool
        CAN FD on a "can" link (default); classic CAN for a bus served through socketcand.
    """

    def __init__(self, scene: MockScene, links: Mapping[str, str], *, ports: Mapping[str, int] | None = None,
                 can_fd: bool = True) -> None:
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
            if_filter=IfFilter(scene.if_filter_order, scene.if_cutoff_hz) if scene.if_filter_order else None,
        )
        self.modulator = MockModulator(self.vco, seed=scene.seed)
        self.switch = MockRfSwitch(len(scene.positions_m))
        self.adc = MockAdcBoard(self._play_frames, bits=scene.adc_bits, realtime=scene.realtime)
        self.adc.on_armed = self.world.restart_scene
        self.adc.on_frame_out = self._frame_out
        self.served: dict[str, ServedBoard] = {}
        self._frames_played = 0
        self._faults = {name: LinkFaults(**dict(spec), seed=scene.seed) for name, spec in scene.faults.items()}
        self._unplugged: set[str] = set()
        self._timers: list[threading.Timer] = []
        self.unplugs = {name: 0 for name in BOARD_NAMES}
        usb_backend = None
        can_channel = unique_can_channel("mock-bench")
        try:
            for name, fw in (("modulator", self.modulator), ("switch", self.switch), ("adc", self.adc)):
                board = serve(fw, links[name], role=name, usb_backend=usb_backend, can_channel=can_channel,
                              can_fd=can_fd, port=(ports or {}).get(name, 0))
                usb_backend = board.open_kwargs.get("usb_backend", usb_backend)
                self.served[name] = board
        except BaseException:
            self.close()
            raise
        self.injectors = {name: self.served[name].runner.inject_faults(f)
                          for name, f in self._faults.items() if f.any_frame_faults}
        for name, f in self._faults.items():
            if f.usb_stall_prob and self.served[name].kind == "usb":
                self.served[name].extra.inject_stalls(f.usb_stall_prob, seed=scene.seed)
        adc_faults = self._faults.get("adc")
        self._clip_prob = adc_faults.clip_prob if adc_faults else 0.0
        self._clip_rng = np.random.default_rng(np.random.SeedSequence(scene.seed, spawn_key=(0xC11B,)))
        self.clipped_frames = 0  #: frames saturated by the clip_prob fault

    def _play_frames(self, mask: np.ndarray, tick_s: float, gate_delay_s: float,
                     t0s_s: Sequence[float]) -> list[FrameSamples]:
        """The samples of consecutive frames starting at ``t0s_s``, in one call of the RF world.

        The tables cannot be replaced during a run (table commands need an idle board), and
        the ADC plays a run of several frames only when it holds a single table (with
        several, ADC_TABLE_NEXT may switch at any frame and it plays one frame at a time),
        so one set of tick tables serves every frame of a call. A clip burst
        (``clip_prob``) is drawn per frame, in frame order.
        """
        n = mask.size
        line = self.adc.tick_line_table(t0s_s[0])  # the table id the clock master drives
        tables = TickTables(
            tick_period_s=tick_s, dac_code=self.modulator.codes_for_frame(n, line),
            element=self.switch.elements_for_frame(n, line), sample_mask=mask, gate_delay_s=gate_delay_s,
        )
        frames = self.world.synthesize_frames(tables, list(t0s_s))
        if self._clip_prob:
            frames = [self._saturate(s) if self._clip_rng.random() < self._clip_prob else s for s in frames]
        return frames

    def _frame_out(self) -> None:
        """A frame leaves the ADC board: the unplug-after-N-frames fault counts it."""
        self._frames_played += 1
        for name, f in self._faults.items():
            if f.unplug_after_frames and self._frames_played == f.unplug_after_frames:
                self.unplug(name, replug_after_s=f.replug_after_s)

    def _saturate(self, samples: FrameSamples) -> FrameSamples:
        """A burst drives the ADC into saturation for a quarter of the frame (clip_prob fault)."""
        codes = samples.codes.copy()
        n = codes.shape[0]
        start = int(self._clip_rng.integers(0, max(1, n - n // 4)))
        burst = codes[start:start + max(1, n // 4)]
        burst[:] = np.where(burst >= 0, 32767, -32768)
        self.clipped_frames += 1
        return FrameSamples(iq=(codes[:, 0] + 1j * codes[:, 1]).astype(np.complex64) / np.float32(32768),
                            codes=codes, clipped=True)

    def url(self, name: str) -> str:
        """Link URL of board ``name`` for :func:`drivers.links.open_link`."""
        return self.served[name].url

    def open_kwargs(self, name: str) -> dict[str, Any]:
        """Extra arguments of :func:`drivers.links.open_link` for board ``name`` (the USB backend)."""
        return dict(self.served[name].open_kwargs)

    # ------------------------------------------------------------------ faults
    def unplug(self, name: str, *, replug_after_s: float = 0.0) -> None:
        """Pull board ``name``'s cable: a USB device leaves the bus (host I/O fails with
        ENODEV); a serial or CAN board goes silent both ways. The board keeps its power,
        tables and run. It comes back after ``replug_after_s`` (0 = only by :meth:`replug`).
        """
        board = self.served[name]
        if name in self._unplugged:
            return
        self._unplugged.add(name)
        self.unplugs[name] += 1
        log.info("mock bench: %s unplugged (%s)", name, board.url)
        board.runner.detached = True  # from now on the board sends nothing
        if name in self.injectors:
            self.injectors[name].drop_held()
        if board.kind == "usb":
            # Pulled when the wire is idle: what the board sent before is read by the host
            # (a pty and ISO-TP deliver what is in flight anyway).
            board.extra.wait_in_drained(timeout_s=1.0)
            board.extra.unplug()
        if board.kind == "tcp":
            board.extra.unplug()  # the connection drops, as when a serial-over-TCP adapter loses power
        if replug_after_s > 0:
            timer = threading.Timer(replug_after_s, self.replug, args=(name,))
            timer.daemon = True
            timer.name = f"mock replug {name}"
            self._timers.append(timer)
            timer.start()

    def replug(self, name: str) -> None:
        """Plug board ``name`` back in (its URL is the same; the host must reopen it)."""
        if name not in self._unplugged or name not in self.served:
            return
        self._unplugged.discard(name)
        board = self.served[name]
        log.info("mock bench: %s plugged back in (%s)", name, board.url)
        if board.kind in ("usb", "tcp"):
            board.extra.replug()
        board.runner.detached = False

    def fault_counters(self) -> dict[str, dict[str, int]]:
        """Per board: what was done to its link (injected faults, unplugs)."""
        out = {}
        for name in BOARD_NAMES:
            counts = self.injectors[name].counters.as_dict() if name in self.injectors else {}
            counts["unplugs"] = self.unplugs[name]
            out[name] = counts
        return out

    def close(self) -> None:
        """Stop any run and every board's link."""
        for timer in self._timers:
            timer.cancel()
            if timer.is_alive() and timer is not threading.current_thread():
                timer.join(1.0)
        self.adc.stop_run()
        for board in self.served.values():
            board.stop()
        self.served.clear()

    def __enter__(self) -> "MockBench":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
