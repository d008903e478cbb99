"""Shared by the command-line modules: tyro parsing whose errors are one line and status 2."""

from __future__ import annotations

import contextlib
import io
import re
import sys
from collections.abc import Callable
from typing import NoReturn, TypeVar

T = TypeVar("T")


def fail(prog: str, message: str) -> NoReturn:
    """Prints `prog: error: message` to stderr and exits with status 2 (argparse's)."""
    print(f"{prog}: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def flag(field: str) -> str:
    """The flag of a (possibly dotted) config field: `ppo.minibatch_size` -> `--minibatch-size`."""
    return "--" + field.split(".")[-1].replace("_", "-")


def one_line(text: str) -> str:
    """tyro's boxed error as one line: the box's first section, frame characters removed, a
    config field's name replaced by its flag."""
    lines = []
    for raw in text.splitlines():
        raw = raw.strip()
        if raw.startswith(("╭", "╰")):  # the box's title and bottom edges
            continue
        if set(raw) <= set("│─ "):
            if lines:
                break  # the rule between the message and its help text
            continue
        lines.append(raw.strip("│ "))
    msg = " ".join(lines) or "bad arguments (see --help)"
    return re.sub(
        r"(?:Error parsing config[a-z_.]*: )?(?:TrainConfig|PPOConfig)\.([a-z_.]+)",
        lambda m: flag(m.group(1)),
        msg,
    )


def parse_or_exit(prog: str, parse: Callable[[], T]) -> T:
    """`parse()` (a tyro.cli call) with its error box turned into one line and status 2."""
    from uav_rl.ppo.config import ConfigError

    stderr = io.StringIO()
    try:
        with contextlib.redirect_stderr(stderr):
            return parse()
    except ConfigError as e:
        fail(prog, f"{flag(e.field)} must be {e.allowed}; got {e.value!r}")
    except SystemExit as e:
        if e.code in (0, None):
            raise
        fail(prog, one_line(stderr.getvalue()))
