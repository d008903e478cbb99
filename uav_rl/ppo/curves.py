"""Training curves: mean return and goal rate per iteration (the paper's Figs. 3 and 4)."""

from __future__ import annotations

import pathlib
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def plot(records: list[dict[str, Any]], path: str | pathlib.Path) -> None:
    """Writes a two-panel PNG from metrics.jsonl records, one line per seed."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    seeds = sorted({r["seed"] for r in records})
    for seed in seeds:
        rs = [r for r in records if r["seed"] == seed]
        it = [r["iteration"] for r in rs]
        nan = float("nan")
        ret = [nan if r["mean_return"] is None else r["mean_return"] for r in rs]
        goal = [nan if r["goal_rate"] is None else r["goal_rate"] for r in rs]
        label = f"seed {seed}"
        axes[0].plot(it, ret, marker=".", label=label)
        axes[1].plot(it, goal, marker=".", label=label)
    axes[0].set(xlabel="iteration", ylabel="mean episode return", title="Mean reward (Fig. 3)")
    axes[1].set(
        xlabel="iteration", ylabel="goal rate", title="Goal rate (Fig. 4)", ylim=(-0.02, 1.02)
    )
    for ax in axes:
        ax.grid(alpha=0.3)
    if len(seeds) > 1:
        axes[1].legend()
    fig.savefig(path, dpi=120)
    plt.close(fig)
