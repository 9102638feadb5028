"""A recorded run as episodes (what offline and closed-loop replay need), and the configuration
and model a replay runs with: the run's recorded configuration < ``--config`` < ``--set``."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from shared.agentconfig import AgentConfig
from shared.config import ConfigError, load_config, read_toml
from shared.contract import ContractError, decode
from shared.contract import messages as m
from shared.recording import RunFileError


@dataclass
class RecordedEpisode:
    episode: int
    start: m.EpisodeEvent
    end: m.EpisodeEvent | None = None
    raws: list[m.RawSensing] = field(default_factory=list)
    features: dict[int, dict[str, m.Features]] = field(default_factory=dict)  # step -> mod
    beliefs: dict[int, m.BeliefMsg] = field(default_factory=dict)  # step -> first belief
    decisions: dict[int, m.Decision] = field(default_factory=dict)  # decided step -> first
    span_ns: list[int] = field(default_factory=list)  # receive times of its first/last record
    gap: bool = False  # a recorder restart fell inside it: some of it may be missing

    @property
    def object_id(self) -> str:
        return self.start.object_id


def load_episodes(records, gaps=()) -> tuple[dict[int, RecordedEpisode], int]:
    """Episodes (by number) of a run's records; the number of records that did not decode.
    ``gaps``: (from, to) receive times where nothing was recorded (``RunReader.gaps``)."""
    eps: dict[int, RecordedEpisode] = {}
    orphans: list[tuple[m.Message, int]] = []
    bad = 0
    for r in records:
        if r.message_type not in ("EpisodeEvent", "RawSensing", "Features", "BeliefMsg",
                                  "Decision"):
            continue
        try:
            msg = r.decode()
        except ContractError:
            bad += 1
            continue
        e = msg.header.episode
        if isinstance(msg, m.EpisodeEvent):
            if msg.event == "start":
                eps.setdefault(e, RecordedEpisode(e, msg, span_ns=[r.log_time_ns] * 2))
            elif e in eps:
                eps[e].end = msg
                eps[e].span_ns[1] = r.log_time_ns
            continue
        orphans.append((msg, r.log_time_ns))
    for msg, t in orphans:  # after all starts: order on the bus may differ across keys
        ep = eps.get(msg.header.episode)
        if ep is None:
            continue
        ep.span_ns[1] = max(ep.span_ns[1], t)
        s = msg.header.step
        if isinstance(msg, m.RawSensing):
            ep.raws.append(msg)
        elif isinstance(msg, m.Features):
            ep.features.setdefault(s, {}).setdefault(msg.modality, msg)
        elif isinstance(msg, m.BeliefMsg):
            ep.beliefs.setdefault(s, msg)
        elif isinstance(msg, m.Decision):
            ep.decisions.setdefault(s, msg)
    for ep in eps.values():
        last = ep.span_ns[1] if ep.end is not None else float("inf")
        ep.gap = any(a < last and b > ep.span_ns[0] for a, b in gaps)
    return dict(sorted(eps.items())), bad


def replay_config(meta: dict, config_file: str | None, sets: list[str]) -> AgentConfig:
    """The agent configuration of a replay: recorded < --config FILE < --set."""
    table = _merge({}, meta.get("config") or {})
    if config_file:
        table = _merge(table, read_toml(config_file))
    known = {"bus", "model", "world", "episode", "inference", "planner"}
    table = {k: v for k, v in table.items() if k in known}
    return load_config(AgentConfig, sets=sets, table=table)


def _merge(a: dict, b: dict) -> dict:
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k),
                                                                          dict) else v
    return out


def load_model(cfg: AgentConfig, models: dict[str, bytes], model_arg: str | None,
               recorded_ids: set[str]):
    """The model a replay uses: ``--model`` (a params file or a `saguri train` directory),
    else the configured model file if it is the run's (the one its decisions name, else one
    attached to it), else the model attached to the run. Raises ConfigError if there is
    none."""
    from shared.contract.convert import model_params
    from shared.model.params import ModelParams

    if model_arg:
        p = Path(model_arg)
        return ModelParams.load(p / "params.npz" if p.is_dir() else p), "--model"
    try:
        path = cfg.model.params_path()
    except ConfigError:
        path = None
    if path is not None and path.is_file():
        params = ModelParams.load(path)
        if params.model_id in (recorded_ids or set(models)) or not (recorded_ids or models):
            return params, str(path)
    for mid in sorted(recorded_ids & set(models)) or sorted(models):
        try:
            return model_params(decode(models[mid], m.ModelReply)), f"attached model {mid}"
        except ContractError as e:
            raise RunFileError(f"attached model {mid} does not decode: {e}") from None
    raise ConfigError("no model for the replay: pass --model DIR (a `saguri train` output) "
                      "or --set model.dir=DIR; the run has no attached model"
                      + (f" and {path} is another model" if path is not None and path.is_file()
                         else ""))
