"""Write a world to a file: a generated one, the paper's, or another world file's.

    python -m uav_rl.world_export random --id 7 --out world.json   # world id 7 of "random"
    python -m uav_rl.world_export paper --out paper.xml            # the paper's map as MJCF
    python -m uav_rl.world_export world.json --out world.sdf       # a world file, for Gazebo

WORLD is a family of `worlds.FAMILIES` or a world file (`uav_rl.world_files`); `--id` picks a
sampled family's world by its id, the `world_id` that `run_episodes` and `python -m
uav_rl.evaluate` report (its lowest bit is its split: odd ids are test worlds). The suffix of
`--out` picks the format: .json, .yaml/.yml (the uav_rl schema, docs/worlds.md), .xml/.mjcf
(MJCF), .sdf (SDF 1.6 for Gazebo). A sampled world is written with 0.1 m start and goal
rectangles at its start and goal (`worlds.to_layout`), so `make_env(world=FILE)` flies that
episode's world between them. A bad flag or file exits 2 with one line.

(`python -m uav_rl.worlds` cannot host the command without runpy's warning: `import uav_rl`
imports `uav_rl.worlds` before runpy runs it.)
"""

from __future__ import annotations

import dataclasses
import pathlib
import sys
from typing import Annotated

import tyro

from uav_rl.cli.parsing import fail, flags_of, parse_or_exit

PROG = "python -m uav_rl.world_export"


@dataclasses.dataclass(frozen=True)
class ExportArgs:
    """Write a world (a generated one, the paper's, or a world file's) to a world file."""

    world: Annotated[str, tyro.conf.Positional, tyro.conf.arg(metavar="WORLD")]
    """A world family (paper, random, forest, city, dense, walls, maze, mix) or a world
    file."""
    out: pathlib.Path
    """The file to write; its suffix picks the format: .json, .yaml, .yml, .xml, .mjcf, .sdf."""
    id: int | None = None
    """A sampled family's world id (`world_id` of an evaluation: even ids are training worlds,
    odd ones test worlds); not for a fixed world (paper, a file)."""


def parse(argv: list[str]) -> ExportArgs:
    """ExportArgs from the command line; exits 2 with one line on a bad flag."""
    return parse_or_exit(
        PROG, lambda: tyro.cli(ExportArgs, args=argv, prog=PROG), argv, flags_of(ExportArgs)
    )


def layout_of(args: ExportArgs):
    """The host `Layout` that `args` name; exits 2 with one line for a bad world or id."""
    from uav_rl import world_files, worlds
    from uav_rl.validation import ConfigError

    try:
        config = worlds.family(args.world)
    except (ConfigError, world_files.WorldFileError) as e:
        fail(PROG, f"WORLD: {e}")
    if config.kind == "fixed":
        if args.id is not None:
            fail(PROG, f"--id picks a sampled family's world; {args.world!r} is one fixed world")
        return config.layout
    if args.id is None or not 0 <= args.id < 2**31:
        fail(
            PROG,
            f"--id must be a world id in [0, 2**31) for the sampled family "
            f"{args.world!r}; got {args.id}",
        )
    return worlds.to_layout(worlds.world_from_id(args.id, config))


def run(args: ExportArgs) -> pathlib.Path:
    """Writes the world of parsed `args`; returns the path written."""
    from uav_rl import world_files

    suffix = args.out.suffix.lower()
    if suffix not in world_files.WRITABLE:
        fail(
            PROG,
            f"--out must end with one of {', '.join(world_files.WRITABLE)}; got {str(args.out)!r}",
        )
    if args.out.is_dir():
        fail(PROG, f"--out must be a file path; {args.out} is a directory")
    layout = layout_of(args)
    try:
        path = world_files.save(layout, args.out)
    except OSError as e:
        fail(PROG, f"--out: cannot write {args.out} ({e.strerror or e})")
    print(f"wrote {path} ({len(layout.boxes)} boxes, {len(layout.pillars)} pillars)")
    return path


def main(argv: list[str] | None = None) -> None:
    run(parse(sys.argv[1:] if argv is None else list(argv)))


if __name__ == "__main__":
    main()
