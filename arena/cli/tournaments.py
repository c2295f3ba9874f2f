"""`arena crossplay`, `arena disrupt`, `arena stress`, `arena report`, `arena rate` and `arena export`: the
tournaments, the report of their runs, the population's ratings and the exports for other tools."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from arena.cli.application import (
    DISRUPTION,
    EVALUATION,
    EXECUTION,
    HYPERPARAMETERS,
    RATING,
    REPORT,
    STRESS,
    EnvsOption,
    PopulationOption,
    ReportOption,
    app,
    export_app,
    finish,
    interrupted,
    make_report,
    one_line_errors,
    scenario_names,
    stamped,
)
from arena.settings import Fields, options_from, parse_ints


@app.command()
@options_from(settings=Fields(EVALUATION, exclude=("dtype",), rename={"count": "configs"}),
              execution=Fields(EXECUTION, exclude=("batch",)))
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


@app.command()
@options_from(stress=STRESS, settings=Fields(EVALUATION, exclude=("dtype",), rename={"count": "configs"}),
              execution=EXECUTION)
def stress(
    envs: EnvsOption = "all",
    population: PopulationOption = None,
    out: Annotated[Path | None, typer.Option(help="Results folder (default runs/stress-<time>).")] = None,
    report: ReportOption = True,
    *, stress: dict[str, Any], settings: dict[str, Any], execution: dict[str, Any],
) -> None:
    """Every normal team of the population against every adversary team, per scenario, under a threat to its
    observations, actions, teammates or physics at a list of strengths (strength 0 is the cross-play).

    Writes stress_episodes.parquet (one row per threat variant, strength, cell and configuration),
    stress_means.csv, prepared_curves.csv (traitors' learning curves) and run.json.
    """
    from arena.display import StressBars, print_frame
    from tournaments import stress as stress_run
    from tournaments.evaluation import EvaluationSettings
    from tournaments.scheduling import Execution

    with one_line_errors(), StressBars() as bars:
        try:
            outcome = stress_run.run(scenario_names(envs), population or [], stress_run.StressSettings(**stress),
                                     EvaluationSettings(**settings), stamped(out, "stress"), Execution(**execution),
                                     bars, bars.prepared)
        except KeyboardInterrupt:
            interrupted(bars, "cells", execution["cache"])
    for line in outcome.skipped:
        typer.echo(f"skipped: {line}")
    print_frame(f"Stress: mean returns over {settings['count']} configurations", outcome.means)
    finish(f"{outcome.cells} cells ({outcome.cached} from the cache)", outcome.out, report)


@app.command()
@options_from(settings=Fields(REPORT))
def report(
    runs: Annotated[list[Path], typer.Argument(help="Cross-play, disruption or training run directories (or "
                                                    "folders of them).")],
    out: Annotated[Path | None, typer.Option(help="Report folder (default: the first run's report/).")] = None,
    allow_mixed: Annotated[bool, typer.Option(help="Report runs made with different configuration sets or code "
                                                   "versions together.")] = False,
    replays: Annotated[bool, typer.Option(help="Add replays (a strip and GIFs) of each scenario's best and worst "
                                               "cross-play cells; needs the checkpoints where the cross-play "
                                               "found them.")] = False,
    *, settings: dict[str, Any],
) -> None:
    """Tables (CSV, Markdown, LaTeX), Figure-2/3 style plots (PNG, PDF) and REPORT.md from finished runs."""
    make_report(runs, out if out is not None else runs[0] / "report", allow_mixed, replays, settings)


@app.command()
@options_from(settings=Fields(RATING))
def rate(
    runs: Annotated[list[Path], typer.Argument(help="Cross-play runs (or a folder with a cross-play's matrix.csv "
                                                    "alone: cell means), and disruption runs of the same teams "
                                                    "for their exploitability.")],
    out: Annotated[Path | None, typer.Option(help="Ratings folder (default: the first run's ratings/).")] = None,
    allow_mixed: Annotated[bool, typer.Option(help="Rate runs made with different configuration sets or code "
                                                   "versions together.")] = False,
    *, settings: dict[str, Any],
) -> None:
    """Population ratings per scenario (alpha-Rank, Nash averaging, Elo, openskill) of teams and algorithms,
    with intervals and rank stability, and rliable's aggregates across scenarios: tables, figures, RATINGS.md."""
    from arena.display import print_frame
    from results.ratings.population import RatingSettings
    from results.report import write_ratings

    target = out if out is not None else runs[0] / "ratings"
    with one_line_errors():
        rated, files = write_ratings(runs, target, RatingSettings(**settings), allow_mixed)
    table = rated.table[rated.table["level"] == "algorithm"]
    print_frame("Ratings per algorithm (rank 1 is the best of its role)",
                table[["env", "rating", "role", "entity", "value", "rank", "rank_stability", "note"]].fillna(""))
    typer.echo(f"ratings: {len(files)} files -> {target / 'RATINGS.md'}")


@export_app.command("marl-eval")
def export_marl_eval(
    runs: Annotated[list[Path], typer.Argument(help="Cross-play runs (their population's training curves are "
                                                    "read where they were trained), and training runs.")],
    out: Annotated[Path, typer.Option(help="The JSON file.")] = Path("marl_eval.json"),
    allow_mixed: Annotated[bool, typer.Option(help="Export runs made with different configuration sets or code "
                                                   "versions together.")] = False,
) -> None:
    """marl-eval's JSON: per scenario, algorithm and run, the training curve and the cross-play returns."""
    from results.exports import export_marl_eval as export

    with one_line_errors():
        path = export(runs, out, allow_mixed)
    typer.echo(f"marl-eval results written to {path}")


@app.command("export-episodes")
def export_episodes(
    run: Annotated[Path, typer.Argument(help="A cross-play run directory (its episodes.parquet).")],
    out: Annotated[Path | None, typer.Option(help="The CSV file (default: RUN/episodes.csv).")] = None,
) -> None:
    """A cross-play run's per-episode results as CSV, one row per cell and configuration."""
    from results.loading import export_episodes as export

    with one_line_errors():
        path = export(run, out if out is not None else run / "episodes.csv")
    typer.echo(f"episodes written to {path}")


@app.command()
@options_from(settings=Fields(EVALUATION, exclude=("dtype", "count")))
def replay(
    normal: Annotated[Path, typer.Argument(help="Checkpoint whose normal team plays (a directory, e.g. a zoo "
                                                "member under agents/zoo, or 'random').")],
    adversary: Annotated[Path, typer.Argument(help="Checkpoint whose adversary team plays (or 'random'); in a "
                                                   "cooperative scenario, the partner.")],
    config: Annotated[int, typer.Option("--config", help="Configuration i of the fixed set (0-2499).")] = 0,
    env: Annotated[str | None, typer.Option("--env", help="Scenario (needed only when both teams are "
                                                          "'random').")] = None,
    out: Annotated[Path, typer.Option(help="The animation: a .gif, or a .mp4 (needs ffmpeg).")] = Path("replay.gif"),
    seat: Annotated[str | None, typer.Option(help="In a cooperative scenario, the seat the second checkpoint's "
                                                  "agent takes beside the first's others (default: the first "
                                                  "seat).")] = None,
    *, settings: dict[str, Any],
) -> None:
    """Draw one match as the cross-play plays it (same configuration, same noise) to an animated GIF or MP4,
    with the step, the returns so far and the team names on every frame."""
    from results.replays import replay as draw_replay
    from tournaments.evaluation import EvaluationSettings

    with one_line_errors():
        path = draw_replay(normal, adversary, config, EvaluationSettings(**settings), out,
                           scenario_names(env)[0] if env else None, seat)
    typer.echo(f"replay written to {path}")
