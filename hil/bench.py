"""A bench opened from a config: boards connected, calibrated, tables uploaded, armed.

``Bench.open(config)`` works the same for the mock bench and for hardware: in mock mode
it first starts the mock boards (:mod:`hil.mockbench`, or with ``[mock] process =
"separate"`` a server process of their own, :mod:`hil.mockprocess`) and then opens their
link URLs through the very same drivers.
"""
from __future__ import annotations

import contextlib
import logging
import time
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from drivers.boards import ADCBoard, Modulator, RFSwitch
from drivers.boards.base import Board, CapabilityError
from drivers.errors import DeviceError, HandshakeError, LinkError, LinkTimeoutError
from drivers.tables import TableCapacityError
from firmware_protocol.messages import StatusRequest
from hil.calibration import calibrate_vf
from hil.config import BenchConfig, load_config
from hil.errors import ConfigError
from hil.schedule import Schedule
from hil.table_select import compile_tables
from hil.vf_table import VfTable

log = logging.getLogger(__name__)

BOARD_NAMES = ("modulator", "switch", "adc")
_DRIVERS = {"modulator": Modulator, "switch": RFSwitch, "adc": ADCBoard}

Progress = Callable[[str, int, int], None]


#: Which config key a board limit traces back to.
_KEY_OF_QUANTITY = {
    "sample rate": "timing.sample_rate_hz",
    "tick rate": "timing.sample_rate_hz",
    "gate delay": "timing.gate_delay_s",
    "block size": "timing.block_samples",
    "ticks per frame": "waveform (ticks per frame)",
}


@contextlib.contextmanager
def _config_key(key: str, source: str) -> Iterator[None]:
    """Re-raise a board capability violation as a ConfigError naming the config key."""
    try:
        yield
    except (CapabilityError, TableCapacityError) as exc:
        key = _KEY_OF_QUANTITY.get(getattr(exc, "quantity", ""), key)
        raise ConfigError(f"{key} (in {source}): {exc}") from exc


def preflight(cfg: BenchConfig) -> None:
    """Checks that need more than the config text, run before any board is started or sent a byte.

    :func:`hil.config.load_config` validates everything the file alone decides; in mock
    mode this adds the simulated world's limits (:func:`hil.mockbench.check_scene`) and the
    mock boards' capabilities (:func:`hil.mockbench.check_boards`), which ``hil.config``
    cannot import. :meth:`Bench.open` and ``hil acquire`` call it first. (On hardware the
    boards' capabilities are known only from their INFO replies: the drivers check them
    after HELLO/INFO, before any table is sent.)

    Raises
    ------
    ConfigError
        Naming the key, the rule and the config file.
    """
    if cfg.bench.is_mock:
        from hil.mockbench import check_boards, check_scene

        check_scene(cfg)
        check_boards(cfg)


def check_switch_settling(sched: Schedule, settle_time_s: float, *, source: str) -> None:
    """No sample may be taken before the RF switch has settled after changing element.

    Frames repeat back to back, so a change between the last and the first tick counts.
    Raises :class:`ConfigError` naming the first offending tick.
    """
    el = sched.element.astype(np.int16)
    n, tick = el.size, sched.tick_period_s
    switching = el != np.roll(el, 1)
    if not switching.any():
        return
    ticks = np.arange(n)
    # Last switching tick at or before each tick, reaching back into the previous frame.
    last = np.maximum.accumulate(np.where(switching, ticks, -1))
    last = np.where(last < 0, np.flatnonzero(switching)[-1] - n, last)
    since = (ticks - last) * tick + sched.gate_delay_s
    bad = np.flatnonzero(sched.sample_mask & (since < settle_time_s))
    if bad.size:
        k = int(bad[0])
        raise ConfigError(
            f"waveform.elements / timing.gate_delay_s (in {source}): the sample of tick {k} comes"
            f" {since[k]:g} s after the RF switch changed element at tick {int(last[k]) % n}, before the"
            f" switch's settle time of {settle_time_s:g} s; close the gate on ticks after a switch"
            f" (e.g. flyback_ticks) or raise the gate delay"
        )


