"""The features service: each ``RawSensing`` -> one ``Features`` (same episode and step).

Extraction is ``shared.features.extract`` with the codebooks of ``model.codebooks`` (or
``model.dir``/codebooks.npz). Raw data that already holds ``counts`` (dataset and synthetic
worlds) passes through validated, so no codebook is needed for them. Raw data that cannot be
turned into a bag is counted (``extract_errors``) and logged, never passed on.
"""

from __future__ import annotations

import logging

from shared.agentconfig import AgentConfig
from shared.bus.service import Service
from shared.config import ConfigError
from shared.contract import keys
from shared.contract import messages as m
from shared.features import Codebooks, FeatureError, extract

log = logging.getLogger("saguri.features")


def bag_of(raw: m.RawSensing, codebooks) -> m.Features:
    """The Features message for one raw observation (header episode/step kept)."""
    counts = extract(raw.modality, raw.data, codebooks)
    h = raw.header
    return m.Features(header=m.header(h.robot, h.source, h.episode, h.step),
                      object_id=raw.object_id, action=raw.action, modality=raw.modality,
                      counts=counts)


class FeatureService(Service):
    """Features: raw sensor data -> bag of features per modality."""

    name = "features"
    config_class = AgentConfig

    @classmethod
    def check_config(cls, cfg: AgentConfig) -> None:
        cfg.model.check(need_params=False)  # counts-only worlds need no codebooks
        if cfg.world.kind == "mujoco" and cfg.model.codebooks_path() is None:
            raise ConfigError("model.dir: the mujoco world's raw sensor data needs the "
                              "model's codebooks (codebooks.npz of a `saguri train --world "
                              "mujoco` model), and none is configured or trained yet")

    def setup(self) -> None:
        path = self.cfg.model.codebooks_path()
        self.codebooks = Codebooks.load(path) if path is not None else Codebooks()
        if path is not None:
            log.info("codebooks %s: %s", path, ", ".join(
                f"{k}={cb.size}" for k, cb in sorted(self.codebooks.items())))
        self.subscribe(keys.raw(self.robot, "*"), m.RawSensing, self.on_raw)

    def on_raw(self, raw: m.RawSensing, key: str) -> None:
        try:
            msg = bag_of(raw, self.codebooks)
        except FeatureError as e:
            self.counters["extract_errors"] += 1
            log.warning("episode %d step %d: %s", raw.header.episode, raw.header.step, e)
            return
        msg.header = self.header(raw.header.episode, raw.header.step)
        self.publish(keys.features(self.robot, raw.modality), msg)
