"""Figures: the arena from above (the paper's Fig. 2) with trajectories drawn over it."""

from __future__ import annotations

import pathlib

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
) -> tuple[dict[str, np.ndarray], str]:
    """Test episodes with trajectories of a run directory's policy, or of a baseline
    (`policy="greedy"` / `"oracle"`). Episode i is the same start and goal as episode i of
    `python -m uav_rl.evaluate` (key fold_in(key(EVAL_KEY), i)). Returns the episodes of
    `evaluation.run_episodes(..., record_trajectory=True)` and a title."""
    import jax

    from uav_rl import baselines, evaluation
    from uav_rl.env import make_env
    from uav_rl.policy import load_policy
    from uav_rl.ppo.runner import EVAL_KEY

    env = make_env(split=split)
    key = jax.random.key(EVAL_KEY)
    kwargs = dict(record_trajectory=True)
    if policy == "greedy":
        act = baselines.greedy_policy(env)
        title = "greedy baseline"
    elif policy == "oracle":
        act, plan = baselines.oracle_policy(env)
        kwargs["act_params"] = plan
        title = "oracle baseline"
    else:
        run_dir = pathlib.Path(policy)
        if not (run_dir / "config.json").exists():
            raise ValueError(
                f"policy must be 'greedy', 'oracle' or a run directory with config.json; "
                f"got {str(policy)!r}"
            )
        pi = load_policy(run_dir, deterministic=deterministic, seed_index=seed_index)

        def act(state, k):
            return pi(state.obs, k)

        title = f"{run_dir.name} (seed index {seed_index})"
    eps = evaluation.run_episodes(env, act, key, episodes, **kwargs)
    rate = float(np.mean(eps["goal_reached"]))
    return eps, f"{title}: {split} split, {rate:.0%} goals over {episodes} episodes"


def trajectories_figure(
    policy: str | pathlib.Path,
    path: str | pathlib.Path | None = None,
    *,
    episodes: int = 100,
    split: str = "test",
    seed_index: int = 0,
    deterministic: bool = True,
):
    """The arena (Fig. 2) with `episodes` test trajectories of a run directory's policy (or of
    `"greedy"` / `"oracle"`), coloured by outcome; saved to `path` when given. Returns
    (figure, episodes)."""
    from uav_rl.env import make_env

    eps, title = policy_episodes(
        policy, episodes=episodes, split=split, seed_index=seed_index, deterministic=deterministic
    )
    layout = make_env(split=split).config.layout
    fig = arena_figure(layout, eps, title=title, path=None, max_episodes=episodes)
    if path is not None:
        fig.savefig(path, dpi=130)
    return fig, eps
