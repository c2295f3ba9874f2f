"""The `arena` command line: flags, one library call per command, one-line errors and display.

Options that set a library setting are built from the settings dataclasses' fields (`arena.settings`), so their
defaults and help live there. Each command imports what it needs inside itself, so `arena --help` stays fast
and the package's lower layers never import the upper ones.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, NoReturn

import typer

from arena.settings import Fields, options_from, parse_ints

if TYPE_CHECKING:
    from rich.console import Console
    from rich.progress import Progress

    from agents.training import Progress as TrainProgress
    from agents.training import TrainConfig
    from tournaments.crossplay import CellsDone
    from tournaments.disruption import RunsDone, RunUpdate

app = typer.Typer(no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False,
                  help="Robustness evaluation and tournaments for multi-agent RL on the particle worlds (M3DDPG).")
configs_app = typer.Typer(no_args_is_help=True, help="The fixed 2500-configuration evaluation sets.")
app.add_typer(configs_app, name="configs")

EnvsOption = Annotated[
    str, typer.Option("--envs", help="'all' or a comma-separated list of scenario names or mpe2 ids.")]
PopulationOption = Annotated[
    list[Path] | None,
    typer.Option("--population", help="A checkpoint directory or a folder searched for them; repeatable. "
                                      "Default: the shipped zoo (agents/zoo).")]
ReportOption = Annotated[bool, typer.Option(help="Write the tables, figures and REPORT.md into OUT/report.")]
# the settings dataclasses whose fields are options, imported when a command is built, not with this module
TRAIN_CONFIG, HYPERPARAMETERS = "agents.training:TrainConfig", "agents.learner:Hyperparameters"
EVALUATION, DISRUPTION = "tournaments.evaluation:EvaluationSettings", "tournaments.disruption:DisruptSettings"
EXECUTION = "tournaments.scheduling:Execution"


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


def console() -> Console:
    """A rich console that does not squeeze tables when output goes to a pipe or a CI log."""
    from rich.console import Console

    plain = Console()
    return plain if plain.is_terminal else Console(width=140)


def scenario_names(envs: str) -> list[str]:
    from arena.scenarios import parse_list

    with one_line_errors():
        return parse_list(envs)


def stamped(out: Path | None, name: str) -> Path:
    import time

    return out if out is not None else Path("runs") / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}"


def progress_bar(*fields: str) -> Progress:
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                    *(TextColumn(f"{{task.fields[{name}]}}") for name in fields), TimeElapsedColumn(),
                    TimeRemainingColumn(), console=console())


def table(title: str, columns: list[str], rows: list[list[str]], right: set[str] = frozenset()) -> None:  # type: ignore[assignment]
    from rich.table import Table

    shown = Table(title=title)
    for column in columns:
        shown.add_column(column, justify="right" if column in right else "left")
    for row in rows:
        shown.add_row(*row)
    console().print(shown)


@app.command()
def envs() -> None:
    """List the scenarios: agents in mpe2 order, their roles, observation and action sizes."""
    from arena.scenarios import NAMES, SCENARIOS

    rows = [[name if i == 0 else "", spec.mpe2_id if i == 0 else "", agent, spec.role(agent), str(spec.obs_dims[i]),
             str(spec.act_dim)] for name in NAMES for spec in [SCENARIOS[name]] for i, agent in enumerate(spec.agents)]
    table("Scenarios (mpe2 1.1, continuous actions, 25 steps)", ["scenario", "mpe2 id", "agent", "role", "obs", "act"],
          rows)


@configs_app.command("verify")
def configs_verify(envs: EnvsOption = "all") -> None:
    """Check the shipped sets against their manifest hashes, then regenerate them from mpe2 and compare."""
    from arena.configs.reference import verify

    with one_line_errors():
        checks = verify(scenario_names(envs))
    for check in checks:
        if check.problem:
            typer.secho(f"{check.scenario}: {check.problem}", err=True, fg=typer.colors.RED)
    table("Configuration sets", ["scenario", "configs", "sha256 (manifest)", "shipped file", "regenerated from mpe2"],
          [[c.scenario, str(c.count), c.expected[:16] + "...", "ok" if c.shipped_ok else "MISMATCH",
            "ok" if c.regenerated_ok else f"MISMATCH ({c.regenerated[:16]}...)"] for c in checks])
    failures = sum((not c.shipped_ok) + (not c.regenerated_ok) for c in checks)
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
    from agents.training import TrainConfig
    from arena.files import writable_directory
    from arena.scenarios import canonical_name

    sides = {"normal_algo": normal_algo or algo, "adversary_algo": adversary_algo or algo}
    with one_line_errors():
        settings = TrainConfig(canonical_name(env), **{k: v for k, v in sides.items() if v}, **config,
                               hp=Hyperparameters(**hp))
        out = writable_directory(stamped(out, f"train-{settings.scenario}-{settings.normal_algo}-vs-"
                                              f"{settings.adversary_algo}"))
        if seeds is None:
            typer.echo(f"checkpoint written to {train_with_progress(settings, out, resume)}")
            return
        from agents.training import train_seeds

        for path in train_seeds(settings, parse_ints(seeds, "--seeds"), out, jobs, resume):
            typer.echo(f"trained {path}")


def train_with_progress(config: TrainConfig, out: Path, resume: bool) -> Path:
    from agents.training import train

    with progress_bar("rewards", "rate") as bar:
        task = bar.add_task(f"train {config.scenario}", total=config.episodes, rewards="", rate="")

        def show(progress: TrainProgress) -> None:
            bar.update(task, completed=progress.episodes, rate=f"{progress.env_steps_per_s:,.0f} env-steps/s",
                       rewards=" ".join(f"{side} {value:8.2f}" for side, value in progress.team_rewards.items()))

        return train(config, out, resume=resume, progress=show)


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
    from tournaments import crossplay
    from tournaments.evaluation import EvaluationSettings
    from tournaments.scheduling import Execution

    names = scenario_names(envs)
    done: CellsDone | None = None
    with one_line_errors(), progress_bar("note") as bar:
        task = bar.add_task("cross-play cells", total=None, note="")

        def show(progress: CellsDone) -> None:
            nonlocal done
            done = progress
            note = f"{progress.last.scenario} ({progress.cached} from cache)" if progress.last else ""
            bar.update(task, total=progress.total, completed=progress.finished, note=note)

        try:
            outcome = crossplay.run(names, population or [], EvaluationSettings(**settings), stamped(out, "crossplay"),
                                    Execution(**execution), show)
        except KeyboardInterrupt:
            finished = f"{done.finished} of {done.total} cells are" if done else "the finished cells are"
            fail(f"interrupted: {finished} finished and cached in {execution['cache']}; run the same command again "
                 "to continue")
    summary = crossplay.algorithm_table(outcome.matrix)
    table(f"Cross-play: mean normal-team return over {settings['count']} configurations",
          ["scenario", "normal", "adversary", "normal return", "adversary return", "cells"],
          [[r.env, r.normal_algo, r.adversary_algo, f"{r.normal_reward:.3f}", f"{r.adversary_reward:.3f}", str(r.cells)]
           for r in summary.itertuples()], right={"normal return", "adversary return", "cells"})
    typer.echo(f"{outcome.cells} cells ({outcome.cached} from the cache) -> {outcome.out}")
    if report:
        make_report([outcome.out], outcome.out / "report")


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
    from tournaments import disruption
    from tournaments.disruption import DisruptSettings
    from tournaments.scheduling import Execution

    names = scenario_names(envs) if envs is not None else None
    done: RunsDone | None = None
    with one_line_errors(), progress_bar("note") as bar:
        overall, tasks = bar.add_task("disruptor runs", total=None, note=""), {}

        def show(progress: RunUpdate | RunsDone) -> None:
            nonlocal done
            if isinstance(progress, disruption.RunsDone):
                done = progress
                if progress.last in tasks:
                    bar.update(tasks[progress.last], visible=False)
                note = (f"last: {progress.last.scenario} seed {progress.last.seed} -> "
                        f"{progress.final_normal_reward:.3f}" if progress.last else "")
                bar.update(overall, total=progress.total, completed=progress.finished, note=note)
                return
            if progress.run not in tasks:
                tasks[progress.run] = bar.add_task(f"  {progress.run.scenario} {progress.victim_algo} seed "
                                                   f"{progress.run.seed}", total=progress.total, note="")
            bar.update(tasks[progress.run], completed=progress.episode,
                       note=f"normal reward {progress.normal_reward:8.3f}")

        try:
            plan = replace(DisruptSettings(**settings), hp=Hyperparameters(**hp))
            outcome = disruption.run(victim, population or [], parse_ints(seeds, "--seeds"), plan,
                                     stamped(out, "disrupt"), names, Execution(**execution), show)
        except KeyboardInterrupt:
            finished = f"{done.finished} of {done.total} disruptor runs are" if done else "the finished runs are"
            fail(f"interrupted: {finished} finished and cached in {execution['cache']}; run the same command again "
                 "to continue")
    rows = [[str(env), str(algo), str(group.victim_sha256.nunique()), str(len(group)),
             *(f"{group[column].mean():.3f}" for column in ("initial_normal_reward", "final_normal_reward", "gap"))]
            for (env, algo), group in outcome.summary.groupby(["env", "victim_algo"], sort=False)]
    table("Frozen normal teams against disruptive adversaries (mean return)",
          ["scenario", "victim", "victims", "runs", "before", "after", "gap"], rows,
          right={"victims", "runs", "before", "after", "gap"})
    typer.echo(f"{outcome.runs} disruptor runs ({outcome.cached} from the cache) -> {outcome.out}")
    if report:
        make_report([outcome.out], outcome.out / "report")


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
    from arena.files import writable_directory

    for run in runs:
        if not run.is_dir():
            fail(f"{run} does not exist" if not run.exists() else f"{run} is a file, not a run directory")
    with one_line_errors():
        folder = writable_directory(out if out is not None else runs[0] / "report")
    make_report(runs, folder)


def main() -> None:
    """Console entry point: usage errors as one line on stderr (exit 2), never a traceback."""
    import sys
    import warnings

    # warnings as one line a user can read, not a source excerpt
    warnings.formatwarning = lambda message, category, *rest: f"warning: {message}\n"
    try:
        code = app(standalone_mode=False)  # returns the code of a typer.Exit raised inside a command
        sys.exit(code if isinstance(code, int) else 0)
    except typer.Exit as done:
        sys.exit(done.exit_code)
    except typer.Abort:
        typer.secho("error: aborted", err=True, fg=typer.colors.RED)
        sys.exit(130)
    except Exception as error:
        # typer's (or click's) usage errors: duck-typed, as typer moved from click to a vendored copy
        if not (hasattr(error, "format_message") and hasattr(error, "exit_code")):
            raise
        if type(error).__name__ == "NoArgsIsHelpError":
            error.show()
            sys.exit(0)
        typer.secho(f"error: {error.format_message()}", err=True, fg=typer.colors.RED)
        sys.exit(error.exit_code)


if __name__ == "__main__":
    main()
