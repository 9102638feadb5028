"""Synthetic multimodal objects for the paper's experiment 2, drawn from the MHDP's generative
process with documented parameters.

Defaults: 21 object types = 21 categories, 3 objects per type (63 objects), 20 modalities
"m01".."m20", each a codebook of 25 words; 200 tokens per object per modality in training and
again (a fresh draw) in test.

Word distributions. Modality m partitions the categories into g_m groups at random; each group
has one word distribution theta ~ Dirichlet(phi_concentration * 1_V) and every category of the
group uses it, so within modality m categories of the same group are indistinguishable. g_m grows
linearly from 2 (modality m01: only halves of the categories separable) to 8 (m20), so modalities
differ in how informative they are and no single one identifies a category: which modality helps
depends on what is already known, which is what active perception exploits. The partitions are
redrawn until every pair of categories is separated by at least `min_separating` modalities.

Objects. In the MHDP, object j draws pi_j ~ DP(lambda, beta) and each feature a category from
pi_j, then a word from that category's distribution in its modality. Here the object-level DP is
taken in its small-lambda limit: an object of type c has pi_j = e_c (all its features from
category c). One object (the last object of a randomly chosen type a) deliberately belongs to two
categories: pi_j = 0.5 e_a + 0.5 e_b, with b drawn among the categories separated from a in at
least `min_separating` modalities. Counts: X^m_j ~ Multinomial(n_tokens, pi_j @ phi^m).

The two-category object is a mixture in its test draw only; in training it is a pure object of
type a (``confusing_in_training=False``, the default). Reason: a per-token 50/50 mixture has,
per modality, the same likelihood as one category with the mixed word distribution, and the
object-level Polya urn charges about n log 2 nats for splitting n features evenly between two
categories, so a model trained on the mixture gives it a category of its own (most of its mass
on a dedicated category) and the "belongs to two known categories" test would be moot. With
True, the training draw is the mixture too.

Everything is drawn from one numpy Generator seeded with `seed`: same seed, same data.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shared.data.dataset import DatasetError, write_dataset


@dataclass(frozen=True)
class SyntheticData:
    modalities: tuple[str, ...]
    training: dict[str, np.ndarray]   # m -> (J, V) int64
    test: dict[str, np.ndarray]       # m -> (J, V) int64, a second draw of each object
    categories: np.ndarray            # (J,) int64 object type = main category, 0-based
    phi: dict[str, np.ndarray]        # m -> (C, V) true word distribution of each category
    groups: dict[str, np.ndarray]     # m -> (C,) group of each category (same group = same phi)
    mixtures: np.ndarray              # (J, C) true category mixture pi_j of each test draw
    training_mixtures: np.ndarray     # (J, C) the same for the training draw
    confusing_object: int             # 0-based row of the two-category object (object id + 1)
    confusing_categories: tuple[int, int]
    seed: int

    @property
    def labels(self) -> np.ndarray:
        """1-based reference groups, as in labels.csv of the paper's data."""
        return self.categories + 1


def _check_int(name: str, value, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise DatasetError(f"{name} must be an int >= {low}, got {value!r}")
    return int(value)


def _partitions(rng, n_cat: int, n_groups: np.ndarray, min_separating: int,
                max_tries: int = 1000) -> np.ndarray:
    for _ in range(max_tries):
        groups = np.empty((len(n_groups), n_cat), dtype=np.int64)
        for m, g in enumerate(n_groups):
            groups[m] = np.arange(n_cat)[rng.permutation(n_cat)] % g  # every group non-empty
        separated = (groups[:, :, None] != groups[:, None, :]).sum(axis=0)
        np.fill_diagonal(separated, min_separating)
        if separated.min() >= min_separating:
            return groups
    raise DatasetError(f"could not separate every category pair in {min_separating} "
                       "modalities; lower min_separating or use more groups")


def generate_synthetic(seed: int = 0, n_types: int = 21, objects_per_type: int = 3,
                       n_modalities: int = 20, n_bins: int = 25, n_tokens: int = 200,
                       min_groups: int = 2, max_groups: int = 8,
                       phi_concentration: float = 0.5, min_separating: int = 2,
                       confusing: bool = True, confusing_in_training: bool = False
                       ) -> SyntheticData:
    """Draw a synthetic experiment-2 dataset (see the module docstring for the process)."""
    seed = _check_int("seed", seed, 0)
    n_types = _check_int("n_types", n_types, 2)
    objects_per_type = _check_int("objects_per_type", objects_per_type, 1)
    n_modalities = _check_int("n_modalities", n_modalities, 1)
    n_bins = _check_int("n_bins", n_bins, 2)
    n_tokens = _check_int("n_tokens", n_tokens, 1)
    min_groups = _check_int("min_groups", min_groups, 1)
    max_groups = _check_int("max_groups", max_groups, min_groups)
    if max_groups > n_types:
        raise DatasetError(f"max_groups ({max_groups}) exceeds n_types ({n_types})")
    min_separating = _check_int("min_separating", min_separating, 0)
    if not (np.isfinite(phi_concentration) and phi_concentration > 0):
        raise DatasetError(f"phi_concentration must be > 0, got {phi_concentration}")

    rng = np.random.default_rng(seed)
    mods = tuple(f"m{i + 1:02d}" for i in range(n_modalities))
    n_groups = np.rint(np.linspace(min_groups, max_groups, n_modalities)).astype(np.int64)
    groups = _partitions(rng, n_types, n_groups, min_separating)
    phi = {}
    for m, name in enumerate(mods):
        theta = rng.dirichlet(np.full(n_bins, phi_concentration), size=n_groups[m])
        phi[name] = theta[groups[m]]

    categories = np.repeat(np.arange(n_types, dtype=np.int64), objects_per_type)
    mixtures = np.eye(n_types)[categories]
    conf, pair = -1, (-1, -1)
    if confusing:
        a = int(rng.integers(n_types))
        separated = (groups != groups[:, [a]]).sum(axis=0)
        options = np.flatnonzero(separated >= max(min_separating, 1))
        b = int(rng.choice(options))
        conf = a * objects_per_type + objects_per_type - 1
        mixtures[conf] = 0.0
        mixtures[conf, [a, b]] = 0.5
        pair = (a, b)

    train_mix = mixtures.copy()
    if confusing and not confusing_in_training:
        train_mix[conf] = np.eye(n_types)[pair[0]]

    def draw(mix) -> dict[str, np.ndarray]:
        return {m: np.stack([rng.multinomial(n_tokens, mix[j] @ phi[m])
                             for j in range(len(categories))]).astype(np.int64) for m in mods}

    training = draw(train_mix)
    test = draw(mixtures)
    return SyntheticData(mods, training, test, categories,
                         phi, {m: groups[i] for i, m in enumerate(mods)}, mixtures, train_mix,
                         conf, pair, seed)


def write_synthetic(root: str | os.PathLike, data: SyntheticData) -> Path:
    """Write `data` in the experiment-1 layout (training/, test/, labels.csv)."""
    return write_dataset(root, data.training, test=data.test, labels=data.labels)
