"""The `arena` command line: flags, one library call per command, one-line errors and display.

Options that set a library setting are built from the settings dataclasses' fields (`arena.settings`), so their
defaults and help live there. Each command imports what it needs inside itself, so `arena --help` stays fast
and the package's lower layers never import the upper ones.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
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
    typer.Option("--population", help="A checkpoint directory or a folder searched for them; repeatable. "
                                      "Default: the shipped zoo (agents/zoo).")]
ReportOption = Annotated[bool, typer.Option(help="Write the tables, figures and REPORT.md into OUT/report.")]
# the settings dataclasses whose fields are options, imported when a command is built, not with this module
TRAIN_CONFIG, HYPERPARAMETERS = "agents.training:TrainConfig", "agents.learner:Hyperparameters"
EVALUATION, DISRUPTION = "tournaments.evaluation:EvaluationSettings", "tournaments.disruption:DisruptSettings"
EXECUTION = "tournaments.scheduling:Execution"
ZOO_PLAN = "tournaments.zoo_training:ZooPlan"
ZooOption = Annotated[Path | None, typer.Option("--zoo", help="The zoo folder (default: the shipped agents/zoo).")]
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


def zoo_dir(zoo: Path | None) -> Path:
    from agents.model_zoo import ZOO_DIR

    return zoo or ZOO_DIR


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
    from arena.display import print_table
    from arena.scenarios import NAMES, SCENARIOS

    rows = [[name if i == 0 else "", spec.mpe2_id if i == 0 else "", agent, spec.role(agent), str(spec.obs_dims[i]),
             str(spec.act_dim)] for name in NAMES for spec in [SCENARIOS[name]] for i, agent in enumerate(spec.agents)]
    print_table("Scenarios (mpe2 1.1, continuous actions, 25 steps)", rows,
                ["scenario", "mpe2 id", "agent", "role", "obs", "act"])


@configs_app.command("verify")
def configs_verify(envs: EnvsOption = "all") -> None:
    """Check the shipped sets against their manifest hashes, then regenerate them from mpe2 and compare."""
    from arena.configs.reference import verify
    from arena.display import print_table

    with one_line_errors():
        checks = verify(scenario_names(envs))
    for check in checks:
        if check.problem:
            typer.secho(f"{check.scenario}: {check.problem}", err=True, fg=typer.colors.RED)
    print_table("Configuration sets", [[c.scenario, str(c.count), c.expected[:16] + "...", "ok" if c.shipped_ok else
                                        "MISMATCH", "ok" if c.regenerated_ok else f"MISMATCH ({c.regenerated[:16]}...)"]
                                       for c in checks],
                ["scenario", "configs", "sha256 (manifest)", "shipped file", "regenerated from mpe2"])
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
    print_frame(f"Cross-play: mean normal-team return over {settings['count']} configurations", outcome.table,
                ["scenario", "normal", "adversary", "normal return", "adversary return", "cells"])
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
    print_frame("Frozen normal teams against disruptive adversaries (mean return)", outcome.table,
                ["scenario", "victim", "victims", "runs", "before", "after", "gap"])
    finish(f"{outcome.runs} disruptor runs ({outcome.cached} from the cache)", outcome.out, report)


@zoo_app.command("train")
@options_from(plan=Fields(ZOO_PLAN, exclude=("scenarios", "algorithms", "alpha_grid")),
              execution=Fields(EXECUTION, exclude=("cache", "force")))
def zoo_train(envs: EnvsOption = "all", zoo: ZooOption = None, work: WorkOption = Path("runs/zoo"), *,
              plan: dict[str, Any], execution: dict[str, Any]) -> None:
    """Train what the zoo lacks of its plan (skipping finished members, resuming interrupted ones), choosing
    each scenario's M3DDPG alpha by the plan's rule before its M3DDPG members train."""
    from arena.display import ZooBars
    from tournaments.scheduling import Execution
    from tournaments.zoo_training import ZooPlan, build

    with one_line_errors(), ZooBars() as bars:
        entries = build(ZooPlan(tuple(scenario_names(envs)), **plan), Execution(**execution), zoo_dir(zoo), work,
                        bars)
    typer.echo(f"{len(entries)} members in {zoo_dir(zoo)}")


@zoo_app.command("verify")
def zoo_verify(zoo: ZooOption = None) -> None:
    """Check every member's weights against its hash and every manifest row against its meta.json."""
    from agents.model_zoo import read_manifest, verify

    for problem in (problems := verify(zoo_dir(zoo))):
        typer.secho(problem, err=True, fg=typer.colors.RED)
    if problems:
        fail(f"{len(problems)} problem(s) in the zoo {zoo_dir(zoo)}")
    typer.echo(f"ok: {len(read_manifest(zoo_dir(zoo)))} members verified in {zoo_dir(zoo)}")


@zoo_app.command("list")
def zoo_list(zoo: ZooOption = None) -> None:
    """The zoo's manifest as a table."""
    from agents.model_zoo import read_manifest
    from arena.display import print_manifest

    with one_line_errors():
        print_manifest(read_manifest(zoo_dir(zoo)))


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
            cast(Any, error).show()
            sys.exit(0)
        typer.secho(f"error: {error.format_message()}", err=True, fg=typer.colors.RED)
        sys.exit(error.exit_code)


if __name__ == "__main__":
    main()
