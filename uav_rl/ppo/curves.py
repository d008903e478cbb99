"""Training curves: mean return and goal rate per iteration (the paper's Figs. 3 and 4)."""

from __future__ import annotations

import pathlib
from typing import Any

from matplotlib.figure import Figure  # no pyplot: no backend or global figure state needed


def plot(records: list[dict[str, Any]], path: str | pathlib.Path | None = None) -> Figure:
    """A two-panel figure from metrics.jsonl records, one line per seed; written to `path`
    (PNG) when given. Returns the figure (Jupyter shows it)."""
    fig = Figure(figsize=(10, 3.8), layout="constrained")
    axes = fig.subplots(1, 2)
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
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig
