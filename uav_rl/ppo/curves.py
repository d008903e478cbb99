"""Training curves: mean return and goal rate per iteration or per env step (the paper's Figs. 3
and 4)."""

from __future__ import annotations

import pathlib
from typing import Any, Literal

from matplotlib.figure import Figure  # no pyplot: no backend or global figure state needed

X_LABELS = {"iteration": "iteration", "env_steps": "env steps"}
"""The x-axis options of `plot`: a metrics.jsonl key and its axis label."""


def plot(
    records: list[dict[str, Any]],
    path: str | pathlib.Path | None = None,
    *,
    x: Literal["iteration", "env_steps"] = "iteration",
) -> Figure:
    """A two-panel figure from metrics.jsonl records, one line per seed, against `x`: the
    iteration, or the cumulative env steps (which differ between seeds and iterations with
    complete-episode batches); written to `path` (PNG) when given. Returns the figure (Jupyter
    shows it)."""
    if x not in X_LABELS:
        raise ValueError(f"x must be one of {tuple(X_LABELS)}; got {x!r}")
    fig = Figure(figsize=(10, 3.8), layout="constrained")
    axes = fig.subplots(1, 2)
    seeds = sorted({r["seed"] for r in records})
    for seed in seeds:
        rs = [r for r in records if r["seed"] == seed]
        xs = [r[x] for r in rs]
        nan = float("nan")
        ret = [nan if r["mean_return"] is None else r["mean_return"] for r in rs]
        goal = [nan if r["goal_rate"] is None else r["goal_rate"] for r in rs]
        label = f"seed {seed}"
        axes[0].plot(xs, ret, marker=".", label=label)
        axes[1].plot(xs, goal, marker=".", label=label)
    xlabel = X_LABELS[x]
    axes[0].set(xlabel=xlabel, ylabel="mean episode return", title="Mean reward (Fig. 3)")
    axes[1].set(xlabel=xlabel, ylabel="goal rate", title="Goal rate (Fig. 4)", ylim=(-0.02, 1.02))
    for ax in axes:
        ax.grid(alpha=0.3)
    if len(seeds) > 1:
        axes[1].legend()
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig
