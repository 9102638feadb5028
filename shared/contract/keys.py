"""Every key expression of the bus, and the QoS each key is published with.

Layout: ``saguri/@v1/<robot>/<kind>[/<detail>...]``. ``@v1`` is a verbatim chunk: wildcards
never cross it, so a breaking change of the contract moves to ``@v2`` and old processes never
misread new messages. Every chunk we build is lowercase snake_case.

``KEYS`` is the single table of keys: the bus takes each key's QoS from it, and the README's key
table is rendered from it (``render_key_table``) and checked by a test.

``intersects(a, b)`` is zenoh's key-expression intersection for the expressions the project
uses (chunks, ``*``, ``**``, verbatim ``@`` chunks), so the in-memory bus and the run reader
match keys as the router does without importing zenoh.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass

from shared.contract.errors import ContractError

PREFIX = "saguri"
VERSION = "@v1"
ROOT = f"{PREFIX}/{VERSION}"
ALL = f"{ROOT}/**"  # every key of every robot (the recorder's subscription)

_CHUNK = re.compile(r"^[a-z0-9_]+$")


class KeyExprError(ContractError):
    """A key chunk or a key expression does not follow the contract."""

    def __init__(self, message: str, field: str = ""):
        super().__init__(field, message)


MAX_CHUNK = 64  # characters: a key must fit zenoh's batch (a longer one made it panic)


def chunk(value: str, what: str) -> str:
    """Validate one key chunk (robot, action, modality, service, instance): snake_case, at
    most ``MAX_CHUNK`` characters."""
    if not isinstance(value, str) or not _CHUNK.match(value):
        shown = value if not isinstance(value, str) or len(value) <= MAX_CHUNK else (
            value[:MAX_CHUNK] + "...")
        raise KeyExprError(f"{what} {shown!r} is not a lowercase snake_case key chunk")
    if len(value) > MAX_CHUNK:
        raise KeyExprError(f"{what} {value[:MAX_CHUNK]!r}... is longer than {MAX_CHUNK} "
                           "characters")
    return value


def key_chunks(expr: str) -> tuple[str, ...]:
    """The chunks of a key expression in zenoh's canon form; KeyExprError naming what is wrong
    (sub-chunk wildcards ``$*`` are refused: no key of the contract uses them)."""
    if not isinstance(expr, str) or not expr:
        raise KeyExprError(f"key expression {expr!r} is empty")
    parts = tuple(expr.split("/"))
    for i, c in enumerate(parts):
        if not c:
            raise KeyExprError(f"key expression {expr!r} has an empty chunk (a leading, "
                               "trailing or doubled '/')")
        if "#" in c or "?" in c:
            raise KeyExprError(f"key expression {expr!r}: '#' and '?' are forbidden")
        if "$" in c:
            raise KeyExprError(f"key expression {expr!r}: sub-chunk wildcards ($*) are not "
                               "supported")
        if "*" in c and c not in ("*", "**"):
            raise KeyExprError(f"key expression {expr!r}: '*' and '**' must be whole chunks")
        if c == "**" and i + 1 < len(parts) and parts[i + 1] in ("*", "**"):
            raise KeyExprError(f"key expression {expr!r} is not in canon form ('**/{parts[i + 1]}' "
                               f"must be written '{'*/**' if parts[i + 1] == '*' else '**'}')")
    return parts


@functools.lru_cache(maxsize=4096)
def intersects(a: str, b: str) -> bool:
    """Whether some key matches both key expressions: ``*`` is one chunk, ``**`` any number
    (none included), and neither stands for a verbatim chunk (one starting with ``@``)."""
    x, y = key_chunks(a), key_chunks(b)

    @functools.cache
    def meet(i: int, j: int) -> bool:
        if i < len(x) and x[i] == "**":
            return meet(i + 1, j) or (j < len(y) and y[j][0] != "@" and meet(i, j + 1))
        if j < len(y) and y[j] == "**":
            return meet(i, j + 1) or (i < len(x) and x[i][0] != "@" and meet(i + 1, j))
        if i == len(x) or j == len(y):
            return i == len(x) and j == len(y)
        p, q = x[i], y[j]
        same = p == q or (p == "*" and q[0] != "@") or (q == "*" and p[0] != "@")
        return same and meet(i + 1, j + 1)

    return meet(0, 0)


def _key(robot: str, *chunks: str) -> str:
    robot = robot if robot == "*" else chunk(robot, "robot")
    return "/".join((ROOT, robot, *chunks))


def _detail(value: str, what: str) -> str:
    return value if value in ("*", "**") else chunk(value, what)


def raw(robot: str, action: str) -> str:
    return _key(robot, "raw", _detail(action, "action"))


def features(robot: str, modality: str) -> str:
    return _key(robot, "features", _detail(modality, "modality"))


def belief(robot: str) -> str:
    return _key(robot, "belief")


def decision(robot: str) -> str:
    return _key(robot, "decision")


def episode(robot: str) -> str:
    return _key(robot, "episode")


def status(robot: str, service: str) -> str:
    return _key(robot, "status", _detail(service, "service"))


def plan(robot: str) -> str:
    return _key(robot, "plan")


def posterior(robot: str) -> str:
    return _key(robot, "posterior")


def model(robot: str) -> str:
    return _key(robot, "model")


def served(robot: str, kind: str) -> str:
    return _key(robot, "served", _detail(kind, "query kind"))


def alive(robot: str, service: str = "*", instance: str = "*") -> str:
    if service == "**":
        return _key(robot, "alive", "**")
    return _key(robot, "alive", _detail(service, "service"), _detail(instance, "instance"))


def robot_all(robot: str) -> str:
    return _key(robot, "**")


@dataclass(frozen=True)
class KeySpec:
    """One kind of key: its pattern, message(s), who talks to whom, and its QoS.

    ``congestion`` is "block" (the publisher waits when a queue is full; nothing is lost) or
    "drop" (may be lost under load). ``priority`` names a zenoh Priority; ``express`` sends
    without batching (lower latency for small loop messages). ``max_kb`` is the largest payload
    a receiver accepts on the key (for a query, and its reply), checked before decoding
    (``bus.max_payload_kb`` changes it per kind).
    """

    kind: str
    pattern: str
    message: str
    interaction: str  # "pub/sub", "query", "liveliness"
    direction: str
    congestion: str = "block"
    priority: str = "data"
    express: bool = False
    reply: str = ""
    note: str = ""
    max_kb: int = 64
    cache: int = 0  # publications a publisher keeps for subscribers that missed them (0: none)


_P = "saguri/@v1/<robot>"
KEYS: tuple[KeySpec, ...] = (
    KeySpec("raw", f"{_P}/raw/<action>", "RawSensing", "pub/sub",
            "sim driver -> features, recorder, viewer", priority="data", max_kb=8192,
            cache=16),
    KeySpec("features", f"{_P}/features/<modality>", "Features", "pub/sub",
            "features -> inference, recorder, viewer", priority="data_high", express=True,
            max_kb=1024, cache=64),
    KeySpec("belief", f"{_P}/belief", "BeliefMsg", "pub/sub",
            "inference -> planner, recorder, viewer", priority="interactive_high", express=True,
            max_kb=8192, cache=32),
    KeySpec("decision", f"{_P}/decision", "Decision", "pub/sub",
            "planner -> sim driver, recorder, viewer", priority="interactive_high",
            express=True, max_kb=256, cache=64),
    KeySpec("episode", f"{_P}/episode", "EpisodeEvent", "pub/sub",
            "sim driver -> all services, recorder, viewer", priority="interactive_high",
            express=True, max_kb=256, cache=64),
    KeySpec("status", f"{_P}/status/<service>", "Status", "pub/sub",
            "every service -> launcher, recorder, viewer", congestion="drop",
            priority="background",
            note="periodic heartbeat; superseded by the next, must never stall a service"),
    KeySpec("plan", f"{_P}/plan", "PlanQuery", "query", "any client -> planner",
            priority="interactive_high", reply="PlanReply", max_kb=8192),
    KeySpec("posterior", f"{_P}/posterior", "PosteriorQuery", "query",
            "any client -> inference", priority="interactive_high", reply="PosteriorReply",
            max_kb=8192),
    KeySpec("model", f"{_P}/model", "ModelQuery", "query", "planner, any client -> inference",
            priority="data", reply="ModelReply", max_kb=16384),
    KeySpec("served", f"{_P}/served/<query>", "ServedQuery", "pub/sub",
            "planner, inference -> recorder", priority="data_low", max_kb=16384,
            note="each plan/posterior query answered, with its reply: who asked what"),
    KeySpec("alive", f"{_P}/alive/<service>/<instance>", "-", "liveliness",
            "every service -> launcher, any client", congestion="-", priority="-",
            note="declared when the service is ready; vanishes when it exits", max_kb=0),
)
BY_KIND = {spec.kind: spec for spec in KEYS}
OFF_CONTRACT_KB = 64  # the limit on a key of no known kind (only the recorder sees those)


def payload_limits(overrides: dict[str, int] | None = None) -> dict[str, int]:
    """Kind -> largest payload accepted, in bytes: ``KeySpec.max_kb``, with ``overrides``
    (kind -> KiB, e.g. ``bus.max_payload_kb``) on top; a kind that is not one raises."""
    kb = {s.kind: s.max_kb for s in KEYS if s.interaction != "liveliness"}
    for kind, value in (overrides or {}).items():
        if kind not in kb:
            raise KeyExprError(f"{kind!r} is not a key kind with payloads (known: "
                               f"{', '.join(kb)})", kind)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise KeyExprError(f"must be a positive number of KiB, got {value!r}", kind)
        kb[kind] = value
    return {kind: n * 1024 for kind, n in kb.items()}


def kind_of(key: str) -> str:
    """The kind chunk of a concrete key (``""`` if it is not under ``ROOT``); no validation,
    cheap enough for a transport callback."""
    parts = key.split("/", 4)
    return parts[3] if len(parts) > 3 and parts[0] == PREFIX and parts[1] == VERSION else ""


@dataclass(frozen=True)
class ParsedKey:
    robot: str
    kind: str
    detail: tuple[str, ...]

    @property
    def spec(self) -> KeySpec:
        return BY_KIND[self.kind]


def parse(key: str) -> ParsedKey:
    """Split a concrete key into robot, kind and detail chunks; reject anything off-contract."""
    parts = str(key).split("/")
    if len(parts) < 4 or parts[0] != PREFIX or parts[1] != VERSION:
        raise KeyExprError(f"key {key!r} is not under {ROOT}/")
    robot, kind, detail = parts[2], parts[3], tuple(parts[4:])
    chunk(robot, "robot")
    if kind not in BY_KIND:
        raise KeyExprError(f"key {key!r} has unknown kind {kind!r}")
    want = BY_KIND[kind].pattern.count("/") - _P.count("/") - 1
    if len(detail) != want:
        raise KeyExprError(f"key {key!r}: kind {kind!r} takes {want} detail chunk(s)")
    for d in detail:
        chunk(d, "detail")
    return ParsedKey(robot, kind, detail)


def render_key_table() -> str:
    """The README's key table (markdown), generated from ``KEYS``."""
    rows = ["| key | message | interaction | direction | QoS | max payload |",
            "|---|---|---|---|---|---|"]
    for s in KEYS:
        msg = f"`{s.message}` -> `{s.reply}`" if s.reply else (
            f"`{s.message}`" if s.message != "-" else "(token, no payload)")
        if s.interaction == "liveliness":
            qos = "liveliness token"
        else:
            qos = f"{s.congestion.upper()}, priority {s.priority}" + (", express" if s.express
                                                                     else "")
        if s.cache:
            qos += f", recovered (last {s.cache} cached)"
        if s.note:
            qos += f" ({s.note})"
        size = "-" if not s.max_kb else (f"{s.max_kb // 1024} MiB" if s.max_kb >= 1024
                                         else f"{s.max_kb} KiB")
        rows.append(f"| `{s.pattern}` | {msg} | {s.interaction} | {s.direction} | {qos} | "
                    f"{size} |")
    return "\n".join(rows) + "\n"
