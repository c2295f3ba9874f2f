"""`arena train` and `arena zoo`: training teams, and building, checking and listing the model zoo."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from arena.cli.application import (
    EXECUTION,
    HYPERPARAMETERS,
    TRAIN_CONFIG,
    ZOO_PLAN,
    EnvsOption,
    WorkOption,
    ZooOption,
    app,
    fail,
    one_line_errors,
    scenario_names,
    stamped,
    zoo_app,
)
from arena.settings import Fields, options_from, parse_ints


@app.command()
@options_from(config=Fields(TRAIN_CONFIG, exclude=("scenario", "normal_algo", "adversary_algo", "hp")),
              hp=HYPERPARAMETERS)
def train(
    env: Annotated[str, typer.Option("--env", help="Scenario: a paper name or an mpe2 id.")],
    algo: Annotated[str | None, typer.Option(help="Algorithm of both teams: maddpg, m3ddpg or ddpg.")] = None,
    normal_algo: Annotated[str | None, typer.Option(help="The normal team's algorithm, over --algo.")] = None,
    adversary_algo: Annotated[str | None, typer.Option(help="The adversary's algorithm, over --algo.")] = None,
    seeds: Annotated[str | None, typer.Option(help="Comma-separated seeds; each trains into --out/seed-<s>.")] = None,
    jobs: Annotated[int, typer.Option(help="Processes the seeds are split over (joblib).")] = 1,
    batch: Annotated[int, typer.Option(help="Seeds trained as one batch in a process (one stacked learner and "
                                            "env); 0 splits the seeds evenly over --jobs.")] = 0,
    out: Annotated[Path | None, typer.Option(help="Run directory (default runs/train-<env>-<algos>-<time>).")] = None,
    resume: Annotated[bool, typer.Option(help="Continue the run in --out from its training state (or start it "
                                              "if there is none yet).")] = False,
    *, config: dict[str, Any], hp: dict[str, Any],
) -> None:
    """Train MADDPG / M3DDPG / DDPG teams on a scenario and write checkpoints the arena can load."""
    from agents.learner import Hyperparameters
    from agents.training import Diverged, TrainConfig, saved_episodes, train, train_seeds
    from arena.display import TrainBars
    from arena.files import writable_directory
    from arena.scenarios import canonical_name

    sides: dict[str, Any] = {"normal_algo": normal_algo or algo, "adversary_algo": adversary_algo or algo}
    with one_line_errors():
        settings = TrainConfig(canonical_name(env), **{k: v for k, v in sides.items() if v}, **config,
                               hp=Hyperparameters(**hp))
        out = writable_directory(stamped(out, f"train-{settings.scenario}-{settings.normal_algo}-vs-"
                                              f"{settings.adversary_algo}"))
        try:
            if seeds is None:
                with TrainBars(settings.scenario, settings.episodes) as bars:
                    path = train(settings, out, resume, progress=bars)
                typer.echo(f"checkpoint written to {path}")
                return
            for path in train_seeds(settings, parse_ints(seeds, "--seeds"), out, jobs, resume, batch):
                typer.echo(f"trained {path}")
        except Diverged as error:  # the other runs of the batch finished
            fail(str(error))
        except KeyboardInterrupt:
            runs = [out] if seeds is None else sorted(out.glob("seed-*"))
            saved = ", ".join(f"{run} at episode {saved_episodes(run) or 0}" for run in runs) or "none"
            fail(f"interrupted; saved training states: {saved}. Run the same command with --resume to continue")



@zoo_app.command("train")
@options_from(plan=Fields(ZOO_PLAN, exclude=("scenarios", "algorithms", "alpha_grid")),
              execution=Fields(EXECUTION, exclude=("cache", "force")))
def zoo_train(zoo: ZooOption, envs: EnvsOption = "all", work: WorkOption = Path("runs/zoo"), *,
              plan: dict[str, Any], execution: dict[str, Any]) -> None:
    """Train what the zoo lacks of its plan, skipping finished members and resuming interrupted ones; each
    scenario's M3DDPG alpha is chosen by the plan's rule before its M3DDPG members train."""
    from agents.training import Diverged
    from arena.display import ZooBars
    from tournaments.scheduling import Execution
    from tournaments.zoo_training import ZooPlan, build

    with one_line_errors(), ZooBars() as bars:
        try:
            entries = build(ZooPlan(tuple(scenario_names(envs)), **plan), Execution(**execution), zoo, work, bars)
        except Diverged as error:  # the other members of its batch finished and are in the zoo
            fail(str(error))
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


@zoo_app.command("time")
def zoo_time(zoo: ZooOption) -> None:
    """What the zoo's members cost to train: per purpose and scenario, members, batches, process-seconds, and
    per member a batch's wall time over its size."""
    from agents.model_zoo import read_manifest
    from arena.display import print_frame
    from results.training_time import training_time

    with one_line_errors():
        table = training_time(read_manifest(zoo))
    print_frame(f"Training time of the zoo {zoo}", table)


@zoo_app.command("list")
def zoo_list(zoo: ZooOption) -> None:
    """The zoo's manifest as a table, and how much of its plan is built."""
    from agents.model_zoo import read_manifest
    from arena.display import print_manifest
    from tournaments.zoo_training import plan_progress

    with one_line_errors():
        print_manifest(read_manifest(zoo))
        done, total, todo = plan_progress(zoo)
    shown = ", ".join(todo[:3]) + (", ..." if len(todo) > 3 else "")
    typer.echo(f"{done} of the plan's {total} members in the zoo" + (f"; next: {shown}" if todo else ""))
