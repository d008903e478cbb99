"""The arena figure (the paper's Fig. 2) with trajectories."""

import pathlib
import shutil

import numpy as np
import pytest

from uav_rl import plotting
from uav_rl.layout import DEFAULT_LAYOUT
from uav_rl.runs.policies import resolve_run


def test_arena_figure_with_trajectories(tmp_path):
    t = np.linspace(0, 1, 11)[:, None]
    xy = np.stack([np.c_[-12 + 24 * t, 0 * t], np.c_[0 * t, -12 + 5 * t], np.c_[12 * t, 12 * t]])
    episodes = {
        "goal_reached": np.array([True, False, False]),
        "timeout": np.array([False, True, False]),
        "collision": np.array([False, False, True]),
        "xy": xy,
        "valid": np.ones(xy.shape[:2], bool),
        "start": np.c_[xy[:, 0], np.full(3, 1.5)],
        "goal": np.c_[xy[:, -1], np.full(3, 1.5)],
    }
    path = tmp_path / "arena.png"
    fig = plotting.arena_figure(DEFAULT_LAYOUT, episodes, title="t", path=str(path))
    assert path.stat().st_size > 10_000
    ax = fig.axes[0]
    labels = {h.get_label() for h in ax.get_legend().legend_handles}
    assert {"goal reached", "timeout", "collision", "train start/goal", "test start/goal"} <= labels
    n_obstacles = DEFAULT_LAYOUT.num_obstacles
    assert len(ax.patches) == 1 + n_obstacles + len(DEFAULT_LAYOUT.train_rects) + len(
        DEFAULT_LAYOUT.test_rects
    )
    # one line per episode through exactly its valid points, in its outcome's colour
    paths = [ln for ln in ax.get_lines() if len(ln.get_xdata()) > 1]
    assert len(paths) == len(xy)
    for i, (ln, outcome) in enumerate(zip(paths, ("goal", "timeout", "collision"), strict=True)):
        np.testing.assert_allclose(np.c_[ln.get_xdata(), ln.get_ydata()], xy[i])
        assert ln.get_color() == plotting.OUTCOME_STYLE[outcome][0]


def test_trajectories_stop_at_the_episode_end():
    xy = np.zeros((2, 6, 2))
    xy[:, :, 0] = np.arange(6)
    valid = np.array([[1, 1, 1, 0, 0, 0], [1, 1, 1, 1, 1, 1]], bool)  # first ended at step 3
    episodes = {
        "goal_reached": np.array([True, True]),
        "timeout": np.array([False, False]),
        "collision": np.array([False, False]),
        "xy": xy,
        "valid": valid,
        "start": np.zeros((2, 3)),
        "goal": np.ones((2, 3)),
    }
    fig = plotting.arena_figure(DEFAULT_LAYOUT, episodes, max_episodes=1)
    paths = [ln for ln in fig.axes[0].get_lines() if len(ln.get_xdata()) > 1]
    assert len(paths) == 1 and list(paths[0].get_xdata()) == [0, 1, 2]


def test_plot_cli_draws_a_policy(tmp_path, capsys):
    from uav_rl import plot

    out = tmp_path / "greedy.png"
    # 4 episodes: the batch of test_baselines' greedy rollout, whose compiled program this reuses
    plot.main(["--policy", "greedy", "--episodes", "4", "--out", str(out)])
    assert out.stat().st_size > 10_000
    assert "/4 goals; wrote" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, names",
    [
        (["--policy", "greedy", "--episodes", "0"], "--episodes"),
        (["--policy", "trained"], "RUN"),
        (["no/such/run"], "RUN"),
        (["--policy", "random"], "--policy"),
    ],
)
def test_plot_cli_bad_flags(argv, names, capsys):
    from uav_rl import plot

    with pytest.raises(SystemExit) as e:
        plot.main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and names in err, err


def test_plot_default_outputs_and_shared_flags(tmp_path, monkeypatch):
    """Into the run directory by default; a shipped policy or a baseline into the working
    directory; the same --stochastic / --seed-index as evaluate and render."""
    from uav_rl import plot

    run = tmp_path / "fast"
    shutil.copytree(resolve_run("pretrained:fast"), run)
    monkeypatch.chdir(tmp_path)
    assert plot.parse([str(run)]).out == run / "trajectories_test_argmax_100.png"
    args = plot.parse([str(run), "--stochastic", "--seed-index", "1", "--episodes", "9"])
    assert not args.deterministic and args.seed_index == 1
    assert args.out == run / "trajectories_test_sampled_9_seed1.png"
    args = plot.parse(["pretrained:random", "--world", "city"])
    assert args.out == pathlib.Path("trajectories_pretrained-random_world-city_test_argmax_100.png")
    assert plot.parse(["--policy", "oracle"]).out == pathlib.Path(
        "trajectories_oracle_test_100.png"
    )
