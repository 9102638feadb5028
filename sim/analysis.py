"""What each modality of a dataset tells apart (`saguri sim analyse DIR`).

For n seeds the MHDP is fitted on the training bags of all modalities and of each modality
alone; reported: the median adjusted Rand index against labels.csv, and for each modality the
pairs of reference groups it separates: groups a and b count as separated by a fit when no
fitted category holds objects of both; a pair is "separated" when that holds in a majority of
seeds.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np

from shared.data.dataset import DatasetError, load_dataset
from shared.model.metrics import adjusted_rand_index
from shared.model.mhdp import MHDP


def _separated(labels: np.ndarray, fitted: np.ndarray, a: int, b: int) -> bool:
    return not (set(fitted[labels == a]) & set(fitted[labels == b]))


def _names(root) -> dict[int, str]:
    path = root / "objects.csv"
    if not path.is_file():
        return {}
    out = {}
    for line in path.read_text().splitlines()[1:]:
        f = line.split(",")
        out[int(f[3])] = f[4]
    return out


def analyse(root, n_seeds: int = 5, n_iter: int = 200, n_burnin: int = 100) -> dict:
    ds = load_dataset(root)
    if ds.labels is None:
        raise DatasetError(f"{root}: no labels.csv; the analysis needs reference groups")
    labels = ds.labels
    groups = sorted(set(int(g) for g in labels))
    names = _names(ds.root)
    sets = {"all": ds.modalities} | {m: (m,) for m in ds.modalities}
    result = {"data": str(ds.root), "n_seeds": n_seeds, "groups": {str(g): names.get(g, str(g))
                                                                    for g in groups}}
    table = {}
    for name, mods in sets.items():
        aris, seps = [], []
        for seed in range(n_seeds):
            model = MHDP(n_iter=n_iter, n_burnin=n_burnin, random_state=seed)
            model.fit({m: ds.training[m] for m in mods})
            fitted = np.asarray(model.labels_)
            aris.append(adjusted_rand_index(labels, fitted))
            seps.append([_separated(labels, fitted, a, b) for a, b in combinations(groups, 2)])
        share = np.mean(seps, axis=0)
        pairs = list(combinations(groups, 2))
        table[name] = {
            "ari_median": float(np.median(aris)), "ari": [float(a) for a in aris],
            "separated": [[a, b] for (a, b), s in zip(pairs, share, strict=True) if s > 0.5],
            "not_separated": [[a, b] for (a, b), s in zip(pairs, share, strict=True)
                              if s <= 0.5]}
    result["results"] = table
    return result


def format_report(result: dict) -> str:
    groups = result["groups"]
    lines = [f"data: {result['data']}  (MHDP, {result['n_seeds']} seeds)",
             "groups: " + ", ".join(f"{g}={n}" for g, n in groups.items()),
             f"{'modalities':<10} {'median ARI':>10}  not separated (group pairs)"]
    for name, r in result["results"].items():
        pairs = " ".join(f"{a}-{b}" for a, b in r["not_separated"]) or "-"
        lines.append(f"{name:<10} {r['ari_median']:>10.3f}  {pairs}")
    return "\n".join(lines)
