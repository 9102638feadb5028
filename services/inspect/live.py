"""What is on the bus right now: live services (``saguri ls``), messages on a key expression
(``saguri echo``) and their rates (``saguri hz``).

Zenoh callbacks only put (key, payload, receive time) on a queue; the caller's thread decodes
and prints, so a slow terminal never stalls a zenoh thread and no payload can end the process.
"""

from __future__ import annotations

import queue
import statistics
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import zenoh

from shared.contract import ContractError, codec, keys
from shared.contract import messages as m
from shared.errors import UsageError


def key_expr(expr: str, robot: str | None) -> str:
    """``expr`` as a key expression: a full one (``saguri/@v1/...``) as given, anything else
    relative to the robot's keys (``belief`` -> ``saguri/@v1/<robot>/belief``; robot ``*``
    when none is given). Raises ``UsageError`` naming a malformed expression."""
    expr = expr.strip()
    full = expr if expr.startswith(f"{keys.PREFIX}/") else \
        f"{keys.ROOT}/{robot or '*'}/{expr.strip('/')}"
    try:
        return str(zenoh.KeyExpr.autocanonize(full))
    except zenoh.ZError:
        raise UsageError(f"{expr!r} is not a valid key expression (e.g. 'belief', "
                         f"'features/*', 'saguri/@v1/sim/**')") from None


@dataclass
class Sample:
    key: str
    payload: bytes
    t_ns: int  # receive time, ns since the epoch


class Tap:
    """Subscribes to a key expression and hands its publications to one reader thread."""

    def __init__(self, bus, expr: str, maxsize: int = 10000):
        self.queue: queue.Queue[Sample] = queue.Queue(maxsize)
        self.dropped = 0
        self.handle = bus.subscribe(expr, self._on)

    def _on(self, key: str, payload: bytes) -> None:
        try:
            self.queue.put_nowait(Sample(key, payload, time.time_ns()))
        except queue.Full:
            self.dropped += 1

    def samples(self, deadline: float | None = None) -> Iterator[Sample]:
        """Samples as they come, until ``deadline`` (``time.monotonic``) if given."""
        while deadline is None or time.monotonic() < deadline:
            left = 0.2 if deadline is None else min(0.2, deadline - time.monotonic())
            try:
                yield self.queue.get(timeout=max(left, 0.001))
            except queue.Empty:
                continue

    def close(self) -> None:
        self.handle.undeclare()


def decode_sample(s: Sample) -> m.Message:
    """The contract message published on ``s.key``; ``ContractError`` names what is wrong."""
    try:
        spec = keys.parse(s.key).spec
    except keys.KeyExprError as e:
        raise ContractError("", str(e)) from None
    cls = m.MESSAGE_TYPES.get(spec.message)
    if cls is None:
        raise ContractError("", f"key kind {spec.kind!r} carries no published message")
    return codec.decode(s.payload, cls)


# -- saguri ls ------------------------------------------------------------------------------

@dataclass
class LiveService:
    robot: str
    service: str
    instance: str
    status: m.Status | None = None
    seen_ns: int = 0  # receive time of the last heartbeat

    def row(self, now_ns: int) -> dict:
        st = self.status
        return {"robot": self.robot, "service": self.service, "instance": self.instance,
                "state": st.state if st else "(no heartbeat)",
                "model_id": st.model_id if st else "",
                "uptime_s": round(st.uptime_s, 1) if st else None,
                "heartbeat_age_s": round((now_ns - self.seen_ns) / 1e9, 2) if st else None,
                "counters": dict(st.counters) if st else {},
                "versions": dict(st.versions) if st else {}}


def list_services(bus, robot: str | None, wait_s: float) -> list[LiveService]:
    """Every service holding a liveliness token (of ``robot``, or of every robot), with its
    latest heartbeat: waits until each one has sent one, at most ``wait_s`` seconds."""
    tap = Tap(bus, keys.status(robot or "*", "*"))
    try:
        found: dict[tuple[str, str, str], LiveService] = {}
        for token in bus.alive(keys.alive(robot or "*", "**"), timeout=2.0):
            parts = token.split("/")
            if len(parts) == 6:  # saguri/@v1/<robot>/alive/<service>/<instance>
                found[(parts[2], parts[4], parts[5])] = LiveService(parts[2], parts[4],
                                                                    parts[5])
        if found and wait_s > 0:
            for sample in tap.samples(time.monotonic() + wait_s):
                _note_status(found, sample)
                if all(s.status is not None for s in found.values()):
                    break
        while not tap.queue.empty():  # heartbeats already here: keep the latest
            _note_status(found, tap.queue.get_nowait())
    finally:
        tap.close()
    return sorted(found.values(), key=lambda s: (s.robot, s.service, s.instance))


def _note_status(found: dict, sample: Sample) -> None:
    try:
        st = decode_sample(sample)
    except ContractError:
        return
    entry = found.get((st.header.robot, st.service, st.instance))
    if entry is not None and sample.t_ns >= entry.seen_ns:
        entry.status, entry.seen_ns = st, sample.t_ns


# -- saguri hz ------------------------------------------------------------------------------

@dataclass
class Rate:
    """Arrival statistics of one key over a sliding window of receive times."""

    window: int = 100
    times: list[int] = field(default_factory=list)  # receive times, ns
    count: int = 0
    bytes: int = 0

    def add(self, t_ns: int, size: int) -> None:
        self.times.append(t_ns)
        del self.times[:-self.window - 1]
        self.count += 1
        self.bytes += size

    def stats(self) -> dict:
        gaps = [(b - a) / 1e9 for a, b in zip(self.times, self.times[1:], strict=False)]
        if not gaps:
            return {"count": self.count, "rate_hz": None}
        span = sum(gaps)
        return {"count": self.count,
                "rate_hz": round(len(gaps) / span, 3) if span > 0 else None,
                "min_s": round(min(gaps), 4), "max_s": round(max(gaps), 4),
                "std_s": round(statistics.pstdev(gaps), 4),
                "window": len(gaps), "mean_bytes": round(self.bytes / self.count)}
