"""Figures: the arena from above (the paper's Fig. 2) with trajectories drawn over it."""

from __future__ import annotations

import pathlib
from collections.abc import Callable
from typing import Any

import matplotlib.patches as mpatches
import matplotlib.pyplot as plt  # the backend is the user's (inline in Jupyter, Agg headless)
import numpy as np

from uav_rl.layout import Layout

OUTCOME_STYLE = {  # outcome -> (colour, label)
    "goal": ("tab:green", "goal reached"),
    "collision": ("tab:red", "collision"),
    "timeout": ("tab:orange", "timeout"),
}


def draw_arena(layout: Layout, ax=None, show_rects: bool = True):
    """Obstacles in grey, training rectangles in red and test rectangles in blue (Fig. 2)."""
    if ax is None:
        _, ax = plt.subplots(figsize=(6.5, 6.5))
    h = layout.half_extent_m
    ax.add_patch(mpatches.Rectangle((-h, -h), 2 * h, 2 * h, fill=False, lw=1.5, color="k"))
    for b in layout.boxes:
        corner = np.array([-b.half_x_m, -b.half_y_m])
        c, s = np.cos(b.yaw_rad), np.sin(b.yaw_rad)
        xy = np.array([b.x_m, b.y_m]) + np.array([[c, -s], [s, c]]) @ corner
        ax.add_patch(
            mpatches.Rectangle(
                xy, 2 * b.half_x_m, 2 * b.half_y_m, angle=np.degrees(b.yaw_rad), color="0.45"
            )
        )
    for p in layout.pillars:
        ax.add_patch(mpatches.Circle((p.x_m, p.y_m), p.radius_m, color="0.45"))
    if show_rects:
        for rects, colour, label in (
            (layout.train_rects, "tab:red", "train start/goal"),
            (layout.test_rects, "tab:blue", "test start/goal"),
        ):
            for i, r in enumerate(rects):
                ax.add_patch(
                    mpatches.Rectangle(
                        (r.x_min, r.y_min),
                        r.x_max - r.x_min,
                        r.y_max - r.y_min,
                        fill=False,
                        lw=2,
                        color=colour,
                        label=label if i == 0 else None,
                    )
                )
    ax.set_xlim(-h - 0.5, h + 0.5)
    ax.set_ylim(-h - 0.5, h + 0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    return ax


def draw_trajectories(ax, episodes: dict[str, np.ndarray], max_episodes: int | None = None):
    """Trajectories from `evaluation.run_episodes(..., record_trajectory=True)`, coloured by
    outcome (goal / collision / timeout); starts as dots, goals as stars."""
    n = len(episodes["goal_reached"])
    shown = set()
    for i in range(n if max_episodes is None else min(n, max_episodes)):
        outcome = (
            "goal"
            if episodes["goal_reached"][i]
            else "timeout"
            if episodes["timeout"][i]
            else "collision"
        )
        colour, label = OUTCOME_STYLE[outcome]
        xy = episodes["xy"][i][episodes["valid"][i]]
        ax.plot(
            xy[:, 0],
            xy[:, 1],
            color=colour,
            lw=0.9,
            alpha=0.8,
            label=None if outcome in shown else label,
        )
        shown.add(outcome)
        ax.plot(*episodes["start"][i, :2], "o", color=colour, ms=3)
        ax.plot(*episodes["goal"][i, :2], "*", color="k", ms=6)
    return ax


def arena_figure(
    layout: Layout,
    episodes: dict[str, np.ndarray] | None = None,
    title: str | None = None,
    path: str | None = None,
    max_episodes: int = 100,
):
    """The arena, optionally with trajectories; saved to `path` (PNG) when given."""
    fig, ax = plt.subplots(figsize=(7, 7))
    draw_arena(layout, ax)
    if episodes is not None:
        draw_trajectories(ax, episodes, max_episodes)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=3, fontsize=8, frameon=False)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    if path:
        fig.savefig(path, dpi=130)
    return fig


