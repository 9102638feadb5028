"""The typed messages of the bus (schema v1). One key kind -> one message type (``keys.KEYS``).

Every message is a msgpack map with a ``type`` tag (e.g. ``"belief"``) and a ``header``. Arrays
are maps ``{dtype, shape, data}`` (see ``codec``). Fields are never retyped; a new field gets a
default, so older messages still decode, and bumps ``SCHEMA_VERSION``. A receiver refuses, by
name, a field it does not know and a header whose ``schema`` is newer than its own (it cannot
know what the new fields mean). ``__post_init__`` validates values on construction and on
decoding, raising ``ContractError`` naming the field.
"""

from __future__ import annotations

import time
from typing import ClassVar, Literal

import msgspec
import numpy as np

from shared.contract import validate as v
from shared.contract.errors import ContractError
from shared.contract.keys import chunk
from shared.contract.model_check import check_model_reply
from shared.limits import N_SAMPLES, PARTICLES

SCHEMA_VERSION = 4  # 2: category names (beliefs, decisions, replies), ModelReply.vocab;
# 3: queries carry their client's timeout_s; 4: EpisodeEvent "resume" (performed) and the
# abnormal end (abnormal, unobserved)
ABNORMAL_ENDS = ("timeout", "bad_decision", "interrupted")  # EpisodeEvent.abnormal


