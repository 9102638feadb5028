"""The client side of a query: ``request`` sends one contract message and returns the reply,
decoded and checked like anything else from the bus.

A query goes to one server (zenoh's default target, ``BEST_MATCHING``: of several replicas
serving the key, one gets it). If that server dies before replying, the router ends the query
with no reply; with ``retry`` the query is sent again, within the same timeout, and reaches a
live replica (queries are questions: asking twice is harmless). A ``busy`` server is asked
again after a pause, too.
"""

from __future__ import annotations

import time

import msgspec

from shared.bus.base import Bus, QueryError
from shared.contract import ContractError, Known, decode, encode, keys
from shared.contract import messages as m
from shared.contract.codec import MAX_MESSAGE_BYTES

_LIMITS = keys.payload_limits()
RETRY_PAUSE_S = (0.05, 0.5)  # first and largest pause between two tries (doubling)


def request(bus: Bus, key: str, msg: m.Message, reply_type: type[m._Reply], timeout: float,
            known: Known | None = None, limits: dict[str, int] | None = None,
            retry: bool = False):
    """Send ``msg`` as a query on ``key``; the first reply, decoded and validated (within the
    key's size limit, from ``limits`` or the contract's; naming the key's robot). The query
    carries the time its client waits (``timeout_s``). Raises ``QueryError`` on no answer
    within ``timeout``, an undecodable reply or an error reply (``busy``: the server cannot
    answer in time). ``retry``: while no server answers or the one that does is busy, try
    again (pausing 0.05 s, doubling up to 0.5 s) until ``timeout``."""
    deadline = time.monotonic() + timeout
    pause, tries = RETRY_PAUSE_S[0], 0
    while True:
        tries += 1
        try:
            return _ask(bus, key, msg, reply_type, deadline, known, limits)
        except QueryError as e:
            if not retry or e.code not in ("unavailable", "busy") or (
                    deadline - time.monotonic() < pause):
                if tries > 1:
                    raise QueryError(f"{e} ({tries} tries in {timeout:g} s)", e.code,
                                     e.field) from None
                raise
        time.sleep(pause)
        pause = min(2 * pause, RETRY_PAUSE_S[1])


def _ask(bus: Bus, key: str, msg: m.Message, reply_type: type[m._Reply], deadline: float,
         known: Known | None, limits: dict[str, int] | None):
    left = max(deadline - time.monotonic(), 1e-3)
    if "timeout_s" in msg.__struct_fields__:
        msg = msgspec.structs.replace(msg, timeout_s=left)
    payloads = bus.query(key, encode(msg), left)
    try:
        reply = decode(payloads[0], reply_type, known,
                       (limits or _LIMITS).get(keys.kind_of(key), MAX_MESSAGE_BYTES))
        robot = keys.parse(key).robot
        if reply.header.robot != robot:
            raise ContractError("header.robot", f"names robot {reply.header.robot!r}, the "
                                f"query went to robot {robot!r}", "wrong_robot")
    except ContractError as e:
        raise QueryError(f"{key}: invalid reply: {e}", "bad_reply", e.field) from None
    if reply.error is not None:
        err = reply.error
        raise QueryError(f"{key}: {err.code}: {err.message}", err.code, err.field)
    return reply
