"""CAN link: one protocol frame per ISO-TP message (ISO 15765-2) over python-can.

URL (parsed elsewhere, kept here for messages): ``can://INTERFACE/CHANNEL?tx=0x600&rx=0x601``
with optional ``fd=1``, ``ext=1`` (29-bit identifiers) and ``bitrate=500000``.

The link opens a python-can bus (or uses one passed in), and runs a can-isotp
:class:`isotp.TransportLayer` in its own threads with normal addressing. Defaults suit a
bench link: ``stmin = 0`` and ``blocksize = 0`` (the receiver asks for the whole message in
one burst), 8-byte frames on classic CAN and 64-byte frames on CAN FD. Messages longer
than 4095 bytes use the ISO 15765-2:2016 escape sequence (32-bit length in the First
Frame), which can-isotp selects by itself.

Measured on python-can's ``virtual`` interface (same process, 2 cores, both ends in
Python, CPU-bound in can-isotp and python-can per frame): 8 KiB packets, each acknowledged,
at about 0.23 MB/s on classic CAN and 1.9 MB/s on CAN FD; a 4-byte request/response round
trip in about 0.5 ms. A 65,536-entry uint16 table (128 KiB) uploads through the client in
about 0.5 s (classic) or 0.08 s (FD).
"""
from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Mapping
from typing import Any

import can
import isotp

from drivers.errors import DeviceNotFoundError, LinkError, LinkTimeoutError
from drivers.links.base import PacketLink

log = logging.getLogger(__name__)

#: ISO-TP payload bytes per CAN frame: classic CAN and CAN FD.
CLASSIC_FRAME_LENGTH = 8
FD_FRAME_LENGTH = 64

#: Poll period of the stack's threads (s). Bounds how long close() waits for them; it does
#: not limit throughput or latency (reads block and a send wakes the stack at once).
READ_TIMEOUT = 0.02
#: How long python-can may block on one CAN frame (s) before the link reports a fault.
FRAME_SEND_TIMEOUT = 0.2

# ISO-TP errors that end our own transmission (the others concern reception).
_TX_ERRORS = (
    isotp.FlowControlTimeoutError,
    isotp.OverflowError,
    isotp.UnsupportedWaitFrameError,
    isotp.MaximumWaitFrameReachedError,
)
# python-can and OS errors meaning "no such bus/adapter" rather than a bad argument.
_NOT_FOUND_ERRORS = (can.CanInterfaceNotImplementedError, can.CanInitializationError,
                     NotImplementedError, OSError)


