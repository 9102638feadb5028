"""The client side of a query: ``request`` sends one contract message and returns the reply,
decoded and checked like anything else from the bus."""

from __future__ import annotations

from shared.bus.base import Bus, QueryError
from shared.contract import ContractError, Known, decode, encode, keys
from shared.contract import messages as m
from shared.contract.codec import MAX_MESSAGE_BYTES

_LIMITS = keys.payload_limits()


def request(bus: Bus, key: str, msg: m.Message, reply_type: type[m._Reply], timeout: float,
            known: Known | None = None, limits: dict[str, int] | None = None):
    """Send ``msg`` as a query on ``key``; the first reply, decoded and validated (within the
    key's size limit, from ``limits`` or the contract's; naming the key's robot). Raises
    ``QueryError`` on no answer within ``timeout``, an undecodable reply or an error reply."""
    payloads = bus.query(key, encode(msg), timeout)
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
