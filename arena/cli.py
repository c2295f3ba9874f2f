"""The `arena` command line: flags, one library call per command, one-line errors and display. Options that set
a library setting are built from the settings dataclasses' fields (`arena.settings`), where their defaults and
help live; commands import inside themselves, so `arena --help` stays fast and lower layers never import upper."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from importlib import import_module
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, NoReturn, cast

import typer

from arena.settings import Fields, options_from, parse_ints

if TYPE_CHECKING:
    from arena.display import Bars

app = typer.Typer(no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False,
                  help="Robustness evaluation and tournaments for multi-agent RL on the particle worlds (M3DDPG).")
configs_app = typer.Typer(no_args_is_help=True, help="The fixed 2500-configuration evaluation sets.")
app.add_typer(configs_app, name="configs")
zoo_app = typer.Typer(no_args_is_help=True, help="The shipped model zoo (agents/zoo): build it, verify it, list it.")
app.add_typer(zoo_app, name="zoo")

EnvsOption = Annotated[
    str, typer.Option("--envs", help="'all' or a comma-separated list of scenario names or mpe2 ids.")]
PopulationOption = Annotated[
    list[Path] | None,
    typer.Option("--population", help="A checkpoint directory or a folder searched for them, or 'zoo' (the shipped "
                                      "zoo, the default) or 'random' (uniformly random teams); repeatable.")]
ReportOption = Annotated[bool, typer.Option(help="Write the tables, figures and REPORT.md into OUT/report.")]
# the settings dataclasses whose fields are options, imported when a command is built, not with this module
TRAIN_CONFIG, HYPERPARAMETERS = "agents.training:TrainConfig", "agents.learner:Hyperparameters"
EVALUATION, DISRUPTION = "tournaments.evaluation:EvaluationSettings", "tournaments.disruption:DisruptSettings"
EXECUTION = "tournaments.scheduling:Execution"
ZOO_PLAN = "tournaments.zoo_training:ZooPlan"
ZooOption = Annotated[Path, typer.Option("--zoo", help="The zoo folder.", show_default="agents/zoo",
                                         default_factory=lambda: import_module("agents.model_zoo").ZOO_DIR)]
WorkOption = Annotated[Path, typer.Option("--work", help="Folder of the members' runs and resumable state.")]


def fail(message: str) -> NoReturn:
    """One line on stderr and exit status 1: errors a user can act on, never a traceback."""
    typer.secho(f"error: {message}", err=True, fg=typer.colors.RED)
    raise typer.Exit(1)


@contextmanager
def one_line_errors() -> Iterator[None]:
    """The library refuses bad input with ValueError (CheckpointError, PopulationError, OutputError, ... are
    ValueErrors) and an unreachable cluster with ConnectionError, each with a message that says what to do."""
    try:
        yield
    except (ValueError, ConnectionError) as error:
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


@app.command()
def envs() -> None:
    """List the scenarios: agents in mpe2 order, their roles, observation and action sizes."""
    from arena.display import print_scenarios

    print_scenarios()


@configs_app.command("verify")
def configs_verify(envs: EnvsOption = "all") -> None:
    """Check the shipped sets against their manifest hashes, then regenerate them from mpe2 and compare."""
    from arena.configs.reference import verify
    from arena.display import print_config_checks

    with one_line_errors():
        checks = verify(scenario_names(envs))
    failures = print_config_checks(checks)
    if failures:
        fail(f"{failures} check(s) failed: the configuration sets do not match their hashes")


@configs_app.command("build")
def configs_build(envs: EnvsOption = "all") -> None:
    """Maintainers only: regenerate the shipped sets from the installed mpe2 and rewrite the manifest."""
    from arena.configs.reference import build_package_data

    for name, entry in build_package_data(tuple(scenario_names(envs))).items():
        typer.echo(f"{name}: {entry['count']} configurations, sha256 {entry['sha256']}")


@app.command()
@options_from(config=Fields(TRAIN_CONFIG, exclude=("scenario", "normal_algo", "adversary_algo", "hp")),
              hp=HYPERPARAMETERS)
def train(
    env: Annotated[str, typer.Option("--env", help="Scenario: a paper name or an mpe2 id.")],
    algo: Annotated[str | None, typer.Option(help="Algorithm of both teams: maddpg, m3ddpg or ddpg.")] = None,
    normal_algo: Annotated[str | None, typer.Option(help="The normal team's algorithm, over --algo.")] = None,
    adversary_algo: Annotated[str | None, typer.Option(help="The adversary's algorithm, over --algo.")] = None,
    seeds: Annotated[str | None, typer.Option(help="Comma-separated seeds; each trains into --out/seed-<s>.")] = None,
    jobs: Annotated[int, typer.Option(help="Seeds trained in parallel (joblib processes).")] = 1,
    out: Annotated[Path | None, typer.Option(help="Run directory (default runs/train-<env>-<algos>-<time>).")] = None,
    resume: Annotated[bool, typer.Option(help="Continue the interrupted run in --out.")] = False,
    *, config: dict[str, Any], hp: dict[str, Any],
) -> None:
    """Train MADDPG / M3DDPG / DDPG teams on a scenario and write checkpoints the arena can load."""
    from agents.learner import Hyperparameters
    from agents.training import TrainConfig, train, train_seeds
    from arena.display import TrainBars
    from arena.files import writable_directory
    from arena.scenarios import canonical_name

    sides: dict[str, Any] = {"normal_algo": normal_algo or algo, "adversary_algo": adversary_algo or algo}
    with one_line_errors():
        settings = TrainConfig(canonical_name(env), **{k: v for k, v in sides.items() if v}, **config,
                               hp=Hyperparameters(**hp))
        out = writable_directory(stamped(out, f"train-{settings.scenario}-{settings.normal_algo}-vs-"
                                              f"{settings.adversary_algo}"))
        if seeds is None:
            with TrainBars(settings.scenario, settings.episodes) as bars:
                path = train(settings, out, resume, progress=bars)
            typer.echo(f"checkpoint written to {path}")
            return
        for path in train_seeds(settings, parse_ints(seeds, "--seeds"), out, jobs, resume):
            typer.echo(f"trained {path}")


@app.command()
@options_from(settings=Fields(EVALUATION, exclude=("dtype",), rename={"count": "configs"}), execution=EXECUTION)
def crossplay(
    envs: EnvsOption = "all",
    population: PopulationOption = None,
    out: Annotated[Path | None, typer.Option(help="Results folder (default runs/crossplay-<time>).")] = None,
    report: ReportOption = True,
    *, settings: dict[str, Any], execution: dict[str, Any],
) -> None:
    """Every normal team of the population against every adversary team, per scenario (the paper's Figure 2).

    Writes episodes.csv (one row per cell and configuration), matrix.csv (per-cell means) and run.json.
    """
    from arena.display import CrossplayBars, print_frame
    from tournaments import crossplay
    from tournaments.evaluation import EvaluationSettings
    from tournaments.scheduling import Execution

    with one_line_errors(), CrossplayBars() as bars:
        try:
            outcome = crossplay.run(scenario_names(envs), population or [], EvaluationSettings(**settings),
                                    stamped(out, "crossplay"), Execution(**execution), bars)
        except KeyboardInterrupt:
            interrupted(bars, "cells", execution["cache"])
    print_frame(f"Cross-play: mean normal-team return over {settings['count']} configurations", outcome.table)
    finish(f"{outcome.cells} cells ({outcome.cached} from the cache)", outcome.out, report)


@app.command()
@options_from(settings=Fields(DISRUPTION, exclude=("hp",)), execution=EXECUTION,
              hp=Fields(HYPERPARAMETERS, only=("lr_actor", "lr_critic", "batch_size", "buffer_size",
                                               "learning_starts")))
def disrupt(
    victim: Annotated[str, typer.Option("--victim", help="Whose normal team to freeze: an algorithm (every such "
                                                         "checkpoint of the population) or a checkpoint path.")],
    envs: Annotated[str | None, typer.Option("--envs", help="'all' or a comma-separated list (default: all, or "
                                                            "the victim checkpoint's scenario).")] = None,
    population: PopulationOption = None,
    seeds: Annotated[str, typer.Option(help="Comma-separated disruptor seeds.")] = "0",
    out: Annotated[Path | None, typer.Option(help="Results folder (default runs/disrupt-<time>).")] = None,
    report: ReportOption = True,
    *, settings: dict[str, Any], execution: dict[str, Any], hp: dict[str, Any],
) -> None:
    """Freeze a victim's normal team and train disruptive DDPG adversaries on minus its reward (Figure 3).

    Writes curves.csv (the frozen team's reward every --eval-every episodes), final.csv (per run: before,
    after, gap), final_episodes.csv (per run and configuration), run.json and the disruptors as checkpoints.
    """
    from dataclasses import replace

    from agents.learner import Hyperparameters
    from arena.display import DisruptionBars, print_frame
    from tournaments import disruption
    from tournaments.disruption import DisruptSettings
    from tournaments.scheduling import Execution

    names = scenario_names(envs) if envs is not None else None
    with one_line_errors(), DisruptionBars() as bars:
        try:
            plan = replace(DisruptSettings(**settings), hp=Hyperparameters(**hp))
            outcome = disruption.run(victim, population or [], parse_ints(seeds, "--seeds"), plan,
                                     stamped(out, "disrupt"), names, Execution(**execution), bars, bars.run)
        except KeyboardInterrupt:
            interrupted(bars, "disruptor runs", execution["cache"])
    print_frame("Frozen normal teams against disruptive adversaries (mean return)", outcome.table)
    finish(f"{outcome.runs} disruptor runs ({outcome.cached} from the cache)", outcome.out, report)


@zoo_app.command("train")
@options_from(plan=Fields(ZOO_PLAN, exclude=("scenarios", "algorithms", "alpha_grid")),
              execution=Fields(EXECUTION, exclude=("cache", "force")))
def zoo_train(zoo: ZooOption, envs: EnvsOption = "all", work: WorkOption = Path("runs/zoo"), *,
              plan: dict[str, Any], execution: dict[str, Any]) -> None:
    """Train what the zoo lacks of its plan, skipping finished members and resuming interrupted ones; each
    scenario's M3DDPG alpha is chosen by the plan's rule before its M3DDPG members train."""
    from arena.display import ZooBars
    from tournaments.scheduling import Execution
    from tournaments.zoo_training import ZooPlan, build

    with one_line_errors(), ZooBars() as bars:
        entries = build(ZooPlan(tuple(scenario_names(envs)), **plan), Execution(**execution), zoo, work, bars)
    typer.echo(f"{len(entries)} members in {zoo}")


@zoo_app.command("verify")
def zoo_verify(zoo: ZooOption) -> None:
    """Check every member's weights against its hash and every manifest row against its meta.json."""
    from agents.model_zoo import read_manifest, verify

    for problem in (problems := verify(zoo)):
        typer.secho(problem, err=True, fg=typer.colors.RED)
    if problems:
        fail(f"{len(problems)} problem(s) in the zoo {zoo}")
    typer.echo(f"ok: {len(read_manifest(zoo))} members verified in {zoo}")


@zoo_app.command("list")
def zoo_list(zoo: ZooOption) -> None:
    """The zoo's manifest as a table."""
    from agents.model_zoo import read_manifest
    from arena.display import print_manifest

    with one_line_errors():
        print_manifest(read_manifest(zoo))


def make_report(runs: list[Path], out: Path) -> None:
    from results.report import write_report

    with one_line_errors():
        files = write_report(runs, out)
    typer.echo(f"report: {len(files)} files -> {out / 'REPORT.md'}")


@app.command()
def report(
    runs: Annotated[list[Path], typer.Argument(help="Cross-play, disruption or training run directories (or "
                                                    "folders of them).")],
    out: Annotated[Path | None, typer.Option(help="Report folder (default: the first run's report/).")] = None,
) -> None:
    """Tables (CSV, Markdown, LaTeX), Figure-2/3 style plots (PNG, PDF) and REPORT.md from finished runs."""
    make_report(runs, out if out is not None else runs[0] / "report")


def main() -> None:
    """Console entry point: usage errors as one line on stderr (exit 2), never a traceback."""
    import sys
    import warnings

    warnings.formatwarning = lambda message, category, *rest: f"warning: {message}\n"  # one line, no excerpt
    try:
        code = app(standalone_mode=False)  # the code of a typer.Exit raised inside a command
    except typer.Exit as done:
        code = done.exit_code
    except typer.Abort:
        typer.secho("error: aborted", err=True, fg=typer.colors.RED)
        code = 130
    except Exception as error:  # typer's (or click's) usage errors, duck-typed: typer now vendors click
        if not (hasattr(error, "format_message") and hasattr(error, "exit_code")):
            raise
        if type(error).__name__ == "NoArgsIsHelpError":
            cast(Any, error).show()
            sys.exit(0)
        typer.secho(f"error: {error.format_message()}", err=True, fg=typer.colors.RED)
        code = error.exit_code
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
