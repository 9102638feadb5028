"""The one error type of the contract."""

from __future__ import annotations

from shared.errors import SaguriError


class ContractError(SaguriError, ValueError):
    """A message, key or value breaks the contract.

    ``field`` names the offending field as a dotted path from the message root (``""`` when the
    whole message is at fault, e.g. garbage bytes); ``code`` is a short machine-readable reason
    that error replies carry (``bad_request``, ``unknown_name``, ``too_large``, ...).
    """

    def __init__(self, field: str, message: str, code: str = "bad_request"):
        self.field = field
        self.code = code
        self.detail = message
        super().__init__(f"{field}: {message}" if field else message)
