"""Heartbeats in a recording: a long run's messages are mostly ``Status`` heartbeats (one per
service per second), so the recorder keeps one per service instance per ``period_s``, plus
every heartbeat whose state changed (a service starting, done or stopping)."""

from __future__ import annotations

import msgspec

from shared.contract import ContractError, keys
from shared.contract.limits import check_structure


class _Beat(msgspec.Struct):
    instance: str = ""
    state: str = ""


_beat = msgspec.msgpack.Decoder(_Beat)


class StatusThrottle:
    def __init__(self, period_s: float):
        self.period_ns = int(period_s * 1e9)  # 0: keep every heartbeat
        self._last: dict[tuple[str, str], tuple[int, str]] = {}  # -> (time kept, state)

    def keep(self, key: str, payload: bytes, t_ns: int) -> bool:
        """Whether the publication ``payload`` on ``key`` received at ``t_ns`` is recorded
        (everything but a heartbeat is)."""
        if self.period_ns <= 0:
            return True
        try:
            if keys.parse(key).kind != "status":
                return True
        except keys.KeyExprError:
            return True
        try:
            check_structure(payload)  # before msgspec skips over the fields it does not want
            beat = _beat.decode(payload)
        except (ContractError, msgspec.DecodeError, msgspec.ValidationError):
            return True  # an undecodable heartbeat is recorded as it came
        ident = (key, beat.instance)
        last = self._last.get(ident)
        if last is not None and beat.state == last[1] and t_ns - last[0] < self.period_ns:
            return False
        self._last[ident] = (t_ns, beat.state)
        return True