def isotp_params(*, fd: bool, max_packet: int, overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The can-isotp parameters of a bench link.

    Parameters
    ----------
    fd : bool
        CAN FD (64-byte frames) instead of classic CAN (8-byte frames, padded to 8).
    max_packet : int
        Largest message to accept (``max_frame_size``), in bytes.
    overrides : mapping, optional
        can-isotp parameters replacing the defaults (``stmin``, ``blocksize``,
        ``bitrate_switch``, ``rx_flowcontrol_timeout``, ...).

    Returns
    -------
    dict
        Parameters for :class:`isotp.TransportLayer`.
    """
    params: dict[str, Any] = {
        "stmin": 0,
        "blocksize": 0,
        "wftmax": 0,
        "can_fd": fd,
        "tx_data_length": FD_FRAME_LENGTH if fd else CLASSIC_FRAME_LENGTH,
        # classic CAN: pad every frame to 8 bytes, as most ECUs expect; FD pads by itself
        "tx_data_min_length": None if fd else CLASSIC_FRAME_LENGTH,
        "max_frame_size": max_packet,
        "blocking_send": True,
    }
    params.update(overrides or {})
    return params


class CanIsotpLink(PacketLink):
    """A :class:`PacketLink` carrying one packet per ISO-TP message on a CAN bus.

    Parameters
    ----------
    url : str
        The link URL, named in every error message.
    interface, channel : str
        python-can interface name (``"socketcan"``, ``"pcan"``, ``"virtual"``, ...) and
        channel (``"can0"``, ...).
    tx_id, rx_id : int
        CAN identifiers the host sends on and listens to (the board's rx and tx).
    fd : bool
        Open the bus in CAN FD mode and send 64-byte frames.
    extended_id : bool
        29-bit identifiers (``Normal_29bits`` addressing) instead of 11-bit.
    bitrate : int, optional
        Nominal bit rate in bit/s, passed to python-can when given.
    max_packet : int
        Largest packet sent or accepted, in bytes (ISO-TP allows up to 2**32 - 1).
    bus_kwargs : mapping, optional
        Further keyword arguments for :func:`can.Bus` (e.g. ``data_bitrate``).
    bus : can.BusABC, optional
        An open bus to use instead of opening one. The link then does not own it: it
        reads it through a :class:`can.Notifier` (the bus's existing one if it has one)
        so other users still see every message, and it does not shut the bus down.
    isotp_params : mapping, optional
        can-isotp parameters replacing the defaults of :func:`isotp_params`.
    send_timeout : float
        Longest time one packet may take to send, in seconds.

    Attributes
    ----------
    stats : dict of str to int
        Counters (a snapshot): packets and bytes each way, ``isotp_errors`` and one counter
        per ISO-TP error class (e.g. ``WrongSequenceNumberError``), ``can_errors``
        (python-can failures) and ``error_frames``. A broken reassembly drops only that
        packet; it is counted and logged here.

    Raises
    ------
    DeviceNotFoundError
        python-can cannot open the bus (unknown interface, no such channel or adapter).
    LinkError
        python-can refuses the bus arguments, or the ISO-TP stack does not start.
    ValueError
        An identifier, ``max_packet``, ``send_timeout`` or ISO-TP parameter is invalid.
    """

    def __init__(
        self,
        url: str,
        *,
        interface: str,
        channel: str,
        tx_id: int,
        rx_id: int,
        fd: bool = False,
        extended_id: bool = False,
        bitrate: int | None = None,
        max_packet: int = 8192,
        bus_kwargs: Mapping[str, Any] | None = None,
        bus: can.BusABC | None = None,
        isotp_params: Mapping[str, Any] | None = None,
        send_timeout: float = 5.0,
    ) -> None:
        super().__init__(url)
        params = _checked_params(url, tx_id, rx_id, extended_id, fd, max_packet, send_timeout, isotp_params)
        self.max_packet = max_packet
        self._rx_id, self._extended_id = rx_id, extended_id
        self._send_timeout = send_timeout
        self._stats = dict.fromkeys(("packets_sent", "bytes_sent", "packets_received", "bytes_received",
                                     "isotp_errors", "can_errors", "error_frames"), 0)
        self._stats_lock = threading.Lock()
        self._send_lock = threading.Lock()  # ISO-TP sends one message at a time
        self._tx_error: Exception | None = None  # why the current send failed
        self._tx_error_set = threading.Event()
        self._can_tx_fault: can.CanError | None = None
        self._can_rx_fault: can.CanError | None = None
        self._rx_queue: queue.SimpleQueue[can.Message] | None = None
        self._notifier: can.Notifier | None = None
        self._own_notifier = False
        self._listener: _Listener | None = None

        self._owns_bus = bus is None
        self._bus = bus if bus is not None else _open_bus(url, interface, channel, fd, bitrate, bus_kwargs)
        try:
            self._attach_reader()
            addressing = isotp.AddressingMode.Normal_29bits if extended_id else isotp.AddressingMode.Normal_11bits
            try:
                self._stack = isotp.TransportLayer(
                    rxfn=self._rx_frame, txfn=self._tx_frame,
                    address=isotp.Address(addressing, txid=tx_id, rxid=rx_id),
                    error_handler=self._on_isotp_error,
                    params=params,
                    read_timeout=READ_TIMEOUT,
                )
            except ValueError as exc:  # can-isotp's parameter validation
                raise ValueError(f"{url}: bad can-isotp parameters: {exc}") from exc
            try:
                self._stack.start()
            except RuntimeError as exc:  # can-isotp stops what it started before raising
                raise LinkError(f"the ISO-TP stack of {url} did not start: {exc}") from exc
        except BaseException:
            self._release(stack_started=False)
            raise
        self._threads = [t for t in (self._stack.main_thread, self._stack.relay_thread) if t is not None]

    # -- public --------------------------------------------------------------------------------

    @property
    def stats(self) -> dict[str, int]:
        """A snapshot of the link's counters (see the class docstring)."""
        with self._stats_lock:
            return dict(self._stats)

    # -- PacketLink hooks ----------------------------------------------------------------------

    def _send(self, packet: bytes) -> None:
        with self._send_lock:
            self._tx_error = None
            self._tx_error_set.clear()
            self._can_tx_fault = None
            try:
                self._stack.send(packet, send_timeout=self._send_timeout)
            except isotp.BlockingSendTimeout as exc:
                self._stack.stop_sending()  # do not let the late message go out after we gave up
                raise LinkTimeoutError(
                    f"sending {len(packet)} bytes on {self.url} did not complete within"
                    f" {self._send_timeout} s{self._fault_suffix()}"
                ) from exc
            except isotp.BlockingSendFailure as exc:
                # can-isotp may end the send just before it reports why (overflow)
                self._tx_error_set.wait(0.05)
                reason = self._tx_error
                text = f"sending {len(packet)} bytes on {self.url} failed{self._fault_suffix()}"
                if isinstance(reason, isotp.FlowControlTimeoutError) and self._can_tx_fault is None:
                    raise LinkTimeoutError(f"{text}: is the device on the bus?") from exc
                raise LinkError(text) from exc
            if self._can_tx_fault is not None:  # a frame was lost: the receiver will drop it all
                raise LinkError(f"sending {len(packet)} bytes on {self.url} failed{self._fault_suffix()}")
        self._count(packets_sent=1, bytes_sent=len(packet))

    def _recv(self, timeout: float) -> bytes | None:
        fault, self._can_rx_fault = self._can_rx_fault, None
        if fault is not None:
            raise LinkError(f"receiving on {self.url} failed: python-can: {fault}")
        packet = self._stack.recv(block=True, timeout=timeout)
        if packet is None:
            return None
        self._count(packets_received=1, bytes_received=len(packet))
        return bytes(packet)

    def _close(self) -> None:
        self._release(stack_started=True)

    # -- CAN side (called from the stack's threads) --------------------------------------------

    def _rx_frame(self, timeout: float) -> isotp.CanMessage | None:
        try:
            if self._rx_queue is not None:
                msg = self._rx_queue.get(timeout=timeout)
            else:
                msg = self._bus.recv(timeout)
        except queue.Empty:
            return None
        except can.CanError as exc:
            self._on_can_rx_error(exc)
            time.sleep(max(timeout, READ_TIMEOUT))  # a dead bus fails at once: do not spin
            return None
        if msg is None or msg.is_remote_frame:
            return None
        if msg.is_error_frame:
            self._count(error_frames=1)
            return None
        return isotp.CanMessage(arbitration_id=msg.arbitration_id, data=msg.data, extended_id=msg.is_extended_id,
                                is_fd=msg.is_fd, bitrate_switch=msg.bitrate_switch)

    def _tx_frame(self, msg: isotp.CanMessage) -> None:
        frame = can.Message(arbitration_id=msg.arbitration_id, data=msg.data, is_extended_id=msg.is_extended_id,
                            is_fd=msg.is_fd, bitrate_switch=msg.bitrate_switch)
        try:
            self._bus.send(frame, timeout=FRAME_SEND_TIMEOUT)
        except can.CanError as exc:
            # Raising here would kill the stack's thread; record it and let _send report it.
            first = self._can_tx_fault is None
            self._can_tx_fault = exc
            self._count(can_errors=1)
            if first:
                log.error("%s: python-can could not send a frame: %s", self.url, exc)

    def _on_can_rx_error(self, exc: can.CanError) -> None:
        first = self._can_rx_fault is None
        self._can_rx_fault = exc
        self._count(can_errors=1)
        if first:
            log.error("%s: python-can could not receive: %s", self.url, exc)

    def _on_isotp_error(self, exc: Exception) -> None:
        if isinstance(exc, _TX_ERRORS):
            self._tx_error = exc
            self._tx_error_set.set()
        self._count(isotp_errors=1, **{type(exc).__name__: 1})
        log.warning("%s: ISO-TP %s: %s", self.url, type(exc).__name__, exc)

    # -- helpers -------------------------------------------------------------------------------

    def _count(self, **increments: int) -> None:
        with self._stats_lock:
            for key, n in increments.items():
                self._stats[key] = self._stats.get(key, 0) + n

    def _fault_suffix(self) -> str:
        if self._can_tx_fault is not None:
            return f": python-can: {self._can_tx_fault}"
        if self._tx_error is not None:
            return f": ISO-TP {type(self._tx_error).__name__}: {self._tx_error}"
        return ""

    def _attach_reader(self) -> None:
        """Read our frames: straight from an owned bus, or through a notifier if shared."""
        mask = 0x1FFFFFFF if self._extended_id else 0x7FF
        if self._owns_bus:  # in the adapter or kernel where it can, in python-can otherwise
            try:
                self._bus.set_filters([{"can_id": self._rx_id, "can_mask": mask, "extended": self._extended_id}])
            except can.CanError as exc:
                raise LinkError(f"cannot set the receive filter of {self.url}: python-can: {exc}") from exc
            return
        self._rx_queue = queue.SimpleQueue()
        self._listener = _Listener(self)
        existing = can.Notifier.find_instances(self._bus)
        if existing:
            self._notifier = existing[0]
            self._notifier.add_listener(self._listener)
        else:
            try:
                self._notifier = can.Notifier(self._bus, [self._listener], timeout=READ_TIMEOUT)
            except ValueError as exc:
                raise LinkError(f"cannot read the bus passed in for {self.url}: {exc}") from exc
            self._own_notifier = True

    def _release(self, *, stack_started: bool) -> None:
        """Stop the stack and its threads, detach from the notifier, shut an owned bus down."""
        if stack_started:
            self._stack.stop()
            alive = [t.name for t in self._threads if t.is_alive()]
            if alive:
                log.error("%s: ISO-TP threads still running after close: %s", self.url, alive)
        if self._notifier is not None:
            if self._own_notifier:
                self._notifier.stop(timeout=1.0)
            else:
                try:
                    self._notifier.remove_listener(self._listener)  # type: ignore[arg-type]
                except ValueError:
                    pass  # the notifier's owner already cleared its listeners
            self._notifier = None
        if self._owns_bus:
            try:
                self._bus.shutdown()
            except (can.CanError, OSError) as exc:
                log.warning("%s: shutting the CAN bus down failed: %s", self.url, exc)


class _Listener(can.Listener):
    """Takes the link's frames off a shared bus's notifier."""

    def __init__(self, link: CanIsotpLink) -> None:
        self._link = link
        self._rx_id, self._extended = link._rx_id, link._extended_id  # noqa: SLF001

    def on_message_received(self, msg: can.Message) -> None:
        if msg.is_error_frame or (msg.arbitration_id == self._rx_id and msg.is_extended_id == self._extended):
            self._link._rx_queue.put(msg)  # type: ignore[union-attr]  # noqa: SLF001

    def on_error(self, exc: Exception) -> None:
        # Handling the error keeps the notifier reading (also one the bus's owner made);
        # a dead bus fails at once, so pause to keep its thread from spinning.
        if isinstance(exc, can.CanError):
            self._link._on_can_rx_error(exc)  # noqa: SLF001
        else:
            log.error("%s: error while reading the CAN bus: %r", self._link.url, exc)
        time.sleep(READ_TIMEOUT)


def _open_bus(url: str, interface: str, channel: str, fd: bool, bitrate: int | None,
              bus_kwargs: Mapping[str, Any] | None) -> can.BusABC:
    kwargs = dict(bus_kwargs or {})
    clash = sorted({"interface", "channel", "fd", "bitrate"} & kwargs.keys())
    if clash:
        raise ValueError(f"{url}: bus_kwargs may not set {clash}; use the keyword arguments")
    if not channel:
        raise DeviceNotFoundError(f"cannot open CAN bus for {url}: no channel given for interface {interface!r}")
    kwargs.update(interface=interface, channel=channel, fd=fd)
    if bitrate is not None:
        kwargs["bitrate"] = bitrate
    where = f"interface {interface!r}, channel {channel!r}"
    try:
        return can.Bus(**kwargs)
    except _NOT_FOUND_ERRORS as exc:
        raise DeviceNotFoundError(f"cannot open CAN bus for {url} ({where}): python-can: {exc}") from exc
    except (can.CanError, ValueError, TypeError) as exc:
        raise LinkError(f"cannot open CAN bus for {url} ({where}): python-can: {exc}") from exc


def _checked_params(url: str, tx_id: int, rx_id: int, extended_id: bool, fd: bool, max_packet: int,
                    send_timeout: float, overrides: Mapping[str, Any] | None) -> dict[str, Any]:
    """Validate the link's arguments (before any bus is opened); return the ISO-TP parameters."""
    id_limit = 0x1FFFFFFF if extended_id else 0x7FF
    for name, value in (("tx_id", tx_id), ("rx_id", rx_id)):
        if not 0 <= value <= id_limit:
            raise ValueError(f"{url}: {name} 0x{value:X} is outside 0..0x{id_limit:X}"
                             f" ({'29' if extended_id else '11'}-bit identifiers)")
    if tx_id == rx_id:
        raise ValueError(f"{url}: tx_id and rx_id are both 0x{tx_id:X}; they must differ")
    if not 1 <= max_packet <= 0xFFFFFFFF:
        raise ValueError(f"{url}: max_packet {max_packet} is outside 1..{0xFFFFFFFF} bytes (ISO-TP limit)")
    if not send_timeout > 0:
        raise ValueError(f"{url}: send_timeout must be > 0 s, got {send_timeout!r}")
    if overrides and "blocking_send" in overrides:
        raise ValueError(f"{url}: isotp_params may not set blocking_send (the link waits for each send)")
    params = isotp_params(fd=fd, max_packet=max_packet, overrides=overrides)
    unknown = sorted(set(params) - set(isotp.TransportLayer.Params.__slots__))
    if unknown:
        raise ValueError(f"{url}: unknown can-isotp parameters {unknown}")
    if params["max_frame_size"] < max_packet:
        raise ValueError(f"{url}: max_frame_size {params['max_frame_size']} is below max_packet {max_packet}")
    return params