class Header(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    schema: int  # contract revision within @v1 (new fields with defaults bump it)
    robot: str
    episode: int  # episode number (0 before the first episode)
    step: int  # step within the episode (logical time)
    seq: int  # per-publisher sequence number on this key (gaps = losses)
    stamp_ns: int  # wall-clock send time, ns since the epoch (never used for decisions)
    source: str  # "<service>/<instance>"

    def __post_init__(self):
        if isinstance(self.schema, bool) or not isinstance(self.schema, int) or self.schema < 1:
            raise ContractError("schema", f"must be an integer >= 1, got {self.schema!r}")
        if self.schema > SCHEMA_VERSION:
            raise ContractError("schema", f"schema {self.schema} is newer than this side "
                                f"speaks (1 to {SCHEMA_VERSION})", "unsupported_schema")
        chunk(self.robot, "robot")
        for f in ("episode", "step", "seq", "stamp_ns"):
            v.non_negative_int(f, getattr(self, f))
        v.name("source", self.source)


def header(robot: str, source: str, episode: int = 0, step: int = 0, seq: int = 0) -> Header:
    """A header stamped now (the bus restamps ``seq`` and ``stamp_ns`` when publishing)."""
    return Header(schema=SCHEMA_VERSION, robot=robot, episode=episode, step=step, seq=seq,
                  stamp_ns=time.time_ns(), source=source)


class Message(msgspec.Struct, kw_only=True, tag_field="type", forbid_unknown_fields=True):
    header: Header
    # Field paths holding action / modality names, checked against a world/model by codec.
    ACTION_FIELDS: ClassVar[tuple[str, ...]] = ()
    MODALITY_FIELDS: ClassVar[tuple[str, ...]] = ()


class Gain(msgspec.Struct, array_like=True, forbid_unknown_fields=True):
    """An estimate with its Monte Carlo standard error; on the wire ``[value, stderr]``."""

    value: float
    stderr: float

    def __post_init__(self):
        v.number("value", self.value)
        v.number("stderr", self.stderr, minimum=0.0)


class ErrorInfo(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    # bad_request | unknown_name | too_large | model_mismatch | unsupported_schema |
    # wrong_robot | unavailable | busy (cannot answer within the query's timeout) | internal
    code: str
    field: str = ""
    message: str


def _gains(field: str, gains) -> None:
    for key, g in gains.items():
        v.name(f"{field}.<key>", key)
        if not isinstance(g, Gain):
            raise ContractError(f"{field}.{key}", "expected [value, stderr]")


def _bags(field: str, bags) -> dict[str, np.ndarray]:
    if not bags:
        raise ContractError(field, "is empty: give the bag of at least one observed modality "
                            "(nothing observed yet is the model's prior, not a query)")
    return {m: v.counts(f"{field}.{m}", c) for m, c in bags.items()}


def _categories(field: str, names: list[str], n_columns: int) -> None:
    """Category names, if given, name each of the ``n_columns`` posterior entries once."""
    if not names:
        return
    if len(names) != n_columns:
        raise ContractError(field, f"has {len(names)} names for {n_columns} categories")
    for i, x in enumerate(names):
        v.name(f"{field}[{i}]", x)
    if len(set(names)) != len(names):
        raise ContractError(field, "names a category twice")


class EpisodeEvent(Message, tag="episode_event"):
    """``start`` opens episode ``header.episode``; ``resume`` repeats the start for a service
    that (re)joined during it, at step ``header.step``, with the actions ``performed`` at
    steps 1..step (a receiver that knows the episode keeps its state); ``end`` closes it, and
    ``abnormal`` says why it did not end by a decision ("" = it did)."""

    event: Literal["start", "resume", "end"]
    object_id: str
    seed: int
    world: str
    label: int | None = None  # reference category of the object, scoring only
    reason: str = ""  # why an episode ended: "stop", "budget", "exhausted", ...
    action_modality: dict[str, str] = {}  # the world's actions -> modality they sense
    action_duration: dict[str, float] = {}  # seconds each action takes
    initial: list[str] = []  # actions performed at step 0, before the first decision
    performed: list[str] = []  # resume: the action of each step 1..header.step, in order
    abnormal: str = ""  # end: one of ABNORMAL_ENDS, or "" (ended by a decision)
    unobserved: list[str] = []  # end: actions performed whose observation no decision used

    def __post_init__(self):
        v.name("object_id", self.object_id)
        v.name("world", self.world)
        if self.abnormal and (self.event != "end" or self.abnormal not in ABNORMAL_ENDS):
            raise ContractError("abnormal", f"{self.abnormal!r}: an end event's one of "
                                f"{', '.join(ABNORMAL_ENDS)} (or empty)", "unknown_name")
        if self.performed and self.event != "resume":
            raise ContractError("performed", "only a resume event lists the actions performed")
        if self.event == "resume" and len(self.performed) != self.header.step:
            raise ContractError("performed", f"lists {len(self.performed)} actions for step "
                                f"{self.header.step}")
        for f in ("performed", "unobserved"):
            for i, a in enumerate(getattr(self, f)):
                v.key_chunk(f"{f}[{i}]", a)
        for a, d in self.action_duration.items():
            if v.number(f"action_duration.{a}", d, maximum=v.MAX_ACTION_S) <= 0:  # a cost
                raise ContractError(f"action_duration.{a}", f"must be > 0 seconds, got {d}")
        if self.action_modality:  # the world announced its actions: the rest must use them
            for a in self.action_duration:
                if a not in self.action_modality:
                    raise ContractError(f"action_duration.{a}", "not an action of "
                                        "action_modality", "unknown_name")
            for f in ("initial", "performed"):
                for i, a in enumerate(getattr(self, f)):
                    if a not in self.action_modality:
                        raise ContractError(f"{f}[{i}]", f"{a!r} is not an action of "
                                            "action_modality", "unknown_name")


class RawSensing(Message, tag="raw_sensing"):
    object_id: str
    action: str
    modality: str
    duration_s: float
    data: dict[str, np.ndarray]  # sensor streams, e.g. {"counts"}, {"image"}, {"audio"}
    ACTION_FIELDS = ("action",)
    MODALITY_FIELDS = ("modality",)

    def __post_init__(self):
        v.key_chunk("action", self.action)
        v.key_chunk("modality", self.modality)
        v.number("duration_s", self.duration_s, minimum=0.0, maximum=v.MAX_ACTION_S)
        for k, a in self.data.items():
            v.array(f"data.{k}", a)


class Features(Message, tag="features"):
    object_id: str
    action: str
    modality: str
    counts: np.ndarray  # (V_m,) int64 bag of features
    ACTION_FIELDS = ("action",)
    MODALITY_FIELDS = ("modality",)

    def __post_init__(self):
        v.key_chunk("action", self.action)
        v.key_chunk("modality", self.modality)
        self.counts = v.counts("counts", self.counts)


class BeliefState(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    """What a planner needs of a belief (mirrors ``shared.model.params.Belief``)."""

    observed: list[str]
    posterior: np.ndarray  # (C+1,) P(category | observations), sums to 1
    particles: np.ndarray  # (K, C+1) predictive category mixtures, rows sum to 1
    MODALITY_FIELDS: ClassVar[tuple[str, ...]] = ("observed",)

    def __post_init__(self):
        self.posterior = v.probabilities("posterior", self.posterior, 1)
        self.particles = v.probabilities("particles", self.particles, 2)
        v.within("particles", self.particles.shape[0], PARTICLES)
        if self.particles.shape[1] != self.posterior.shape[0]:
            raise ContractError("particles", f"has {self.particles.shape[1]} columns, "
                                f"posterior has {self.posterior.shape[0]} categories")
        if len(set(self.observed)) != len(self.observed):
            raise ContractError("observed", "lists a modality twice")


class BeliefMsg(Message, tag="belief"):
    belief: BeliefState
    model_id: str  # the model the belief was computed with: a planner acts only on its own
    object_id: str = ""
    categories: list[str] = []  # the name of each posterior entry (C+1; the last: "new")
    MODALITY_FIELDS = ("belief.observed",)

    def __post_init__(self):
        v.name("model_id", self.model_id)
        _categories("categories", self.categories, self.belief.posterior.shape[0])


class Decision(Message, tag="decision"):
    action: str | None  # next action, None = stop
    policy: str
    gains: dict[str, Gain]  # candidate action -> information gain estimate
    remaining: Gain  # expected remaining divergence I(z; X^unobserved | X^observed)
    n_evals: int  # information-gain evaluations spent on this decision
    compute_ms: float
    model_id: str = ""
    reason: str = ""  # why it stopped, or how it chose
    category: str = ""  # name of the most probable category of the belief decided on
    ACTION_FIELDS = ("action", "gains")

    def __post_init__(self):
        _gains("gains", self.gains)
        v.non_negative_int("n_evals", self.n_evals)
        v.number("compute_ms", self.compute_ms, minimum=0.0)


class Status(Message, tag="status"):
    service: str
    instance: str
    state: str = "running"
    uptime_s: float = 0.0
    counters: dict[str, int] = {}
    versions: dict[str, str] = {}
    model_id: str = ""


class _Reply(Message):
    """Replies carry either their result fields or ``error`` (then the rest are defaults)."""

    error: ErrorInfo | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


class _Query(Message):
    """Queries may say how long their client waits: a server that cannot answer within it
    replies ``busy`` at once, and one whose time has passed drops it uncomputed. None: the
    server's ``bus.query_timeout_s``."""

    timeout_s: float | None = None

    def __post_init__(self):
        if self.timeout_s is not None and v.number("timeout_s", self.timeout_s) <= 0:
            raise ContractError("timeout_s", f"must be > 0 seconds, got {self.timeout_s}")


class PlanQuery(_Query, tag="plan_query"):
    """Ask for the next action given bags of features per observed modality OR a belief."""

    observation: dict[str, np.ndarray] | None = None  # modality -> (V_m,) counts
    belief: BeliefState | None = None
    policy: str = "greedy"
    candidates: list[str] | None = None  # None: every action whose modality is unobserved
    seed: int = 0
    n_samples: int | None = None  # posterior samples K; None: the planner's setting
    model_id: str | None = None  # refuse (model_mismatch) if the planner holds another model
    ACTION_FIELDS = ("candidates",)
    MODALITY_FIELDS = ("observation", "belief.observed")

    def __post_init__(self):
        super().__post_init__()
        if (self.observation is None) == (self.belief is None):
            raise ContractError("observation", "give exactly one of observation or belief")
        if self.observation is not None:
            self.observation = _bags("observation", self.observation)
        v.non_negative_int("seed", self.seed)
        if self.n_samples is not None:
            v.within("n_samples", v.non_negative_int("n_samples", self.n_samples), N_SAMPLES)


class PlanReply(_Reply, tag="plan_reply"):
    action: str | None = None  # None = stop (when ok)
    policy: str = ""
    gains: dict[str, Gain] = {}
    remaining: Gain | None = None
    n_evals: int = 0
    compute_ms: float = 0.0
    model_id: str = ""
    posterior: np.ndarray | None = None  # (C+1,) the belief the plan was computed from
    categories: list[str] = []  # the name of each posterior entry
    category: str = ""  # the name of the most probable category
    ACTION_FIELDS = ("action", "gains")

    def __post_init__(self):
        _gains("gains", self.gains)
        if self.posterior is not None:
            self.posterior = v.probabilities("posterior", self.posterior, 1)
            _categories("categories", self.categories, self.posterior.shape[0])
        if self.error is None and self.remaining is None:
            raise ContractError("remaining", "required in a successful reply")


class PosteriorQuery(_Query, tag="posterior_query"):
    observation: dict[str, np.ndarray] | None = None  # None: the current episode's belief
    seed: int = 0
    n_samples: int | None = None
    MODALITY_FIELDS = ("observation",)

    def __post_init__(self):
        super().__post_init__()
        if self.observation is not None:
            self.observation = _bags("observation", self.observation)
        v.non_negative_int("seed", self.seed)
        if self.n_samples is not None:
            v.within("n_samples", v.non_negative_int("n_samples", self.n_samples), N_SAMPLES)


class PosteriorReply(_Reply, tag="posterior_reply"):
    belief: BeliefState | None = None
    model_id: str = ""
    categories: list[str] = []  # the name of each posterior entry

    def __post_init__(self):
        if self.error is None and self.belief is None:
            raise ContractError("belief", "required in a successful reply")
        if self.belief is not None:
            _categories("categories", self.categories, self.belief.posterior.shape[0])


class ModelQuery(_Query, tag="model_query"):
    model_id: str | None = None  # None: whatever model the server holds


class ModelReply(_Reply, tag="model_reply"):
    """The model parameters (``shared.model.params.ModelParams``) as arrays."""

    model_id: str = ""
    modalities: list[str] = []
    phi: list[np.ndarray] = []  # per modality (C+1, V_m), rows sum to 1
    beta: np.ndarray | None = None  # (C+1,)
    lam: float = 0.0
    weights: np.ndarray | None = None  # (M,)
    n_features: np.ndarray | None = None  # (M,) int64
    action_modality: dict[str, str] = {}
    categories: list[str] = []  # the name of each category (C+1; the last: "new")
    vocab: dict[str, int] = {}  # modality -> vocabulary size (phi's columns), for clients

    def __post_init__(self):
        if self.error is None:
            check_model_reply(self)
            _categories("categories", self.categories, self.beta.shape[0])
            for i, mod in enumerate(self.modalities):
                if mod in self.vocab and self.vocab[mod] != self.phi[i].shape[1]:
                    raise ContractError(f"vocab.{mod}", f"is {self.vocab[mod]}, phi has "
                                        f"{self.phi[i].shape[1]} columns")


class ServedQuery(Message, tag="served_query"):
    """A query a service answered and the reply it sent, published so that a recording shows
    who asked what (``keys.served``). ``query`` is None when the query did not decode (its
    reply is then the error naming why)."""

    kind: str  # the query's key kind: "plan", "posterior"
    reply: PlanReply | PosteriorReply
    client: str = ""  # the query header's source, "" if it did not decode
    query: PlanQuery | PosteriorQuery | None = None

    def __post_init__(self):
        chunk(self.kind, "kind")


MESSAGE_TYPES: dict[str, type[Message]] = {
    cls.__name__: cls
    for cls in (EpisodeEvent, RawSensing, Features, BeliefMsg, Decision, Status, PlanQuery,
                PlanReply, PosteriorQuery, PosteriorReply, ModelQuery, ModelReply, ServedQuery)
}
