"""PNG figures like the paper's Fig. 3 (KL to the final state) and Fig. 4 (the two-category
object's posterior over steps). matplotlib with the Agg backend (no display needed)."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

ONE_ACTION = (("v_only", "initial only"), ("ig_min", "IG.min"), ("ig_mid", "IG.mid"),
              ("ig_max", "IG.max"))
STEP_STYLE = {"worst": ("worst case", "tab:red", "v"),
              "random_average": ("average", "tab:gray", "s"),
              "lazy_greedy": ("lazy greedy", "tab:orange", "x"),
              "greedy": ("greedy", "tab:blue", "o"), "best": ("best case", "tab:green", "^")}


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def kl_one_action_box(kl: dict, path: str | os.PathLike, initial: str = "v") -> Path:
    """Box plot of KL(final || after the initial modality + one action), per object."""
    fig, ax = plt.subplots(figsize=(5, 4))
    labels = [lab.replace("initial", initial) for _, lab in ONE_ACTION]
    data = [np.asarray(kl[k], dtype=float) for k, _ in ONE_ACTION]
    ax.boxplot(data, tick_labels=labels, showmeans=True)
    ax.set_ylabel("KL(final || after one action) [nats]")
    ax.set_title("KL to the final state after one action")
    ax.grid(axis="y", alpha=0.3)
    return _save(fig, Path(path))


def kl_per_step(steps: dict, path: str | os.PathLike, title: str = "") -> Path:
    """Mean KL to the final state after each action, one line per policy."""
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for key, (label, color, marker) in STEP_STYLE.items():
        if key in steps:
            y = np.asarray(steps[key], dtype=float)
            ax.plot(np.arange(y.size), y, label=label, color=color, marker=marker,
                    linestyle="--" if key == "lazy_greedy" else "-")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("number of actions after the initial observation")
    ax.set_ylabel("mean KL(final || current) [nats]")
    ax.set_title(title or "KL to the final state per step")
    ax.legend()
    ax.grid(alpha=0.3)
    return _save(fig, Path(path))


def posterior_over_steps(posteriors: dict, categories: tuple[int, int], orders: dict,
                         path: str | os.PathLike) -> Path:
    """Fig. 4: the two-category object's category posterior after each step, greedy vs
    random, as heat maps (category x step); its two reference categories are marked."""
    names = [k for k in ("greedy", "random_0") if k in posteriors]
    fig, axes = plt.subplots(1, len(names) + 1, figsize=(5.2 * (len(names) + 1), 4.2),
                             layout="constrained")
    for ax, name in zip(axes, names, strict=False):
        post = np.asarray(posteriors[name])
        im = ax.imshow(post.T, aspect="auto", origin="lower", cmap="viridis", vmin=0, vmax=1)
        for c in categories:
            ax.axhline(c, color="white", lw=0.6, ls=":")
        ax.set_title(f"{'greedy' if name == 'greedy' else 'random order'}")
        ax.set_xlabel("step")
        ax.set_ylabel("category")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        fig.colorbar(im, ax=ax, fraction=0.05, label="P(category)")
    ax = axes[-1]
    for name, style in zip(names, ("-", "--"), strict=False):
        post = np.asarray(posteriors[name])
        for c, color in zip(categories, ("tab:blue", "tab:orange"), strict=True):
            ax.plot(post[:, c], style, color=color,
                    label=f"{'greedy' if name == 'greedy' else 'random'}: category {c}")
    ax.axhline(0.3, color="gray", lw=0.8)
    ax.set_ylim(0, 1)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("step")
    ax.set_ylabel("posterior mass")
    ax.set_title("mass on the two reference categories")
    ax.legend(fontsize=7)
    return _save(fig, Path(path))


def is_png(path: str | os.PathLike) -> bool:
    with open(path, "rb") as f:
        return f.read(8) == b"\x89PNG\r\n\x1a\n"
