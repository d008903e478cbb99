"""Writes experiments/REPORT.md from the result files in experiments/results/.

    python experiments/report.py

Every number in the report is read from a JSON file in results/ (device, versions, command and
commit inside it); the curve figure is redrawn from the reproduction JSON. Sections whose result
file is missing say so.
"""

from __future__ import annotations

import json
import pathlib
import shlex
from typing import Any

from common import HERE, RESULTS, curves_figure, interval, reproduction_table

REPORT = HERE / "REPORT.md"


def _load(pattern: str) -> list[tuple[pathlib.Path, dict[str, Any]]]:
    return [(p, json.loads(p.read_text())) for p in sorted(RESULTS.glob(pattern))]


SCRATCH = ("/root/out/", "/tmp/")
"""Where a result's command wrote on the machine it ran on; the report shows commands as a user
types them: result files at their default place, run directories under runs/."""


def as_typed(command: str) -> str:
    """`command` with the machine's paths taken out: `--out` / `--out-dir` of a script under
    its default (the results folder) dropped, a run directory's path as under runs/
    (`_as_run_path`: `--runs-dir /tmp/gen` -> `--runs-dir runs/gen`)."""
    out: list[str] = []
    words = shlex.split(command)
    script = any(w.startswith("experiments/") for w in words)
    skip = False
    for i, w in enumerate(words):
        if skip:
            skip = False
            continue
        nxt = words[i + 1] if i + 1 < len(words) else ""
        if script and w in ("--out", "--out-dir") and nxt.startswith(SCRATCH):
            skip = True
            continue
        out.append(_as_run_path(w))
    return " ".join(shlex.quote(w) if w != ";" else w for w in out)


def _as_run_path(word: str) -> str:
    """An absolute path of the machine a command ran on as the user's run directory: from its
    last `runs` component on (`/x/y/runs/general` -> `runs/general`), else under runs/ where it
    is under `SCRATCH` (`/tmp/gen` -> `runs/gen`); any other word as it is."""
    if not word.startswith("/"):
        return word
    parts = pathlib.PurePosixPath(word).parts
    if "runs" in parts:
        last = len(parts) - 1 - parts[::-1].index("runs")
        return str(pathlib.PurePosixPath(*parts[last:]))
    for prefix in SCRATCH:
        if word.startswith(prefix):
            return "runs/" + word[len(prefix) :]
    return word


def _prov(r: dict) -> str:
    v = r.get("versions", {})
    commit = str(r.get("commit", "unknown"))[:7]
    return (
        f"{r.get('device', '?')}, jax {v.get('jax', '?')}, mujoco-mjx {v.get('mujoco-mjx', '?')}, "
        f"commit `{commit}`, command `{as_typed(r.get('command', '?'))}`"
    )


def _cap_notes(result: dict) -> list[str]:
    """A line per preset with seeds that stopped at the iteration cap, not by the rule."""
    out = []
    for name, rec in result["presets"].items():
        capped = [s["seed"] for s in rec["per_seed"] if s["stop_reason"] == "max_iterations"]
        if capped:
            cap = rec["config"]["max_iterations"]
            out.append(
                f"`{name}`: {len(capped)} of {len(rec['per_seed'])} seeds stopped at the cap of "
                f"{cap} iterations, not by the goal-rate rule (seeds {capped}); the paper's run "
                "had no cap."
            )
    return out + [""] if out else []


def _section_reproduction() -> list[str]:
    out = ["## Reproducing the paper (`reproduce_paper.py`)", ""]
    files = _load("paper_*.json")
    if not files:
        return out + ["Not run yet: `python experiments/reproduce_paper.py`.", ""]
    for path, r in files:
        curves = curves_figure(r, RESULTS / "figures" / f"{path.stem}_curves.png")
        out += [
            f"From `results/{path.name}`: {_prov(r)}.",
            "",
            reproduction_table(r),
            "",
            "Test split (start/goal rectangles never seen in training), argmax policy; episode i "
            "has the same start and goal for every policy. Pooled intervals are Wilson intervals "
            "over all seeds' episodes together; the per-seed range shows the spread between "
            "seeds.",
            "",
            *_cap_notes(r),
            f"![Mean return and goal rate per iteration](results/figures/{curves.name})",
            "",
        ]
        figs = r.get("figures", {})
        cells = [
            f"![{k}](results/{figs[k]})"
            for k in ("trajectories_paper", "trajectories_fast", "trajectories_oracle")
            if k in figs and (RESULTS / figs[k]).exists()
        ]
        if cells:
            out += [
                "Test trajectories of seed 0 (the paper's 100 test episodes; green: goal, red: "
                "collision, orange: timeout; train rectangles red, test rectangles blue):",
                "",
                "| " + " | ".join(c.split("](")[0][2:] for c in cells) + " |",
                "|" + "---|" * len(cells),
                "| " + " | ".join(cells) + " |",
                "",
            ]
    return out


def _section_bench_train() -> list[str]:
    out = ["## Time to train (`bench_train.py`)", ""]
    files = _load("bench_train_*.json")
    if not files:
        return out + ["Not run yet: `python experiments/bench_train.py`.", ""]
    for path, r in files:
        out += [
            f"From `results/{path.name}`: {_prov(r)}.",
            "",
            "Per seed, test split, argmax policy; compile, training and process start to trained "
            "exclude the evaluation.",
            "",
            "| preset | seeds (vmapped) | compile s | training s | process start to trained s "
            "| iterations | stopped by | test goal rate (1,000 after the first 100) "
            "| collisions (1,000) |",
            "|---|---:|---:|---:|---:|---|---|---|---|",
        ]
        for p in r["presets"]:
            seeds = p["per_seed"]
            out.append(
                f"| {p['preset']} | {p['num_seeds']} | {p['compile_s']:.1f} "
                f"| {p['train_wall_s']:.1f} | {p['process_start_to_trained_s']:.1f} "
                f"| {' / '.join(str(s['iterations']) for s in seeds)} "
                f"| {' / '.join(str(s['stop_reason']) for s in seeds)} "
                f"| {_joined(seeds, 'test_goal_rate_1000')} "
                f"| {_joined(seeds, 'test_collision_rate_1000')} |"
            )
        out.append("")
    return out


def _joined(seeds: list[dict], key: str) -> str:
    return " / ".join(f"{s[key]:.3f}" for s in seeds)


def _section_bench_env() -> list[str]:
    out = ["## Env throughput (`bench_env.py`)", ""]
    files = _load("bench_env_*.json")
    if not files:
        return out + ["Not run yet.", ""]
    for path, r in files:
        out += [f"`results/{path.name}`: {_prov(r)}. Tables in `README.md` of this folder.", ""]
    return out


GENERALIZE_TARGETS = (
    "Targets: the random-world policy on held-out random worlds at a goal rate >= 0.90, "
    "collisions <= 0.05 and SPL >= 0.80; >= 0.80 on each structured family (forest, city) no "
    "policy trains on; trained in <= 5 minutes from process start."
)

GENERAL_TARGETS = (
    "Targets of the general policy (one policy; 3 seeds x 1,000 held-out episodes per family, "
    "argmax, seeds pooled): >= 0.97 on the paper map's test split and on held-out random "
    "worlds; >= 0.95 on every held-out family; collisions <= 0.03; SPL >= 0.85; >= 0.92 on "
    "every family under the realistic randomisation; trained in <= 10 minutes on one H100."
)
CONDITION_TEXT = {
    "results": "with every imperfection off (`EnvConfig.ideal`)",
    "results_realistic": "under `config.REALISTIC`, drawn per episode (the policies only; the "
    "baselines fly the ideal condition)",
}


def generalize_table(r: dict, key: str = "results") -> list[str]:
    """Policies x families: pooled goal rate [95% CI] (per-seed range), collisions, SPL, of the
    condition `key` ("results", the ideal one, or "results_<condition>")."""
    fams = list(r[key])
    names = list(next(iter(r[key].values())))
    names = [n for n in names if n != "eval_wall_s"]
    out = [
        "| policy | "
        + " | ".join(f"{f}: goal [95% CI] (seeds) / coll. / SPL" for f in fams)
        + " |",
        "|---|" + "---|" * len(fams),
    ]
    for name in names:
        cells = []
        for fam in fams:
            row = r[key][fam][name]
            s = row.get("pooled", row)
            seeds = row.get("per_seed")
            spread = ""
            if seeds:
                rates = [x["goal_rate"] for x in seeds]
                spread = f" ({min(rates):.3f}-{max(rates):.3f})"
            cells.append(
                f"{s['goal_rate']:.3f} {interval(s['goal_rate_ci95'])}{spread} / "
                f"{s['collision_rate']:.3f} / {s['spl']:.3f}"
            )
        out.append(f"| {name} | " + " | ".join(cells) + " |")
    return out


