"""Robustness: each policy's goal rate on held-out worlds against the strength of one
perturbation at a time, the rest of the env ideal.

    python experiments/robustness.py                                  # the shipped policies
    python experiments/robustness.py --policies pretrained:fast runs/mine --episodes 2000
    python experiments/robustness.py --smoke                          # tiny CPU check

Every policy flies its own observation (its run's env config) with every randomisation field
at its default (`EnvConfig.ideal`), then one perturbation swept over
`PERTURBATIONS`' strengths: depth noise, pixel dropout, observation and action latency, a
heavier airframe, a constant wind (through the realistic linear drag). Episodes are drawn on
the test split of a mixture of the held-out families (the paper map's test rectangles and the
families no policy trains on, `--families`), the same episodes for every policy and strength
(episode i from fold_in(key(EVAL_KEY), i)); outcomes are pooled and broken down by family
(`worlds.family_names`), with Wilson intervals. One env (and one compiled rollout) per policy
and strength.

Writes experiments/results/robustness_<device>.json (or --out), provenance inside, and
experiments/results/figures/robustness_<device>.png: one panel per perturbation, goal rate
against strength, a line per policy.
"""

from __future__ import annotations

import dataclasses
import pathlib
import tempfile
import time

import jax
import numpy as np
import tyro
from common import RESULTS, device_slug, provenance, run_parts, write_result

from uav_rl import config as env_config
from uav_rl import evaluation, worlds
from uav_rl.evaluation import EVAL_KEY
from uav_rl.runs import policies


@dataclasses.dataclass(frozen=True)
class Perturbation:
    """One perturbation: `field` of `EnvConfig` set to each strength (a (s, s) range where
    `as_range`: the same value in every episode), with `fixed` beside it."""

    label: str
    field: str
    strengths: tuple[float, ...]
    as_range: bool = False
    fixed: tuple[tuple[str, object], ...] = ()

    def overrides(self, strength: float) -> dict:
        value = (strength, strength) if self.as_range else strength
        return {self.field: value, **dict(self.fixed)}


DRAG = float(np.mean(env_config.REALISTIC_DYNAMICS["linear_drag_n_s_m"]))
PERTURBATIONS = {
    "depth_noise": Perturbation("depth noise std (fraction of depth)", "depth_noise_std",
                                (0.0, 0.05, 0.1, 0.2)),
    "dropout": Perturbation("pixel dropout (probability)", "depth_dropout", (0.0, 0.1, 0.2, 0.4)),
    "obs_latency": Perturbation("observation latency (control steps)", "obs_latency_steps",
                                (0, 1, 2, 3), as_range=True),
    "action_latency": Perturbation("action latency (control steps)", "action_latency_steps",
                                   (0, 1, 2, 3), as_range=True),
    "mass": Perturbation("mass error (fraction, heavier)", "mass_error", (0.0, 0.1, 0.2, 0.3),
                         as_range=True),
    "wind": Perturbation(f"wind speed (m/s, drag {DRAG:.2f} N s/m)", "wind_speed_m_s",
                         (0.0, 1.0, 2.0, 3.0), as_range=True,
                         fixed=(("linear_drag_n_s_m", (DRAG, DRAG)),)),
}  # fmt: skip
"""Name -> what is swept and its strengths (the first the unperturbed env, save wind's drag)."""

SMOKE = {"episodes": 8, "batch_size": 8, "max_episode_steps": 20}


@dataclasses.dataclass(frozen=True)
class Args:
    policies: tuple[str, ...] = ("pretrained:fast", "pretrained:random")
    """Policy sources: `pretrained:NAME` or run directories."""
    families: tuple[str, ...] = ("paper", "forest", "city", "maze")
    """The held-out mixture's families, equal weights ("paper" flies its test rectangles)."""
    perturbations: tuple[str, ...] = tuple(PERTURBATIONS)
    """Which of `PERTURBATIONS` to sweep."""
    episodes: int = 1000
    """Episodes per policy and strength (split by weight among the families)."""
    batch_size: int = 1000
    """Episodes run in parallel."""
    max_episode_steps: int | None = None
    """Override the episode limit (the smoke check's)."""
    out: pathlib.Path | None = None
    """Result JSON; default experiments/results/robustness_<device>.json."""
    smoke: bool = False
    """Tiny sizes for a CPU check of the protocol; its numbers mean nothing."""
    jobs: int = 1
    """Sweep in this many processes at once, one (policy, perturbation) each, merged into one
    result: the sweep's time is mostly XLA compiling a rollout per strength, which the host's
    cores do in parallel. 1: everything in this process."""


def held_out_world(families: tuple[str, ...]) -> worlds.WorldConfig:
    """The mixture of `families` with equal weights."""
    return worlds.FAMILIES["mix"].replace(mixture=tuple((f, 1.0) for f in families))


