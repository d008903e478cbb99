"""tyro parsing for the commands: every error one line `PROG: error: ...` with status 2
(argparse's), flags named as the user typed them, and the typed fields several commands share."""

from __future__ import annotations

import contextlib
import dataclasses
import difflib
import io
import os
import re
import sys
from collections.abc import Callable, Mapping, Sequence
from typing import Annotated, NoReturn, TypeVar

import tyro
from tyro.constructors import ConstructorRegistry, PrimitiveConstructorSpec, StructTypeInfo

from uav_rl import worlds
from uav_rl.validation import ConfigError

T = TypeVar("T")


def fail(prog: str, message: str) -> NoReturn:
    """Prints `prog: error: message` to stderr and exits with status 2 (argparse's)."""
    print(f"{prog}: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def flag(field: str) -> str:
    """The flag of a (possibly dotted) config field: `ppo.minibatch_size` -> `--minibatch-size`."""
    return "--" + field.split(".")[-1].replace("_", "-")


def env_flag(field: str) -> str:
    """The flag of an `EnvConfig` field on the train command: `max_range_m` ->
    `--env.max-range-m` (a nested field such as `world.clearance_m` keeps its dots)."""
    return "--env." + field.replace("_", "-")


def flags_of(cls: type) -> list[str]:
    """The flags of an argument dataclass's fields (`seed_index` -> `--seed-index`), for the
    "did you mean" of an unknown flag."""
    return [flag(f.name) for f in dataclasses.fields(cls)]


def config_flags() -> dict[str, str]:
    """{flag: dotted field} of every `TrainConfig` / `PPOConfig` field: `--lr` -> `ppo.lr`."""
    from uav_rl.ppo.config import PPOConfig, TrainConfig

    out = {flag(f.name): f.name for f in dataclasses.fields(TrainConfig) if f.name != "ppo"}
    out.update({flag(f.name): f"ppo.{f.name}" for f in dataclasses.fields(PPOConfig)})
    return out


def given(argv: Sequence[str], name: str) -> bool:
    """Whether `argv` sets flag `name` (`--x v`, `--x=v`, or `--no-x` for a bool)."""
    neg = "--no-" + name[2:]
    return any(a in (name, neg) or a.startswith(name + "=") for a in argv)


def flag_value(prog: str, argv: Sequence[str], name: str, allowed: str) -> str | None:
    """The value of flag `name` in `argv` (`--x v` or `--x=v`, the last one), or None where it is
    not given: for a flag read before tyro parses (one that picks the defaults). Exits 2 where
    it has no value, naming what it takes (`allowed`)."""
    value = None
    for i, a in enumerate(argv):
        if a == name:
            if i + 1 >= len(argv) or argv[i + 1].startswith("--"):
                fail(prog, f"{name} needs a value: {allowed}")
            value = argv[i + 1]
        elif a.startswith(name + "="):
            value = a.split("=", 1)[1]
    return value


def world_name(name: str, families: Sequence[str] = tuple(worlds.FAMILIES)) -> str:
    """`name` where it names a world family of `families` (default every one of
    `worlds.FAMILIES`) or a world file that loads (`uav_rl.world_files`); else ValueError
    saying what may be given. The one check of a `--world` value."""
    if name not in worlds.FAMILIES:
        from uav_rl import world_files  # only where a file is named

        if not world_files.is_world_path(name):
            raise ValueError(
                f"must be one of {tuple(worlds.FAMILIES)} or a world file (.json, .yaml, .yml, "
                f".xml: docs/worlds.md); got {name!r}"
            )
        try:
            world_files.load(name)
        except world_files.WorldFileError as e:  # one line: the file, the element, what
            raise ValueError(f"must be a world file that loads: {e}") from None
        return name
    if name not in families:
        raise ValueError(
            f"{name} is a held-out family, kept for evaluation ({', '.join(worlds.HELD_OUT)}); "
            f"train on one of {tuple(families)} and evaluate on {name} with "
            f"`python -m uav_rl.evaluate RUN --world {name}`"
        )
    return name


def world_type(families: Sequence[str]):
    """The type of a `--world` field that takes a family of `families`, or None (not
    given)."""
    families = tuple(families)
    return Annotated[
        str | None,
        PrimitiveConstructorSpec(
            nargs=1,
            metavar="{" + ",".join(families) + "}|PATH",
            instance_from_str=lambda args: world_name(args[0], families),
            is_instance=lambda value: value is None or isinstance(value, str),
            str_from_instance=lambda value: [str(value)],
        ),
    ]


WorldName = world_type(worlds.FAMILIES)
"""A `--world` field: a family name of `worlds.FAMILIES` or a world file, or None (not
given)."""
TrainWorldName = world_type([f for f in worlds.FAMILIES if f not in worlds.HELD_OUT])
"""The train command's `--world`: a family that is not held out (`worlds.HELD_OUT`)."""


def registry(omit: Mapping[type, Sequence[str]] | None = None) -> ConstructorRegistry:
    """The tyro registry of every command: a field's docstring becomes one paragraph that tyro
    wraps to the terminal (tyro 1.0 keeps the line breaks of an indented attribute docstring,
    so the source's wrapping showed through, ragged), and the fields `omit[cls]` of a config
    dataclass `cls` are no flags (they keep their default's value)."""
    reg = ConstructorRegistry()
    inside: list[type] = []  # the dataclass whose own spec is being asked for

    @reg.struct_rule
    def _paragraphs(info: StructTypeInfo):
        if not dataclasses.is_dataclass(info.type) or info.type in inside:
            return None
        inside.append(info.type)
        try:  # the spec of the rules below this one (tyro's own for a dataclass)
            spec = ConstructorRegistry.get_struct_spec(info)
        finally:
            inside.pop()
        if not isinstance(spec, tyro.constructors.StructConstructorSpec):
            return spec
        hidden = (omit or {}).get(info.type, ())
        fields = tuple(
            dataclasses.replace(f, helptext=_paragraph(f.helptext))
            for f in spec.fields
            if f.name not in hidden
        )
        if not hidden:
            return dataclasses.replace(spec, fields=fields)
        # the omitted fields are not walked at all (a nested config's parser costs time) and
        # take the default instance's values (else the field's default)
        source = info.default if isinstance(info.default, info.type) else None
        kept = {
            f.name: getattr(source, f.name) if source is not None else f.default
            for f in dataclasses.fields(info.type)
            if f.name in hidden
        }
        instantiate = spec.instantiate
        return tyro.constructors.StructConstructorSpec(
            instantiate=lambda *args, **kwargs: instantiate(*args, **kwargs, **kept),
            fields=fields,
        )

    return reg


def description(cls: type) -> str:
    """The help's description of a command: `cls`'s docstring as one paragraph (tyro keeps a
    line break before a line that starts with a non-letter)."""
    return " ".join((cls.__doc__ or "").split())


def _paragraph(helptext: str | Callable[[], str | None] | None) -> str | None:
    """`helptext` (or the text it computes) with its single line breaks as spaces."""
    text = helptext() if callable(helptext) else helptext
    return None if text is None else re.sub(r"(?<!\n)\n(?!\n)", " ", text)


def one_line(text: str, argv: Sequence[str] = (), flags: Sequence[str] = ()) -> str:
    """tyro's boxed error as one line: the box's first section, frame characters removed, a
    config field's name replaced by its flag, a parse error turned into what the flag takes; an
    unknown flag gets the nearest of `flags`, a stray value the flag before it in `argv`."""
    sections: list[list[str]] = [[]]
    boxed = text.lstrip().startswith("╭")  # rich's box; without a terminal it may draw ASCII
    for raw in text.splitlines():
        raw = raw.strip()
        if raw.startswith(("╭", "╰")):  # the box's title and bottom edges
            continue
        if set(raw) <= set("│─- "):
            if sections[-1]:
                sections.append([])  # a rule: the title, message and help text are apart
            continue
        sections[-1].append(raw.strip("│ "))
    sections = [sec for sec in sections if sec]
    first = 0 if boxed or len(sections) < 2 else 1  # ASCII: the title is a section of its own
    msg = " ".join(sections[first]) if sections else "bad arguments (see --help)"
    msg = re.sub(  # a field's own validation (`__post_init__`) of a config or argument class
        r"(?:Error parsing [A-Za-z_.]*: )?\b(\w*(?:Config|Args))\.([a-z_.]+)",
        lambda m: env_flag(m.group(2)) if m.group(1) == "EnvConfig" else flag(m.group(2)),
        msg,
    )
    m = re.fullmatch(r"Error parsing (--[a-z0-9.-]+): (must be .*)", msg)  # a typed field's own
    if m:
        return f"{m.group(1)} {m.group(2)}"
    for pattern, takes in _PARSE_ERRORS:
        m = re.fullmatch(r"Error parsing (--[a-z0-9.-]+): " + pattern, msg)
        if m:
            return f"{m.group(1)} must be {takes}; got {m.group(2)}"
    m = re.fullmatch(r"Missing value for argument '(--[a-z0-9.-]+)'\. Expected .*", msg)
    if m:
        return f"{m.group(1)} needs a value"
    m = re.fullmatch(r"invalid choice (.*) for argument '(--[a-z0-9.-]+)'\. Expected (.*?)\.?", msg)
    if m:
        return f"{m.group(2)} must be {m.group(3).rstrip()}; got {m.group(1)}"
    m = re.fullmatch(r"Unrecognized options: (.*)", msg)
    if m:
        return _unrecognized(m.group(1).split(", ")[0], list(argv), list(flags)) or msg
    return msg


_PARSE_ERRORS = (
    (r"invalid literal for int\(\) with base 10: (.*)", "an int"),
    (r"could not convert string to float: (.*)", "a number"),
    (r"no type matching \{None\}\|INT could be instantiated from \[(.*)\]\.?", "None or an int"),
    (
        r"no type matching \{None\}\|FLOAT could be instantiated from \[(.*)\]\.?",
        "None or a number",
    ),
    (r"Could not find valid parse for arguments: \[(.*)\]", "one or more ints"),
)


def _unrecognized(token: str, argv: list[str], flags: list[str]) -> str | None:
    if token.startswith("--"):
        near = difflib.get_close_matches(token.split("=")[0], flags, n=1)
        hint = f"did you mean {near[0]}?" if near else "see --help for the flags"
        return f"unknown flag {token} ({hint})"
    if token in argv:
        before = argv[argv.index(token) - 1] if argv.index(token) > 0 else ""
        if before.startswith("--"):
            return (
                f"{before} takes no value here ({before} or --no-{before[2:].removeprefix('no-')}"
                f" for a switch); got {token!r}"
            )
    return f"unexpected argument {token!r} (flags are --name value; see --help)"


@contextlib.contextmanager
def _environ(values: Mapping[str, str]):
    """`os.environ` with `values` set, restored after."""
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def parse_or_exit(
    prog: str, parse: Callable[[], T], argv: Sequence[str] = (), flags: Sequence[str] = ()
) -> T:
    """`parse()` (a tyro.cli call) with its error box turned into one line and status 2;
    `argv` and `flags` (the known ones) sharpen the message of an unknown flag or a stray
    value."""
    stderr = io.StringIO()
    # an error box as wide as its message: tyro wraps to the terminal, and a path broken across
    # two lines would be broken in the one line too (help, on stdout, keeps the terminal's width)
    wide = {} if any(a in ("-h", "--help") for a in argv) else {"COLUMNS": "100000"}
    try:
        with contextlib.redirect_stderr(stderr), _environ(wide):
            return parse()
    except ConfigError as e:  # an env field's own check names its --env. flag
        name = env_flag(e.field) if str(e).startswith("EnvConfig.") else flag(e.field)
        fail(prog, f"{name} must be {e.allowed}; got {e.value!r}")
    except SystemExit as e:
        if e.code in (0, None):
            raise
        fail(prog, one_line(stderr.getvalue(), argv, flags))


def policy_switch(argv: Sequence[str]) -> list[str]:
    """`argv` with `--deterministic` spelled as tyro's `--no-stochastic` (and the older
    `--no-deterministic` as `--stochastic`): evaluate, render and plot share the switch
    `--deterministic` (argmax, the default) / `--stochastic` (sampled)."""
    spelled = {"--deterministic": "--no-stochastic", "--no-deterministic": "--stochastic"}
    return [spelled.get(a, a) for a in argv]
