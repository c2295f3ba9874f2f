"""The `arena` typer application, its command groups, and what every command shares: the options used by
several commands, the settings dataclasses whose fields become options (`arena.settings`), one-line errors and
run folders. Command modules import the library inside each command, so `arena --help` stays fast and lower
layers never import upper ones."""

from __future__ import annotations

import copy
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from importlib import import_module
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, NoReturn

import typer

if TYPE_CHECKING:
    from arena.display import Bars

app = typer.Typer(no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False,
                  help="Robustness evaluation and tournaments for multi-agent RL on the particle worlds (M3DDPG).")
configs_app = typer.Typer(no_args_is_help=True, help="The fixed 2500-configuration evaluation sets.")
app.add_typer(configs_app, name="configs")
zoo_app = typer.Typer(no_args_is_help=True, help="The shipped model zoo (agents/zoo): build it, verify it, list it.")
app.add_typer(zoo_app, name="zoo")
export_app = typer.Typer(no_args_is_help=True, help="Take the arena's teams (ONNX) and results (marl-eval's JSON) "
                                                    "elsewhere.")
app.add_typer(export_app, name="export")

EnvsOption = Annotated[
    str, typer.Option("--envs", help="'all' or a comma-separated list of scenario names or mpe2 ids.")]
PopulationOption = Annotated[
    list[Path] | None,
    typer.Option("--population", help="A checkpoint directory or a folder searched for them, or 'zoo' (the shipped "
                                      "zoo, the default), 'zoo-alpha' (its M3DDPG members at the alphas not "
                                      "chosen) or 'random' (uniformly random teams); repeatable.")]
ReportOption = Annotated[bool, typer.Option(help="Write the tables, figures and REPORT.md into OUT/report.")]
# the settings dataclasses whose fields are options, imported when a command is built, not with this module
TRAIN_CONFIG, HYPERPARAMETERS = "agents.training:TrainConfig", "agents.learner:Hyperparameters"
EVALUATION, DISRUPTION = "tournaments.evaluation:EvaluationSettings", "tournaments.disruption:DisruptSettings"
EXECUTION = "tournaments.scheduling:Execution"
STRESS = "tournaments.stress:StressSettings"
REPORT = "results.report:ReportSettings"
RATING = "results.ratings.population:RatingSettings"
ZOO_PLAN = "tournaments.zoo_training:ZooPlan"
ZooOption = Annotated[Path, typer.Option("--zoo", help="The zoo folder.", show_default="agents/zoo",
                                         default_factory=lambda: import_module("agents.model_zoo").ZOO_DIR)]
WorkOption = Annotated[Path, typer.Option("--work", help="Folder of the members' runs and resumable state.")]



def invoked_only(typer_app: typer.Typer, argv: Sequence[str]) -> typer.Typer:
    """`typer_app` with options only on the command that `argv` invokes; every other command keeps its name and
    help. Typer builds the options of every registered command before it parses anything, and building a
    command's options imports its settings' module (`arena.settings.Fields`), so with all of them `arena --help`
    would import the whole library. Groups take no options of their own, so the first word not starting with
    '-' names the command or group, at each level."""
    words = [word for word in argv if not word.startswith("-")]
    name = words[0] if words else None
    pruned = copy.copy(typer_app)
    pruned.registered_commands = [
        info if name is not None and (info.name or info.callback.__name__.replace("_", "-")) == name  # type: ignore[union-attr]
        else _listed_only(info) for info in typer_app.registered_commands]
    pruned.registered_groups = []
    for group in typer_app.registered_groups:
        sub = copy.copy(group)
        assert sub.typer_instance is not None, "every group of the arena app is a typer app"
        rest = argv[list(argv).index(name) + 1:] if name is not None and name == group.name else ()
        sub.typer_instance = invoked_only(sub.typer_instance, rest)
        pruned.registered_groups.append(sub)
    return pruned


def _listed_only(info: typer.models.CommandInfo) -> typer.models.CommandInfo:
    """The command as a listing shows it (name, help), without its options."""
    assert info.callback is not None, "every arena command has a callback"
    listed = copy.copy(info)
    listed.callback = _named_like(info.callback)
    return listed


def _named_like(callback: Callable[..., Any]) -> Callable[[], None]:
    def listed() -> None:
        raise AssertionError("a command listed for --help is never invoked")

    listed.__name__, listed.__doc__ = callback.__name__, callback.__doc__
    return listed


def fail(message: str) -> NoReturn:
    """One line on stderr and exit status 1: errors a user can act on, never a traceback."""
    typer.secho(f"error: {message}", err=True, fg=typer.colors.RED)
    raise typer.Exit(1)


@contextmanager
def one_line_errors() -> Iterator[None]:
    """The library refuses bad input with its own error types (`arena.errors.ArenaError`: CheckpointError,
    PopulationError, OutputError, SchedulerError, ...), each with a message that says what to do; any other
    exception is a bug and keeps its traceback."""
    from arena.errors import ArenaError

    try:
        yield
    except ArenaError as error:
        fail(str(error))


def scenario_names(envs: str) -> list[str]:
    from arena.scenarios import parse_list

    with one_line_errors():
        return parse_list(envs)


def stamped(out: Path | None, name: str) -> Path:
    import time

    return out if out is not None else Path("runs") / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}"


def interrupted(bars: Bars, what: str, cache: Path) -> NoReturn:
    done = f"{bars.finished} of {bars.total} {what} are" if bars.finished is not None else f"the finished {what} are"
    fail(f"interrupted: {done} finished and cached in {cache}; run the same command again to continue")


def finish(line: str, out: Path, report: bool) -> None:
    typer.echo(f"{line} -> {out}")
    if report:
        make_report([out], out / "report")



def make_report(runs: list[Path], out: Path, allow_mixed: bool = False, replays: bool = False,
                settings: dict[str, Any] | None = None) -> None:
    from results.report import ReportSettings, write_report

    with one_line_errors():
        files = write_report(runs, out, allow_mixed, replays, ReportSettings(**(settings or {})))
    typer.echo(f"report: {len(files)} files -> {out / 'REPORT.md'}")

