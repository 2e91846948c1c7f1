"""``hil mock serve --socketcand``: the mock bench's CAN bus served to other processes.

The RF switch is served on ISO-TP on a python-can virtual bus (classic CAN); a
:class:`~hil.socketcand.SocketcandServer` bridges that bus to socketcand clients under the
bus name :data:`BUS_NAME`. The host of a ``[bench] mode = "hardware"`` config then reaches
the switch with ``can://socketcand/bench?host=127.0.0.1&port=PORT&tx=0x610&rx=0x611`` and
sends its ARS 408 object list to the same bus (``[output.can] interface = "socketcand"``),
where any python-can program (``python -m can.viewer -i socketcand -c bench --bus-kwargs
host=127.0.0.1 port=PORT``) sees both, as a vehicle ECU's software would on a HIL rig.
"""
from __future__ import annotations

from urllib.parse import parse_qs, urlsplit

import can

from hil.socketcand import SocketcandServer

__all__ = ["BUS_NAME", "MockCanBus"]

#: The name socketcand clients open (``< open bench >``; python-can's ``channel``).
BUS_NAME = "bench"


class MockCanBus:
    """Serve the virtual CAN bus a mock board's ``can://virtual/...`` URL names, over socketcand.

    Parameters
    ----------
    board_url : str
        The mock board's host URL (``can://virtual/CHANNEL?tx=..&rx=..``).
    port : int
        TCP port of the socketcand server on 127.0.0.1 (0: a free one).
    """

    def __init__(self, board_url: str, *, port: int = 0) -> None:
        parts = urlsplit(board_url)
        interface, _, channel = (parts.netloc + parts.path).partition("/")
        if parts.scheme != "can" or interface != "virtual" or not channel:
            raise ValueError(f"expected a can://virtual/CHANNEL URL of a mock board, got {board_url!r}")
        self._query = {k: v[-1] for k, v in parse_qs(parts.query).items() if k in ("tx", "rx", "ext")}
        self._bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        try:
            self.server = SocketcandServer({BUS_NAME: self._bus}, port=port)
        except BaseException:
            self._bus.shutdown()
            raise

    @property
    def port(self) -> int:
        """The socketcand server's TCP port on 127.0.0.1."""
        return self.server.port

    def bus_url(self) -> str:
        """``can://socketcand/bench?host=127.0.0.1&port=PORT``: the bus, for ``[output.can]`` and tools."""
        return f"can://socketcand/{BUS_NAME}?host={self.server.host}&port={self.port}"

    def board_url(self) -> str:
        """The board's link URL through socketcand (its ISO-TP ids appended to :meth:`bus_url`)."""
        return self.bus_url() + "".join(f"&{k}={v}" for k, v in self._query.items())

    def close(self) -> None:
        """Disconnect the clients, stop serving, leave the bus."""
        try:
            self.server.close()
        finally:
            self._bus.shutdown()