def _section_generalize() -> list[str]:
    out = ["## Worlds never seen in training (`generalize.py`)", ""]
    files = [(p, r) for p, r in _load("generalize_*.json") if not r.get("smoke")]
    if not files:
        return out + ["Not run yet: `python experiments/generalize.py`.", ""]
    for path, r in files:
        p = r["provenance"]
        n = r["episodes"]
        keys = [k for k in r if k == "results" or k.startswith("results_")]
        fams = [f for f in next(r[k] for k in keys) if f != "paper"]
        out += [
            f"From `results/{path.name}`: {_prov(p)}"
            + ("" if r.get("complete", True) else " (incomplete: some families missing)")
            + ".",
            "",
            f"{n:,} held-out episodes per family and policy (argmax actions), the same episodes "
            "for every row: the paper map's test split; test worlds (odd ids, never drawn in "
            f"training) of {', '.join(f'`{f}`' for f in fams)}. Policy rows pool their seeds "
            f"({n:,} episodes each); SPL against the shortest path in each episode's world.",
            "",
        ]
        for key in keys:
            out += [
                f"Flown {CONDITION_TEXT.get(key, key)}:",
                "",
                *generalize_table(r, key),
                "",
            ]
        out += [
            "| policy | command | process start to trained s | iterations (per seed) "
            "| stopped by |",
            "|---|---|---:|---|---|",
        ]
        for name, t in r["policies"].items():
            seeds = t["per_seed"]
            conc = (
                " (trained concurrently with the others)"
                if t.get("trained_concurrently_with_the_others")
                else ""
            )
            typed = as_typed(t["command"])
            out.append(
                f"| {name} | `{typed}` | {t['process_start_to_trained_s']:.0f}{conc} "
                f"| {' / '.join(str(s['iterations']) for s in seeds)} "
                f"| {' / '.join(str(s['stop_reason']) for s in seeds)} |"
            )
        targets = GENERAL_TARGETS if "general" in r["policies"] else GENERALIZE_TARGETS
        out += ["", targets, ""]
    for path, r in _load("bench_env_worlds_*.json"):
        out += [
            f"Env step with a world per env, from `results/{path.name}`: {_prov(r)}.",
            "",
            "| world | envs | obstacle slots (mean valid) | env steps/s | over the fixed world |",
            "|---|---:|---|---:|---:|",
        ]
        for row in r["rows"]:
            if row["section"] in ("worlds", "worlds_no_final_obs"):
                fam = r.get("world_families", {}).get(row["world"])
                slots = fam["num_boxes"][1] + fam["num_pillars"][1] if fam else r["num_obstacles"]
                final = "" if row["section"] == "worlds" else ", no terminal observation"
                out.append(
                    f"| {row['world']}{final} | {row['num_envs']:,} | {slots} "
                    f"({row['num_obstacles']:.1f}) | {row['env_steps_per_s'] / 1e6:.2f} M "
                    f"| {row['over_fixed']:.2f} |"
                )
        fit = r.get("world_obstacles_fit")
        if fit:
            sweep = [row for row in r["rows"] if row["section"] == "world_obstacles"]
            out += [
                "",
                f"Obstacle count sweep at {fit['num_envs']:,} envs (random family, every slot "
                "valid): "
                + ", ".join(f"{s['drawn_obstacles']}: {s['ns_per_env_step']:.0f} ns" for s in sweep)
                + f" per env step; least squares {fit['intercept_ns']:.0f} ns + "
                f"{fit['slope_ns_per_obstacle']:.2f} ns x obstacles (R^2 {fit['r2']:.3f}).",
                "",
            ]
    return out


def _section_robustness() -> list[str]:
    out = ["## Robustness to one perturbation at a time (`robustness.py`)", ""]
    files = [(p, r) for p, r in _load("robustness_*.json") if not r.get("args", {}).get("smoke")]
    if not files:
        return out + ["Not run yet: `python experiments/robustness.py`.", ""]
    for path, r in files:
        args = r["args"]
        out += [
            f"From `results/{path.name}`: {_prov(r['provenance'])}.",
            "",
            f"{args['episodes']:,} episodes per policy and strength on the test split of an "
            f"equal mixture of {', '.join(f'`{f}`' for f in args['families'])}, argmax; pooled "
            "goal rate [95% CI] at each strength. Figure: "
            f"`results/figures/{path.stem}.png`.",
            "",
        ]
        if "relabelled" in r:
            out += [r["relabelled"]["note"] + ".", ""]
        for name in args["perturbations"]:
            points = next(iter(r["results"].values()))[name]
            out += [
                f"| {name} | " + " | ".join(f"{p['strength']}" for p in points) + " |",
                "|---|" + "---|" * len(points),
            ]
            for source, per in r["results"].items():
                cells = [
                    f"{p['pooled']['goal_rate']:.3f} {interval(p['pooled']['goal_rate_ci95'])}"
                    for p in per[name]
                ]
                out.append(f"| {source} | " + " | ".join(cells) + " |")
            out.append("")
    return out


def _section_markdown(title: str, pattern: str, hint: str) -> list[str]:
    """Sections whose script writes its own markdown table next to its JSON."""
    out = [f"## {title}", ""]
    mds = sorted(HERE.glob(pattern))
    if not mds:
        return out + [f"Not run yet: `{hint}`.", ""]
    for md in mds:  # its headings two levels down, under this section's
        text = md.read_text().strip()
        text = "\n".join("##" + ln if ln.startswith("#") else ln for ln in text.splitlines())
        out += [f"From `{md.name}`:", "", text, ""]
    return out


def build() -> str:
    lines = [
        "# Report",
        "",
        "Generated by `python experiments/report.py` from the JSON files in `results/`; do not "
        "edit by hand. Each section names the file, device, versions, commit and command.",
        "",
    ]
    lines += _section_reproduction()
    lines += _section_bench_train()
    lines += _section_bench_env()
    lines += _section_generalize()
    lines += _section_robustness()
    lines += _section_markdown(
        "Against other trainers and simulators",
        "compare_trainers*.md",
        "python experiments/compare_trainers.py",
    )
    lines += _section_markdown(
        "Scaling over devices", "bench_scale*.md", "python experiments/bench_scale.py"
    )
    return "\n".join(lines).rstrip() + "\n"


def main() -> None:
    REPORT.write_text(build())
    print(f"wrote {REPORT}")


if __name__ == "__main__":
    main()