def policy_episodes(
    policy: str | pathlib.Path,
    *,
    episodes: int = 100,
    split: str = "test",
    seed_index: int = 0,
    deterministic: bool = True,
    world: str | None = None,
    eval_key: int | None = None,
    skipped: Callable[..., None] | None = None,
) -> tuple[dict[str, np.ndarray], str, Any]:
    """Test episodes with trajectories of a run directory's policy, or of a baseline
    (`policy="greedy"` / `"oracle"`), on the run's env (the paper's for a baseline) or on world
    family `world`. Episode i is the same start, goal and world as episode i of
    `python -m uav_rl.evaluate` (key fold_in(key(EVAL_KEY), i); `eval_key` for another key).
    Returns the episodes of `evaluation.run_episodes(..., record_trajectory=True)`, a title and
    the env. ValueError for a policy that is no baseline and no run directory. The run's newest
    checkpoint is read, or given `skipped` its newest intact one (`policies.policy_source`)."""
    import jax

    from uav_rl import evaluation
    from uav_rl.runs import policies

    env = policies.source_env(policy, split=split, world=world)
    source = policies.policy_source(
        policy, env, deterministic=deterministic, seed_index=seed_index, skipped=skipped
    )
    key = jax.random.key(evaluation.EVAL_KEY if eval_key is None else eval_key)
    eps = evaluation.run_episodes(
        env, source.act, key, episodes, record_trajectory=True, **source.episode_kwargs
    )
    title = source.title
    rate = float(np.mean(eps["goal_reached"]))
    family = env.config.world.family
    where = f"{split} split" if family == "paper" else f"held-out {family} worlds"
    if family != "paper" and split == "train":
        where = f"training-split {family} worlds"
    return eps, f"{title}: {where}, {rate:.0%} goals over {episodes} episodes", env


def worlds_figure(env, episodes: dict[str, np.ndarray], title: str | None = None, panels: int = 9):
    """The first `panels` episodes of a sampled-world env, each over its own world."""
    n = min(panels, len(episodes["goal_reached"]))
    cols = int(np.ceil(np.sqrt(n)))
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.3 * cols, 3.3 * rows + 0.6), squeeze=False)
    layouts = env.worlds.layouts(episodes["world_id"][:n])
    for i, ax in enumerate(axes.ravel()):
        if i >= n:
            ax.axis("off")
            continue
        draw_arena(layouts[i], ax, show_rects=False)
        draw_trajectories(ax, {k: v[i : i + 1] for k, v in episodes.items()})
        ax.set_title(f"world {int(episodes['world_id'][i])}", fontsize=8)
        ax.set_xlabel("")
        ax.set_ylabel("")
        ax.tick_params(labelsize=6)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def trajectories_figure(
    policy: str | pathlib.Path,
    path: str | pathlib.Path | None = None,
    *,
    episodes: int = 100,
    split: str = "test",
    seed_index: int = 0,
    deterministic: bool = True,
    world: str | None = None,
    eval_key: int | None = None,
    skipped: Callable[..., None] | None = None,
):
    """The arena (Fig. 2) with `episodes` test trajectories of a run directory's policy (or of
    `"greedy"` / `"oracle"`), coloured by outcome; saved to `path` when given. In sampled worlds
    (the run's, or family `world`) each of the first 9 episodes is drawn over its own world.
    Returns (figure, episodes). `skipped`: as `policy_episodes`'."""
    eps, title, env = policy_episodes(
        policy,
        episodes=episodes,
        split=split,
        seed_index=seed_index,
        deterministic=deterministic,
        world=world,
        eval_key=eval_key,
        skipped=skipped,
    )
    ids = eps["world_id"]
    if np.all(ids == ids[0]):  # one world for every episode (the fixed map): one arena
        layout = env.worlds.layouts(ids[:1])[0]
        fig = arena_figure(layout, eps, title=title, path=None, max_episodes=episodes)
    else:
        fig = worlds_figure(env, eps, title=title)
    if path is not None:
        fig.savefig(path, dpi=130)
    return fig, eps
