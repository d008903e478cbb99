"""`--help` of every command: the positional is RUN (no parser placeholder), each command says
what it does, the flags are the ones it takes (`--stochastic`, one `--split` type, the
`--env.` flags of train), and every field's docstring is one paragraph that the terminal's width
wraps (tyro 1.0 kept an indented docstring's line breaks: the source's wrapping, ragged).
In process, no compiles."""

import dataclasses
import re

import docstring_parser
import pytest

from uav_rl import evaluate, export, plot, render
from uav_rl import train as train_cli
from uav_rl.config import EnvConfig
from uav_rl.ppo.config import PPOConfig, TrainConfig

COMMANDS = {
    "train": (train_cli, [train_cli.Args, TrainConfig, PPOConfig, EnvConfig]),
    "evaluate": (evaluate, [evaluate.Args]),
    "render": (render, [render.RenderArgs]),
    "plot": (plot, [plot.PlotArgs]),
    "export": (export, [export.Args]),
}


PARAGRAPH_CHARS = 200
"""Characters of a docstring that `test_every_field_help_is_one_paragraph` finds on one line."""


def help_text(module, capsys, monkeypatch, columns=2000) -> str:
    monkeypatch.setenv("COLUMNS", str(columns))
    with pytest.raises(SystemExit) as e:
        module.parse(["--help"])
    assert e.value.code == 0
    return capsys.readouterr().out


def lines_of(text: str) -> list[str]:
    """The help's lines, box frames dropped and runs of spaces as one."""
    return [" ".join(line.strip("│╭╮╰╯─ ").split()) for line in text.splitlines()]


@pytest.mark.parametrize("prog", COMMANDS)
def test_help_names_run_and_says_what_the_command_does(prog, capsys, monkeypatch):
    module, classes = COMMANDS[prog]
    text = help_text(module, capsys, monkeypatch)
    usage, _, description = text.partition("\n\n")
    assert "STR" not in usage  # a positional or a choice as the parser's placeholder
    if prog == "train":
        assert "--preset STR" not in text  # (--coordinator-address HOST:PORT is a string)
    else:
        assert "STR" not in text
        assert re.search(r"\bRUN\b", usage), usage
        assert "RUN_DIR" not in text and "RUN_OR_NAME" not in text
    first = lines_of(description)[0]
    doc = " ".join(docstring_parser.parse(classes[0].__doc__).description.split())
    assert first == doc, first  # the command's description, one paragraph


@pytest.mark.parametrize("prog", COMMANDS)
def test_every_field_help_is_one_paragraph(prog, capsys, monkeypatch):
    """At a wide terminal, each field's docstring starts as one line of the help: its first
    `PARAGRAPH_CHARS` characters, twice a source line, are never broken where the source broke
    them. (Not the whole docstring: tyro may lay the boxes out in columns, a fraction of the
    width each, where a long docstring wraps.)"""
    module, classes = COMMANDS[prog]
    lines = lines_of(help_text(module, capsys, monkeypatch))
    hidden = {(EnvConfig, name) for name in train_cli.ENV_NOT_FLAGS}
    docs = {}
    for cls in classes:
        for own in reversed(cls.__mro__[:-1]):  # (not object) a subclass's docstring wins
            for param in docstring_parser.parse_from_object(own).params:
                docs[cls, param.arg_name] = " ".join(param.description.split())
    for (cls, name), doc in docs.items():
        if (cls, name) in hidden or name in ("ppo", "config"):
            continue
        assert any(doc[:PARAGRAPH_CHARS] in line for line in lines), (cls.__name__, name, doc)
    assert len(docs) >= 4


@pytest.mark.parametrize("prog", ["evaluate", "render", "plot"])
def test_flight_commands_list_stochastic_and_one_split_type(prog, capsys, monkeypatch):
    module, _ = COMMANDS[prog]
    text = help_text(module, capsys, monkeypatch)
    assert "--stochastic" in text and "--deterministic" in text
    assert "--split {train,test}" in text
    assert module.parse(["pretrained:fast", "--stochastic"]).deterministic is False
    assert module.parse(["pretrained:fast", "--deterministic"]).deterministic is True
    assert module.parse(["pretrained:fast", "--no-deterministic"]).deterministic is False
    assert module.parse(["pretrained:fast"]).deterministic is True


@pytest.mark.parametrize(
    ("prog", "says"),
    [
        ("evaluate", "default every seed"),
        ("render", "one seed of a run: --seed-index, default 0"),
        ("plot", "one seed of a run: --seed-index, default 0"),
    ],
)
def test_help_says_which_seeds_fly(prog, says, capsys, monkeypatch):
    module, _ = COMMANDS[prog]
    text = " ".join(lines_of(help_text(module, capsys, monkeypatch)))
    assert says in text
    if prog == "evaluate":
        assert "every seed of it flies unless --seed-index picks one" in text


def test_train_help_lists_the_env_flags(capsys, monkeypatch):
    text = help_text(train_cli, capsys, monkeypatch)
    assert "--preset {paper,fast,worlds,camera,general}" in text
    assert "--world {paper,random,dense,walls,mix}" in text
    for f in dataclasses.fields(EnvConfig):
        flag = "--env." + f.name.replace("_", "-")
        assert (flag in text) is (f.name not in train_cli.ENV_NOT_FLAGS), flag
    assert "--env.obs-prev-action, --env.no-obs-prev-action" in text
