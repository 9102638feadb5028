"""Heartbeats in recordings: one per service instance per `recorder.status_period_s`, and
every change of state; everything else recorded as it came."""

from __future__ import annotations

import pytest

from services.nodes.recorder.throttle import StatusThrottle
from shared.contract import encode, keys
from shared.contract import messages as m

S = 10**9


def beat(instance: str, state: str = "running") -> bytes:
    return encode(m.Status(header=m.header("r", "planner/x"), service="planner",
                           instance=instance, state=state))


def test_one_heartbeat_per_period_per_instance_and_every_state_change():
    th = StatusThrottle(10.0)
    k = keys.status("r", "planner")
    kept = [th.keep(k, beat("a"), t * S) for t in range(0, 25)]  # one a second for 25 s
    assert [t for t, ok in enumerate(kept) if ok] == [0, 10, 20]
    assert th.keep(k, beat("b"), 3 * S)  # another instance on the same key has its own clock
    assert th.keep(k, beat("a", "done"), 21 * S) and not th.keep(k, beat("a", "done"), 22 * S)
    assert th.keep(k, beat("a", "stopping"), 23 * S)


def test_everything_else_is_kept():
    th = StatusThrottle(10.0)
    d = keys.decision("r")
    assert all(th.keep(d, b"x", t) for t in range(5))
    assert all(th.keep("other/key", b"x", t) for t in range(5))
    assert all(th.keep(keys.status("r", "p"), b"\xc1", t) for t in range(3))  # undecodable
    deep = b"\x81\xa1a" * 10000 + b"\xc0"  # a RecursionError for a plain msgpack decoder
    assert all(th.keep(keys.status("r", "p"), deep, t) for t in range(3))
    assert all(StatusThrottle(0).keep(keys.status("r", "planner"), beat("a"), t)
               for t in range(5))


def test_negative_period_is_refused():
    from services.nodes.recorder.service import RecorderConfig
    from shared.config import ConfigError, load_config

    with pytest.raises(ConfigError, match="recorder.status_period_s: must be >= 0, got -1"):
        load_config(RecorderConfig, None, ["recorder.status_period_s=-1"])
