"""What `saguri demo` shows while it runs (without -v): a bar of the processes becoming ready
and a bar of the episodes, each with its total, on stderr."""

from __future__ import annotations

import queue
import sys
import threading

from tqdm import tqdm

from shared.contract import decode, keys
from shared.contract import messages as m
from shared.errors import SaguriError


def episode_total(world: str, data: str, objects: tuple[str, ...]) -> int:
    """How many episodes the sim driver will run: one per object given, else one per object
    of the world's default split (what ``episode.objects = []`` runs)."""
    if objects:
        return len(objects)
    from shared.agentconfig import WorldConfig
    from sim.worlds import make_world

    return len(make_world(WorldConfig(kind=world, data=data)).object_ids())


def _bar(desc: str, total: int, unit: str, enabled: bool) -> tqdm:
    return tqdm(desc=desc, total=total, unit=unit, disable=not enabled, file=sys.stderr,
                dynamic_ncols=True, leave=True)


class LaunchBar:
    """Advanced by the launcher's ``on_ready`` as each process becomes ready."""

    def __init__(self, n_processes: int, enabled: bool = True):
        self.bar = _bar("demo: starting", n_processes, "process", enabled)

    def ready(self, name: str) -> None:
        self.bar.set_postfix_str(name, refresh=False)
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()


class EpisodeBar:
    """One step per episode that ends, with the object and how it ended (episode events from
    the bus: the zenoh callback only enqueues, a thread of its own updates the bar)."""

    def __init__(self, bus, robot: str, total: int, enabled: bool = True):
        self.bar = _bar("demo: episodes", total, "episode", enabled)
        self.inbox: queue.Queue = queue.Queue()
        self._sub = bus.subscribe(keys.episode(robot), lambda _k, p: self.inbox.put(p))
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while (payload := self.inbox.get()) is not None:
            try:
                ev = decode(payload, m.EpisodeEvent)
            except SaguriError:
                continue  # the collector reports what it cannot decode
            if ev.event == "end":
                how = f"ABNORMAL {ev.abnormal}" if ev.abnormal else ev.reason
                self.bar.set_postfix_str(f"{ev.object_id}: {how}", refresh=False)
                self.bar.update(1)
            elif ev.event == "start":
                self.bar.set_postfix_str(ev.object_id)

    def close(self) -> None:
        self.inbox.put(None)
        self._thread.join(2)
        self.bar.close()