class Bench:
    """The three boards of one bench, ready to acquire with :meth:`acquire`.

    Use :meth:`open`; close with :meth:`close` (or ``with``).

    Attributes
    ----------
    config : BenchConfig
    modulator, switch, adc : board drivers
    vf_table : VfTable
        The V-f characteristic the schedule was compiled with.
    schedule : Schedule
        What every run starts with (``tables[base_table]``).
    tables : list of Schedule
        Every table preloaded on the boards (id = index; one unless the waveform asks for
        per-frame selection, :mod:`hil.table_select`).
    base_table : int
    """

    def __init__(self, config: BenchConfig) -> None:
        self.config = config
        self.mock: Any = None
        self.modulator: Modulator | None = None
        self.switch: RFSwitch | None = None
        self.adc: ADCBoard | None = None
        self.vf_table: VfTable | None = None
        self.schedule: Schedule | None = None
        self.tables: list[Schedule] = []
        self.base_table = 0

    # ------------------------------------------------------------------ opening
    @classmethod
    def connect(cls, config: BenchConfig | str | None = None) -> "Bench":
        """Connect every board (starting the mock bench if asked) without calibrating or uploading.

        For tools that talk to the boards themselves (``hil calibrate``); close it as usual.
        """
        cfg = config if isinstance(config, BenchConfig) else load_config(config)
        bench = cls(cfg)
        try:
            bench._connect()
        except BaseException:
            bench.close()
            raise
        return bench

    @classmethod
    def open(cls, config: BenchConfig | str | None = None, *, progress: Progress | None = None) -> "Bench":
        """Connect every board, calibrate, compile the schedule, upload and arm.

        Parameters
        ----------
        config : BenchConfig, path or None
            None opens the built-in default mock bench.
        progress : callable, optional
            ``progress(stage, done, total)`` during calibration and upload.
        """
        cfg = config if isinstance(config, BenchConfig) else load_config(config)
        preflight(cfg)
        bench = cls(cfg)
        try:
            bench._connect()
            bench._prepare(progress)
        except BaseException:
            bench.close()
            raise
        return bench

    def _link(self, name: str) -> tuple[str, dict[str, Any]]:
        if self.mock is not None:
            return self.mock.url(name), self.mock.open_kwargs(name)
        return getattr(self.config.links, name), {}

    def _connect(self) -> None:
        cfg = self.config
        if cfg.bench.mode == "mock" and cfg.mock.process == "separate":
            from hil.mockprocess import MockServerProcess

            self.mock = MockServerProcess(cfg)  # every board on socket://127.0.0.1:PORT
        elif cfg.bench.mode == "mock":
            from hil.mockbench import start_mock_bench

            self.mock = start_mock_bench(cfg)
        for name, cls in _DRIVERS.items():
            url, kwargs = self._link(name)
            setattr(self, name, cls.open(url, **kwargs))
            log.info("%s: %s", name, url)

    def _prepare(self, progress: Progress | None) -> None:
        cfg = self.config
        mod, sw, adc = self.boards_checked()
        self.vf_table = self._vf_table(progress)
        self.tables, self.base_table = compile_tables(
            cfg.waveform, vf_table=self.vf_table, sample_rate_hz=cfg.timing.sample_rate_hz,
            gate_delay_s=cfg.timing.gate_delay_s,
        )
        self.schedule = sched = self.tables[self.base_table]
        n_array = len(cfg.array.positions_m)
        if sw.n_elements < n_array:
            raise ConfigError(
                f"array.positions_m lists {n_array} elements, the RF switch at {sw.url} has {sw.n_elements}"
            )
        if sched.element.max(initial=0) >= n_array:
            raise ConfigError(
                f"waveform selects element {int(sched.element.max())}, array.positions_m has {n_array} elements"
            )
        for table in self.tables:
            check_switch_settling(table, sw.info.settle_time_s, source=str(cfg.source))
        self._upload(BOARD_NAMES, progress)

    def _upload(self, names: tuple[str, ...], progress: Progress | None = None) -> None:
        """Configure boards ``names`` and upload their tables (CRC-checked at commit), select them."""
        cfg, sched = self.config, self.schedule
        assert sched is not None
        mod, sw, adc = self.boards_checked()
        rate = cfg.timing.sample_rate_hz
        src = str(cfg.source)
        if progress:
            progress("upload", 0, 3)
        tables = self.tables or [sched]
        if "modulator" in names:
            with _config_key("waveform (modulator DAC table)", src):
                mod.configure(idle_code=int(sched.dac_code[0]))
                for k, table in enumerate(tables):  # table k of every board: schedule k
                    mod.upload_codes(k, table.dac_code, tick_rate_hz=rate)
        if progress:
            progress("upload", 1, 3)
        if "switch" in names:
            with _config_key("waveform.elements (RF switch table)", src):
                sw.configure(idle_element=int(sched.element[0]))
                for k, table in enumerate(tables):
                    sw.upload_elements(k, table.element, tick_rate_hz=rate)
        if progress:
            progress("upload", 2, 3)
        if "adc" in names:
            with _config_key("timing", src):
                adc.configure(
                    sample_rate_hz=rate, gate_delay_s=cfg.timing.gate_delay_s, ticks_per_frame=sched.n_ticks,
                    frame_interval_s=cfg.bench.frame_interval_s, block_samples=cfg.timing.block_samples,
                )
            with _config_key("waveform (ADC gate table)", src):
                for k, table in enumerate(tables):
                    adc.upload_gate_mask(k, table.sample_mask)
        if progress:
            progress("upload", 3, 3)
        for name in names:
            getattr(self, name).select(self.base_table)

    # ------------------------------------------------------------------ recovery
    def unreachable(self) -> list[str]:
        """Boards whose link has failed or that do not answer a quick STATUS."""
        lost = []
        for name, board in self.boards.items():
            if board.client.failure is not None:
                lost.append(name)
                continue
            try:
                board.client.request(StatusRequest(), timeout=0.3, retries=1)
            except DeviceError:
                lost.append(name)
        return lost

    def reconnect(self, name: str, *, within_s: float) -> int:
        """Reopen board ``name``'s link, with backoff, until it answers HELLO again.

        The board's tables are uploaded again and checked (CRC at commit), as after a power
        cycle. Returns the number of attempts.

        Raises
        ------
        DeviceError
            The board did not come back within ``within_s`` seconds (the message names the
            board, its link and the last error).
        """
        cls = _DRIVERS[name]
        url, kwargs = self._link(name)
        old = getattr(self, name)
        if old is not None:
            try:
                old.close()
            except DeviceError as exc:  # the link is gone anyway
                log.info("closing %s's lost link: %s", name, exc)
        setattr(self, name, None)
        deadline = time.monotonic() + within_s
        delay, attempts = 0.05, 0
        while True:
            attempts += 1
            try:
                setattr(self, name, cls.open(url, **kwargs))
                break
            except HandshakeError:
                raise  # another board or firmware answers: no point in retrying
            except (LinkError, LinkTimeoutError) as exc:
                last = exc
            if time.monotonic() + delay > deadline:
                raise LinkError(f"{name} at {url} did not come back within {within_s:g} s"
                                f" ({attempts} attempts); last error: {last}") from last
            time.sleep(delay)
            delay = min(2 * delay, 1.0)
        getattr(self, name).abort()  # it may have kept running its tables while away
        self._upload((name,))
        return attempts

    def _vf_table(self, progress: Progress | None) -> VfTable:
        cal = self.config.calibration
        mod = self.boards_checked()[0]
        bits = mod.info.dac_bits
        if cal.mode == "counter":
            report = (lambda done, total: progress("calibration", done, total)) if progress else None
            return calibrate_vf(mod, points=cal.points, gate_time_s=cal.gate_time_s, progress=report)
        if cal.mode == "table":
            return VfTable(cal.codes, cal.freqs_hz, dac_bits=bits)
        if cal.mode == "file":
            from hil.vf_file import check_board, load_vf_file

            path = Path(cal.file)
            if not path.is_absolute() and Path(str(self.config.source)).is_file():
                path = Path(str(self.config.source)).parent / path
            table, doc = load_vf_file(path)
            check_board(doc, serial=mod.hello.serial if mod.hello else "", dac_bits=bits, path=path)
            return table
        return VfTable.linear(cal.f_min_hz, cal.f_max_hz, dac_bits=bits)

    def boards_checked(self) -> tuple[Modulator, RFSwitch, ADCBoard]:
        """The three drivers (raises if the bench is closed)."""
        if self.modulator is None or self.switch is None or self.adc is None:
            raise RuntimeError("the bench is not open")
        return self.modulator, self.switch, self.adc

    @property
    def boards(self) -> dict[str, Board]:
        return {n: b for n, b in (("modulator", self.modulator), ("switch", self.switch), ("adc", self.adc)) if b}

    # ------------------------------------------------------------------ running
    def acquire(self, n_frames: int | None = None, **kwargs: Any):
        """Run an acquisition session; see :func:`hil.acquisition.run_session`."""
        from hil.acquisition import run_session

        return run_session(self, self.config.bench.frames if n_frames is None else n_frames, **kwargs)

    def arm_all(self, n_frames: int) -> None:
        """Arm the followers first, then the clock master."""
        mod, sw, adc = self.boards_checked()
        for board in (adc, sw, mod):
            board.abort()  # a board left armed by an interrupted session would refuse ARM
        adc.drain()
        mod.arm(n_frames)
        sw.arm(n_frames)
        adc.arm(n_frames)

    def abort_all(self) -> list[str]:
        """ABORT every board; returns the errors of boards that did not answer."""
        errors = []
        for name, board in self.boards.items():
            try:
                board.abort()
            except Exception as exc:  # keep aborting the others, report all
                errors.append(f"{name}: {exc}")
        return errors

    def close(self) -> None:
        """Close every link, then stop the mock boards (if any); one failure stops none of the rest."""
        boards, mock = list(self.boards.values()), self.mock
        self.modulator = self.switch = self.adc = None
        self.mock = None
        errors = []
        for board in boards:
            try:
                board.close()
            except Exception as exc:  # keep closing the others
                errors.append(f"{board.url}: {exc}")
        if mock is not None:
            mock.close()
        if errors:
            log.warning("closing the bench: %s", "; ".join(errors))

    def __enter__(self) -> "Bench":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def hello_info(self) -> dict[str, dict[str, Any]]:
        """Each board's HELLO and capabilities (for the recording)."""
        return {name: board.describe() for name, board in self.boards.items()}

    @property
    def positions_m(self) -> np.ndarray:
        return np.asarray(self.config.array.positions_m, dtype=float)
