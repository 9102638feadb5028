"""Bus replay: re-publish a recorded run's original bytes on their keys, at the recorded pace,
so live services downstream receive them as from the robot."""

from __future__ import annotations

import sys
import time

from shared.contract import keys as k
from shared.errors import UsageError


def on_contract(key: str) -> bool:
    """Whether `key` is a key of the message contract (only those have a QoS to publish with)."""
    try:
        k.parse(key)
    except k.KeyExprError:
        return False
    return True


def publish_run(bus, records, speed: float = 1.0, progress: bool = True,
                total: int | None = None) -> dict:
    """Publish each record's original bytes on its key, paced by its receive time
    (``total``: how many records there are, for the progress bar)."""
    from tqdm import tqdm

    if speed < 0:
        raise UsageError(f"--speed: expected a pace factor >= 0, got {speed}")
    sent = skipped = 0
    t0_rec = t0 = None
    for r in tqdm(records, desc="replay", unit="msg", total=total, disable=not progress,
                  file=sys.stderr):
        if not on_contract(r.key):
            skipped += 1
            continue
        if t0_rec is None:
            t0_rec, t0 = r.log_time_ns, time.monotonic()
        if speed > 0:
            wait = t0 + (r.log_time_ns - t0_rec) / 1e9 / speed - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        bus.publish(r.key, r.payload)
        sent += 1
    return {"sent": sent, "skipped": skipped,
            "seconds": 0.0 if t0 is None else time.monotonic() - t0}


def replay_on_bus(reader, bus_cfg, key_exprs: list[str] | None, wait_s: float,
                  speed: float) -> dict:
    """Open a client session with `bus_cfg`, wait up to `wait_s` for subscribers of the run's
    keys, then publish the run (only `key_exprs` if given). ``publish_run``'s counts plus
    ``unmatched``: the keys nobody subscribed to in time."""
    from shared.bus.zbus import ZenohBus

    run_keys, total = set(), 0
    for r in reader.records(key_exprs):
        total += 1
        if on_contract(r.key):
            run_keys.add(r.key)
    with ZenohBus.open(bus_cfg) as bus:
        unmatched = bus.wait_matching(sorted(run_keys), wait_s)
        out = publish_run(bus, reader.records(key_exprs), speed, total=total)
    return {**out, "unmatched": sorted(unmatched)}
