"""The small bus interface services use, implemented by zenoh (``ZenohBus``) and in memory
(``MemoryBus``, for fast unit tests of services).

Payloads are bytes (the contract codec's output); callbacks receive plain Python values and
are called on the transport's threads: they must only enqueue.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from shared.errors import SaguriError


class QueryError(SaguriError, RuntimeError):
    """A query got no usable answer: nobody serves the key, the timeout passed, or the reply
    was an error (``code``/``field`` then say why)."""

    def __init__(self, message: str, code: str = "unavailable", field: str = ""):
        super().__init__(message)
        self.code = code
        self.field = field


class Handle(Protocol):
    def undeclare(self) -> None: ...


class IncomingQuery(Protocol):
    key: str
    payload: bytes

    def reply(self, payload: bytes) -> None: ...
    def drop(self) -> None: ...


class Bus(Protocol):
    def publish(self, key: str, payload: bytes) -> None: ...
    def subscribe(self, key_expr: str, callback: Callable[[str, bytes], None]) -> Handle: ...
    def serve(self, key: str, callback: Callable[[IncomingQuery], None]) -> Handle: ...
    def query(self, key: str, payload: bytes, timeout: float) -> list[bytes]: ...
    def token(self, key: str) -> Handle: ...
    def watch_alive(self, key_expr: str, callback: Callable[[str, bool], None]) -> Handle: ...
    def alive(self, key_expr: str, timeout: float = 1.0) -> list[str]: ...
    def close(self) -> None: ...
