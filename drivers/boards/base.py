"""What every board driver shares: opening, HELLO, capabilities, run control."""
from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from drivers.client import Client
from drivers.errors import DeviceError
from drivers.links import open_link
from drivers.tables import upload_table
from firmware_protocol.messages import (
    AbortRequest,
    ArmRequest,
    BoardKind,
    DeviceState,
    HelloResponse,
    StatusRequest,
    StatusResponse,
    TableSelectRequest,
)


class CapabilityError(DeviceError, ValueError):
    """A request exceeds what the board announced it can do; nothing was sent.

    Also a ``ValueError``: the bad value came from the caller (usually the config).
    ``quantity`` names what was out of range ("sample rate", "gate delay", ...).
    """

    def __init__(self, message: str, *, quantity: str = "") -> None:
        super().__init__(message)
        self.quantity = quantity


class Board:
    """Base of the board drivers.

    Parameters
    ----------
    client : Client
        A client on the board's link; :meth:`open` makes one from a URL.
    """

    KIND: ClassVar[BoardKind] = BoardKind.UNKNOWN
    NAME: ClassVar[str] = "board"

    def __init__(self, client: Client) -> None:
        self.client = client
        self.hello: HelloResponse | None = None
        self.info: Any = None

    @classmethod
    def open(cls, url: str, *, timeout: float = 1.0, retries: int = 2, strict_schema: bool = True, **link_kwargs: Any):
        """Open the link at ``url``, say HELLO, check the board kind, read its capabilities."""
        client = Client(open_link(url, **link_kwargs), timeout=timeout, retries=retries)
        board = cls(client)
        try:
            board.connect(strict_schema=strict_schema)
        except BaseException:
            client.close()
            raise
        return board

    @property
    def url(self) -> str:
        return self.client.url

    def connect(self, *, strict_schema: bool = True) -> HelloResponse:
        """HELLO (checking the board kind) and the board's INFO request."""
        self.hello = self.client.connect(expect_kind=self.KIND, strict_schema=strict_schema)
        self.info = self.read_info()
        return self.hello

    def read_info(self) -> Any:
        """The board's capability message (overridden per board)."""
        return None

    def describe(self) -> dict[str, Any]:
        """HELLO and capabilities as plain values (for recordings and reports)."""
        from dataclasses import asdict

        out: dict[str, Any] = {"url": self.url}
        if self.hello is not None:
            out.update(asdict(self.hello))
        if self.info is not None:
            out.update({f"info_{k}": v for k, v in asdict(self.info).items()})
        return out

    def _limit(self, what: str, value: float, lo: float, hi: float, unit: str = "") -> None:
        if not lo <= value <= hi:
            raise CapabilityError(
                f"{self.NAME} at {self.url}: {what} = {value:g}{unit} outside the board's range {lo:g}..{hi:g}{unit}",
                quantity=what,
            )

    def upload(self, table_id: int, entries: np.ndarray, *, table_kind: int) -> int:
        """Upload and commit one table (capacity checked against HELLO first); returns its CRC."""
        return upload_table(self.client, table_id, entries, table_kind=table_kind)

    def select(self, table_id: int) -> None:
        self.client.request(TableSelectRequest(table_id=table_id))

    def arm(self, n_frames: int = 1) -> DeviceState:
        return DeviceState(self.client.request(ArmRequest(n_frames=n_frames)).state)

    def abort(self) -> DeviceState:
        return DeviceState(self.client.request(AbortRequest()).state)

    def status(self) -> StatusResponse:
        return self.client.request(StatusRequest())

    def close(self) -> None:
        self.client.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
