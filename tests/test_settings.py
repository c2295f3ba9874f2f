"""Command-line options built from settings dataclasses: one default and one help text per setting."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from agents.learner import Hyperparameters
from agents.training import TrainConfig
from arena.cli import app
from arena.settings import Fields, options_from, setting
from tournaments.disruption import DisruptSettings
from tournaments.evaluation import EvaluationSettings
from tournaments.scheduling import Execution


def command_options(name: str) -> dict[str, object]:
    """The click options of an `arena` command, by their flag."""
    command = typer.main.get_command(app).commands[name]  # type: ignore[attr-defined]
    return {param.opts[0]: param for param in command.params}


@pytest.mark.parametrize(("command", "groups"), [
    ("train", [Fields(TrainConfig, exclude=("scenario", "normal_algo", "adversary_algo", "hp")),
               Fields(Hyperparameters)]),
    ("crossplay", [Fields(EvaluationSettings, exclude=("dtype",), rename={"count": "configs"}),
                   Fields(Execution, exclude=("batch",))]),
    ("disrupt", [Fields(DisruptSettings, exclude=("hp",)), Fields(Execution),
                 Fields(Hyperparameters, only=("lr_actor", "lr_critic", "batch_size", "buffer_size",
                                               "learning_starts"))]),
])
def test_every_setting_is_an_option_with_the_fields_default_and_help(command, groups) -> None:
    options = command_options(command)
    for group in groups:
        for field in group.selected():
            option = options["--" + group.rename.get(field.name, field.name).replace("_", "-")]
            default = ",".join(map(str, field.default)) if isinstance(field.default, tuple) else field.default
            assert option.default == default, field.name
            assert option.help == field.metadata["help"], field.name


def test_options_come_back_grouped_and_parsed() -> None:
    @dataclasses.dataclass(frozen=True)
    class Example:
        rate: float = setting(0.5, "A rate.")
        sizes: tuple[int, ...] = setting((8, 8), "Sizes.")
        where: Path | None = setting(None, "A folder.")

    seen = {}
    demo = typer.Typer()

    @demo.command()
    @options_from(example=Example)
    def run(name: str = "x", *, example: dict[str, object]) -> None:
        seen.update(name=name, **example)

    runner = CliRunner()
    done = runner.invoke(demo, ["--rate", "2", "--sizes", "4,5,6", "--name", "y"])
    assert done.exit_code == 0, done.output
    assert seen == {"name": "y", "rate": 2.0, "sizes": (4, 5, 6), "where": None}
    assert Example(**{k: v for k, v in seen.items() if k != "name"}) == Example(2.0, (4, 5, 6))
    bad = runner.invoke(demo, ["--sizes", "4,x"])
    assert bad.exit_code == 2 and "must be comma-separated integers" in bad.output


def test_a_field_without_help_or_of_an_unknown_type_is_refused() -> None:
    @dataclasses.dataclass
    class NoHelp:
        rate: float = 0.5

    @dataclasses.dataclass
    class Odd:
        table: dict[str, int] = setting(None, "A mapping.")

    for cls, message in ((NoHelp, "no help text"), (Odd, "no command-line option")):
        command = options_from(group=cls)(lambda *, group: None)
        with pytest.raises(TypeError, match=message):
            _ = command.__signature__
    with pytest.raises(TypeError, match="no fields"):
        Fields(Hyperparameters, exclude=("learning_rate",)).selected()
