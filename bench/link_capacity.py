"""Sample throughput of each mock physical-layer stand-in (pty, pyusb backend, CAN virtual bus).

The figures behind the mock-mode link capacities in ``hil.config.rates`` (the data-rate
check at config load). For each link kind a writer thread plays the board: it sends
STREAM_BLOCK frames of CI16 samples through the device end of the stand-in, as the mock
ADC does; the main thread plays the host: it reads them through the real driver link
(``drivers.links.open_link``) and frame channel, as ``hil acquire`` does. The writer keeps
at most ``WINDOW`` blocks in flight beyond what the host has decoded, so the USB
stand-in's bounded FIFO never overflows and the figure is what the link delivers, not
what it drops. Blocks are the size the ADC driver uses on that link (8192 samples on
serial and USB, 2036 on CAN FD with 8 KiB ISO-TP packets).

Prints one line per link, then one JSON object on its last line: ``<kind>_sample_MBps``
(sample bytes, 1e6 B/s, received intact by the host) and ``<kind>_blocks``.

Usage: ``python bench/link_capacity.py [--seconds 3] [--kinds serial,usb,can,tcp]``
"""
from __future__ import annotations

import argparse
import json
import threading
import time

import numpy as np

from drivers.framing import FrameChannel
from drivers.links import open_link
from firmware_protocol import encode_frame, encode_stream, make_frame
from firmware_protocol.messages import SampleFormat, StreamBlock

#: Blocks in flight beyond what the host has decoded (well inside the USB FIFO's 4 MiB).
WINDOW = 8
BLOCK_SAMPLES = {"serial": 8192, "usb": 8192, "can": 2036, "tcp": 16375}


def _frames(n_samples: int, count: int) -> list:
    rng = np.random.default_rng(1)
    samples = rng.integers(-2048, 2048, size=2 * n_samples, dtype=np.int16).tobytes()
    return [make_frame(StreamBlock(stream_id=0, sample_format=int(SampleFormat.CI16), sample_count=n_samples,
                                   block_counter=k, first_sample_index=k * n_samples, samples=samples), seq=k)
            for k in range(count)]


def _stand_in(kind: str):
    """(device-side send function, host URL, open_link kwargs, closer)."""
    if kind == "serial":
        from mocks.phy.pty_end import PtyDeviceEnd

        end = PtyDeviceEnd()
        return (lambda f: end.write(encode_stream(f))), end.url, {}, end.close
    if kind == "tcp":
        from mocks.phy.tcp_end import TcpDeviceEnd

        end = TcpDeviceEnd()
        done = threading.Event()

        def serve() -> None:  # the board's runner accepts the host in read(); so does this
            while not done.is_set():
                end.read(0.05)

        threading.Thread(target=serve, daemon=True).start()

        def send(f) -> None:
            while not end.connected and not done.is_set():
                time.sleep(0.001)
            end.write(encode_stream(f))

        def close() -> None:
            done.set()
            end.close()

        return send, end.url, {}, close
    if kind == "usb":
        from mocks.phy.usb_backend import MockUsbBackend, MockUsbDevice

        backend = MockUsbBackend()
        device = MockUsbDevice(vid=0x1209, pid=0x4D00, serial_number="CAP-1")
        backend.add(device)
        url = "usb://1209:4d00?serial=CAP-1"
        return (lambda f: device.device_end.write(encode_stream(f))), url, {"usb_backend": backend}, \
            device.device_end.close
    from mocks.phy.can_isotp_end import CanIsotpDeviceEnd
    from mocks.serve import unique_can_channel

    end = CanIsotpDeviceEnd(interface="virtual", channel=unique_can_channel("capacity"), tx_id=0x621,
                            rx_id=0x620, fd=True)
    return (lambda f: end.send(encode_frame(f))), end.url, {}, end.close


def measure(kind: str, seconds: float) -> dict[str, float]:
    n = BLOCK_SAMPLES[kind]
    frames = _frames(n, 64)
    send, url, kwargs, close_end = _stand_in(kind)
    link = open_link(url, **kwargs)
    channel = FrameChannel(link)
    received = 0
    sent = 0
    stop = threading.Event()
    lock = threading.Condition()

    def board() -> None:
        nonlocal sent
        k = 0
        while not stop.is_set():
            with lock:
                lock.wait_for(lambda: sent - received < WINDOW or stop.is_set(), timeout=0.5)
                if stop.is_set():
                    return
                if sent - received >= WINDOW:
                    continue
            send(frames[k % len(frames)])
            k += 1
            with lock:
                sent += 1

    writer = threading.Thread(target=board, daemon=True)
    try:
        writer.start()
        while received < WINDOW:  # warm up: link open, stacks running
            got = channel.recv(1.0)
            with lock:
                received += len(got)
                lock.notify_all()
        start_count, t0 = received, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            got = channel.recv(0.5)
            with lock:
                received += len(got)
                lock.notify_all()
        elapsed = time.perf_counter() - t0
        blocks = received - start_count
    finally:
        stop.set()
        with lock:
            lock.notify_all()
        writer.join(2.0)
        link.close()
        close_end()
    assert channel.stats.error_count == 0, channel.stats
    return {"sample_MBps": blocks * n * 4 / elapsed / 1e6, "blocks": blocks}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--kinds", default="serial,usb,can,tcp")
    args = parser.parse_args()
    out: dict[str, float] = {}
    for kind in args.kinds.split(","):
        r = measure(kind, args.seconds)
        print(f"{kind:6s} {r['sample_MBps']:8.2f} MB/s of CI16 samples  ({r['blocks']} blocks of "
              f"{BLOCK_SAMPLES[kind]} samples in {args.seconds:g} s)")
        out[f"{kind}_sample_MBps"] = round(r["sample_MBps"], 3)
        out[f"{kind}_blocks"] = r["blocks"]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
