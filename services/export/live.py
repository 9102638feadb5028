"""A live Foxglove view (``viewer.outputs = ["foxglove"]``): a Foxglove WebSocket server (the
``foxglove-sdk`` one) carrying the topics, JSON Schemas and images of ``saguri export --to
foxglove`` as the messages arrive. Open Foxglove, "Open connection", Foxglove WebSocket,
``ws://127.0.0.1:8765``."""

from __future__ import annotations

from collections import Counter

import foxglove

from services.export.foxglove import Channels, write_message
from shared.contract import messages as m
from shared.errors import SaguriError


class FoxgloveServerError(SaguriError, RuntimeError):
    """The WebSocket server could not start (its port in use, ...)."""


class FoxgloveLive:
    def __init__(self, host: str, port: int, name: str = "saguri"):
        self.context = foxglove.Context()
        self.channels = Channels(self.context)
        self.counts: Counter = Counter()
        try:
            self.server = foxglove.start_server(name=name, host=host, port=port,
                                                context=self.context)
        except RuntimeError as e:  # FoxgloveError: the bind failed
            raise FoxgloveServerError(f"viewer: the Foxglove WebSocket server cannot listen "
                                      f"on {host}:{port}: {e}") from None
        self.url = f"ws://{host}:{self.server.port}"

    def log(self, key: str, msg: m.Message, t_ns: int) -> None:
        write_message(self.channels, key, t_ns, msg, self.counts)

    def stop(self) -> None:
        self.server.stop()