def summary(eps: dict, names: np.ndarray) -> dict:
    """Goal rate with its Wilson interval, collision rate, pooled and per family."""

    def one(mask):
        n = int(mask.sum())
        goals = int(eps["goal_reached"][mask].sum())
        return {
            "episodes": n,
            "goal_rate": goals / max(n, 1),
            "goal_rate_ci95": list(evaluation.wilson_interval(goals, n)) if n else None,
            "collision_rate": float(eps["collision"][mask].mean()) if n else None,
        }

    return {
        "pooled": one(np.ones(len(names), bool)),
        "per_family": {f: one(names == f) for f in sorted(set(names))},
    }


def sweep(args: Args, save=lambda results: None) -> dict:
    key = jax.random.key(EVAL_KEY)
    world = held_out_world(args.families)
    results: dict = {}
    for source in args.policies:
        run = policies.source_run(source)
        base = policies.load_env_config(run).ideal().replace(world=world, split="test")
        if args.max_episode_steps:
            base = base.replace(max_episode_steps=args.max_episode_steps)
        rows: dict = {}
        for name in args.perturbations:
            pert = PERTURBATIONS[name]
            points = []
            for strength in pert.strengths:
                t0 = time.perf_counter()
                env = policies.env_for(base.replace(**pert.overrides(strength)))
                src = policies.policy_source(source, env)
                eps = evaluation.run_episodes(
                    env, src.act, key, args.episodes, batch_size=args.batch_size,
                    **src.episode_kwargs,
                )  # fmt: skip
                point = {"strength": strength, **summary(eps, worlds.family_names(
                    eps["world_id"], world))}  # fmt: skip
                point["wall_s"] = time.perf_counter() - t0
                points.append(point)
                print(
                    f"{source:>20} {name:>15} {strength:>5}: goal rate "
                    f"{point['pooled']['goal_rate']:.3f} ({point['wall_s']:.1f} s)",
                    flush=True,
                )
            rows[name] = points
            results[source] = rows
            save(results)
    return results


def sweep_in_jobs(args: Args, out: pathlib.Path) -> dict:
    """`sweep`'s result, each (policy, perturbation) swept by this script in its own process
    (`args.jobs` at once, `common.run_parts`), then merged."""
    cells = {
        f"{i}_{name}": (source, name)
        for i, source in enumerate(args.policies)
        for name in args.perturbations
    }
    steps = ["--max-episode-steps", str(args.max_episode_steps)] if args.max_episode_steps else []
    parts = run_parts(
        __file__,
        {
            part: [
                "--policies",
                source,
                "--perturbations",
                name,
                "--families",
                *args.families,
                "--episodes",
                str(args.episodes),
                "--batch-size",
                str(args.batch_size),
                *steps,
            ]  # fmt: skip
            for part, (source, name) in cells.items()
        },
        args.jobs,
        out,
    )
    results: dict = {}
    for part, (source, name) in cells.items():
        results.setdefault(source, {})[name] = parts[part]["results"][source][name]
    return results


def figure(result: dict, path: pathlib.Path) -> pathlib.Path:
    """One panel per perturbation: pooled goal rate (Wilson interval) against strength."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = result["args"]["perturbations"]
    cols = 3
    rows = -(-len(names) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.2 * rows), squeeze=False)
    for ax, name in zip(axes.ravel(), names, strict=False):
        for source, per in result["results"].items():
            pts = per.get(name, [])
            x = [p["strength"] for p in pts]
            y = [p["pooled"]["goal_rate"] for p in pts]
            lo = [p["pooled"]["goal_rate_ci95"][0] for p in pts]
            hi = [p["pooled"]["goal_rate_ci95"][1] for p in pts]
            ax.plot(x, y, marker="o", label=source)
            ax.fill_between(x, lo, hi, alpha=0.2)
        ax.set_xlabel(PERTURBATIONS[name].label)
        ax.set_ylabel("goal rate (held-out worlds)")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(names) :]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> None:
    args = tyro.cli(Args, args=argv)
    if args.smoke:
        args = dataclasses.replace(args, **SMOKE)
    for name in args.perturbations:
        if name not in PERTURBATIONS:
            raise SystemExit(f"--perturbations must be among {tuple(PERTURBATIONS)}; got {name!r}")
    slug = device_slug()
    default = pathlib.Path(tempfile.mkdtemp()) if args.smoke else RESULTS  # smoke: not a result
    out = args.out or default / f"robustness_{slug}.json"
    result = {
        "provenance": provenance(),
        "args": {**dataclasses.asdict(args), "out": str(out)},
        "protocol": __doc__.split("\n\n")[2].strip(),
    }
    t0 = time.perf_counter()

    def save(results: dict) -> None:  # after every sweep: a run cut short keeps what it did
        result.update(results=results, wall_s=time.perf_counter() - t0)
        write_result(out, result)

    if args.jobs < 1:
        raise SystemExit(f"--jobs must be >= 1; got {args.jobs}")
    save(sweep_in_jobs(args, out) if args.jobs > 1 else sweep(args, save))
    fig = figure(result, pathlib.Path(out).parent / "figures" / f"robustness_{slug}.png")
    print(f"wrote {out} and {fig}")


if __name__ == "__main__":
    main()
