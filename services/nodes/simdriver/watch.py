"""Which awaited services are present, and which came back, from their liveliness tokens.

Tokens are ``alive/<service>/<instance>``. Zenoh threads only queue the token events
(``on_alive``); the sim driver's loop applies them (``update``), which returns the services
that rejoined since the last ``synced`` -- an instance whose token vanished and came back, or
one not present then (a restart under the same instance name shows as both). Services not in
``needs`` (the observer, the recorder) are tracked for ``ready`` only.
"""

from __future__ import annotations

import logging
import queue

log = logging.getLogger("saguri.simdriver")
STATEFUL = ("features", "inference", "planner")  # whose state an episode feeds


class ServiceWatch:
    def __init__(self, wait_for, needs=STATEFUL):
        self.wait_for = tuple(wait_for)
        self.needs = {s for s in needs if s in self.wait_for}
        self.present: dict[str, str] = {}  # token key -> service
        self._events: queue.SimpleQueue = queue.SimpleQueue()
        self._left: set[str] = set()  # needed services that lost a token since synced
        self._known: set[str] = set()  # token keys present at the last synced
        self._rejoined: set[str] = set()

    def on_alive(self, key: str, alive: bool) -> None:
        self._events.put((key, alive))  # zenoh thread: only enqueue

    def services(self) -> set[str]:
        return set(self.present.values())

    def ready(self) -> bool:
        have = self.services()
        return all(s in have for s in self.wait_for)

    def update(self) -> set[str]:
        """Apply the queued token events; the needed services that rejoined since the last
        ``synced`` and are present now (cleared by ``synced``)."""
        while True:
            try:
                key, alive = self._events.get_nowait()
            except queue.Empty:
                break
            parts = key.split("/")
            service = parts[-2] if len(parts) >= 2 else ""
            if alive:
                self.present[key] = service
                if service in self.needs and (key not in self._known or service in self._left):
                    self._rejoined.add(service)
            elif self.present.pop(key, None) is not None and service in self.needs:
                self._left.add(service)
                self._known.discard(key)
                log.warning("%s left (its token %s vanished)", service, key)
        have = self.services()
        return {s for s in self._rejoined if s in have}

    def synced(self) -> None:
        """Every present service has what it needs (an episode started or resumed)."""
        self._known = set(self.present)
        self._left.clear()
        self._rejoined.clear()

    def missing(self) -> list[str]:
        have = self.services()
        return [s for s in self.wait_for if s not in have]
