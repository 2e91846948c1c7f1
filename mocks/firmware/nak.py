"""How a mock handler refuses a request."""
from __future__ import annotations


class NakReply(Exception):
    """Raised inside a mock handler: the board answers with a NAK of ``code``."""

    def __init__(self, code: int, detail: int, text: str) -> None:
        super().__init__(text)
        self.code = int(code)
        self.detail = int(detail)
        self.text = text
