"""The `arena` command line. Each command imports what it needs inside itself, so `arena --help` stays fast and
the package's lower layers never import the upper ones."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, NoReturn

import typer

if TYPE_CHECKING:
    from rich.console import Console

app = typer.Typer(no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False,
                  help="Robustness evaluation and tournaments for multi-agent RL on the particle worlds (M3DDPG).")
configs_app = typer.Typer(no_args_is_help=True, help="The fixed 2500-configuration evaluation sets.")
app.add_typer(configs_app, name="configs")

ProfileOption = Annotated[str, typer.Option("--profile", help="World: mpe2 or mpe-2018.")]
DeviceOption = Annotated[str, typer.Option("--device", help="cpu or cuda.")]
EnvsOption = Annotated[
    str, typer.Option("--envs", help="'all' or a comma-separated list of scenario names or mpe2 ids.")]


def fail(message: str) -> NoReturn:
    """One line on stderr and exit status 1: errors a user can act on, never a traceback."""
    typer.secho(f"error: {message}", err=True, fg=typer.colors.RED)
    raise typer.Exit(1)


def console() -> Console:
    """A rich console that does not squeeze tables when output goes to a pipe or a CI log."""
    from rich.console import Console

    plain = Console()
    return plain if plain.is_terminal else Console(width=140)


def scenario_names(envs: str) -> list[str]:
    from arena.scenarios import parse_list

    try:
        return parse_list(envs)
    except ValueError as error:
        fail(str(error))


@app.command()
def envs() -> None:
    """List the scenarios: agents in mpe2 order, their roles, observation and action sizes."""
    from rich.table import Table

    from arena.scenarios import NAMES, SCENARIOS

    table = Table(title="Scenarios (mpe2 1.1, continuous actions, 25 steps)")
    for column in ("scenario", "mpe2 id", "agent", "role", "obs", "act"):
        table.add_column(column)
    for name in NAMES:
        spec = SCENARIOS[name]
        for i, agent in enumerate(spec.agents):
            first = i == 0
            table.add_row(name if first else "", spec.mpe2_id if first else "", agent, spec.role(agent),
                          str(spec.obs_dims[i]), str(spec.act_dim), end_section=i == spec.num_agents - 1)
    console().print(table)


@configs_app.command("verify")
def configs_verify(envs: EnvsOption = "all") -> None:
    """Check the shipped sets against their manifest hashes, then regenerate them from mpe2 and compare."""
    from rich.table import Table

    from arena.configs import ConfigSetError, load, manifest
    from arena.configs.reference import generate

    names = scenario_names(envs)
    try:
        entries = manifest()
    except ConfigSetError as error:
        fail(str(error))
    table = Table(title="Configuration sets")
    for column in ("scenario", "configs", "sha256 (manifest)", "shipped file", "regenerated from mpe2"):
        table.add_column(column)
    failures = 0
    for name in names:
        expected = str(entries.get(name, {}).get("sha256", ""))
        try:
            shipped = load(name)
            shipped_ok, count = shipped.sha256 == expected, len(shipped)
        except ConfigSetError as error:
            shipped_ok, count = False, 0
            typer.secho(f"{name}: {error}", err=True, fg=typer.colors.RED)
        regenerated = generate(name, int(entries.get(name, {}).get("count", count) or 0))
        regenerated_ok = regenerated.sha256 == expected
        failures += (not shipped_ok) + (not regenerated_ok)
        table.add_row(name, str(count), expected[:16] + "...", "ok" if shipped_ok else "MISMATCH",
                      "ok" if regenerated_ok else f"MISMATCH ({regenerated.sha256[:16]}...)")
    console().print(table)
    if failures:
        fail(f"{failures} check(s) failed: the configuration sets do not match their hashes")


@configs_app.command("build")
def configs_build(envs: EnvsOption = "all") -> None:
    """Maintainers only: regenerate the shipped sets from the installed mpe2 and rewrite the manifest."""
    from arena.configs.reference import build_package_data

    for name, entry in build_package_data(tuple(scenario_names(envs))).items():
        typer.echo(f"{name}: {entry['count']} configurations, sha256 {entry['sha256']}")


def check_out(out: Path) -> None:
    """Refuse an --out that is a file before any work starts; the directory itself is made at the end."""
    if out.exists() and not out.is_dir():
        fail(f"--out {out} is a file, not a directory")


def writable_directory(out: Path) -> Path:
    """`out` as a directory we can write, or a one-line failure that says why."""
    check_out(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".arena-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as error:
        fail(f"cannot write to --out {out}: {error.strerror or error}")
    return out


def parse_ints(text: str, what: str) -> list[int]:
    try:
        values = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        fail(f"{what} must be comma-separated integers, got {text!r}")
    if not values:
        fail(f"{what} is empty")
    return values


def _train_one(config: object, out: Path, resume: bool, threads: int) -> str:
    """A joblib job: one seed, in its own process, with its share of the cores."""
    import torch

    from agents.training import train

    torch.set_num_threads(threads)
    return str(train(config, out, resume=resume))


@app.command()
def train(
    env: Annotated[str, typer.Option("--env", help="Scenario: a paper name or an mpe2 id.")],
    algo: Annotated[str, typer.Option(help="Algorithm of both teams: maddpg, m3ddpg or ddpg.")] = "maddpg",
    normal_algo: Annotated[str | None, typer.Option(help="Override the normal team's algorithm.")] = None,
    adversary_algo: Annotated[str | None, typer.Option(help="Override the adversary's algorithm.")] = None,
    alpha: Annotated[float, typer.Option(help="MAAL perturbation rate for opponents (paper grid: 0.1, 0.01, "
                                              "0.001).")] = 0.01,
    alpha_team: Annotated[float, typer.Option(help="MAAL perturbation rate for teammates.")] = 1e-5,
    maal_variant: Annotated[str, typer.Option(help="'paper' (Eqs. 13-14) or 'reference-code' (the released "
                                                   "code: actor ignores MAAL, critic perturbs all others with "
                                                   "alpha).")] = "paper",
    maal_steps: Annotated[int, typer.Option(help="Normalised gradient steps of alpha/K in the inner "
                                                 "minimisation; 1 is the paper.")] = 1,
    seed: Annotated[int, typer.Option(help="Random seed of a single run.")] = 0,
    seeds: Annotated[str | None, typer.Option(help="Comma-separated seeds; each trains into --out/seed-<s>.")] = None,
    jobs: Annotated[int, typer.Option(help="Seeds trained in parallel (joblib processes).")] = 1,
    episodes: Annotated[int, typer.Option(help="Episodes to train, counted over all parallel worlds.")] = 60_000,
    num_envs: Annotated[int, typer.Option(help="Parallel worlds; the data and update budget do not depend on "
                                               "it.")] = 100,
    out: Annotated[Path | None, typer.Option(help="Run directory (default runs/train-<env>-<algos>-<time>).")] = None,
    resume: Annotated[bool, typer.Option(help="Continue the interrupted run in --out.")] = False,
    profile: ProfileOption = "mpe2",
    device: DeviceOption = "cpu",
    lr_actor: Annotated[float, typer.Option(help="Adam learning rate of the actors.")] = 1e-2,
    lr_critic: Annotated[float, typer.Option(help="Adam learning rate of the critics.")] = 1e-2,
    gamma: Annotated[float, typer.Option(help="Discount factor.")] = 0.95,
    batch_size: Annotated[int, typer.Option(help="Minibatch size per agent and update round.")] = 1024,
    buffer_size: Annotated[int, typer.Option(help="Replay capacity in transitions.")] = 1_000_000,
    learning_starts: Annotated[int, typer.Option(help="Transitions stored before the first update.")] = 25_600,
    update_every: Annotated[int, typer.Option(help="Transitions per update round.")] = 100,
    tau: Annotated[float, typer.Option(help="Polyak rate of the target networks.")] = 0.01,
    grad_clip: Annotated[float, typer.Option(help="Gradient-norm clip per variable.")] = 0.5,
    actor_reg: Annotated[float, typer.Option(help="Weight of mean(logits^2) in the actor loss.")] = 1e-3,
    hidden: Annotated[str, typer.Option(help="Hidden layer sizes, comma-separated.")] = "64,64",
    log_every: Annotated[int, typer.Option(help="Episodes per learning-curve row.")] = 1000,
    save_every: Annotated[int, typer.Option(help="Episodes between intermediate checkpoints.")] = 10_000,
    compile: Annotated[bool, typer.Option("--compile", help="torch.compile the update round and the env step: "
                                          "about 20% faster on CPU after 10-30 s of compilation; needs a C++ "
                                          "compiler on CPU. Results are as repeatable, but not bit-identical to an "
                                          "eager run.")] = False,
) -> None:
    """Train MADDPG / M3DDPG / DDPG teams on a scenario and write checkpoints the arena can load."""
    import time
    from dataclasses import replace

    from agents.checkpoint import CheckpointError
    from agents.learner import Hyperparameters
    from agents.training import TrainConfig
    from arena.scenarios import canonical_name

    try:
        scenario = canonical_name(env)
        hp = Hyperparameters(lr_actor=lr_actor, lr_critic=lr_critic, gamma=gamma, batch_size=batch_size,
                             buffer_size=buffer_size, learning_starts=learning_starts, update_every=update_every,
                             tau=tau, grad_clip=grad_clip, actor_reg=actor_reg,
                             hidden=tuple(parse_ints(hidden, "--hidden")), alpha=alpha, alpha_team=alpha_team,
                             maal_variant=maal_variant, maal_steps=maal_steps)
        config = TrainConfig(scenario, normal_algo=normal_algo or algo, adversary_algo=adversary_algo or algo,
                             seed=seed, episodes=episodes, num_envs=num_envs, profile=profile, device=device,
                             log_every=log_every, save_every=save_every, compile=compile, hp=hp)
    except ValueError as error:
        fail(str(error))
    if compile and not device.startswith("cuda"):
        check_cxx_compiler()
    if jobs < 1:
        fail(f"--jobs must be at least 1, got {jobs}")
    if device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            fail("--device cuda was asked for but torch sees no CUDA device")
    if out is None:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        out = Path("runs") / f"train-{scenario}-{config.normal_algo}-vs-{config.adversary_algo}-{stamp}"
    out = writable_directory(out)

    if seeds is None:
        try:
            _train_with_progress(config, out, resume)
        except CheckpointError as error:
            fail(str(error))
        return
    import os

    from joblib import Parallel, delayed

    seed_list = parse_ints(seeds, "--seeds")
    threads = max(1, (os.cpu_count() or 1) // jobs)
    tasks = [delayed(_train_one)(replace(config, seed=s), out / f"seed-{s}", resume, threads) for s in seed_list]
    try:
        for path in Parallel(n_jobs=jobs, return_as="generator_unordered")(tasks):
            typer.echo(f"trained {path}")
    except CheckpointError as error:
        fail(str(error))


def _train_with_progress(config: object, out: Path, resume: bool) -> None:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from agents.training import train

    columns = (TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[rewards]}"), TextColumn("{task.fields[rate]}"), TimeRemainingColumn())
    with Progress(*columns, console=console(), transient=False) as bar:
        task = bar.add_task(f"train {config.scenario}", total=config.episodes, rewards="", rate="")

        def report(progress: object) -> None:
            rewards = " ".join(f"{side} {value:8.2f}" for side, value in progress.team_rewards.items())
            bar.update(task, completed=progress.episodes, rewards=rewards,
                       rate=f"{progress.env_steps_per_s:,.0f} env-steps/s")

        path = train(config, out, resume=resume, progress=report)
    typer.echo(f"checkpoint written to {path}")


PopulationOption = Annotated[
    list[Path] | None,
    typer.Option("--population", help="A checkpoint directory or a folder searched for them; repeatable. "
                                      "Default: the shipped zoo (agents/zoo).")]
JobsOption = Annotated[int | None, typer.Option("--jobs", help="Parallel jobs (local processes); default all "
                                                                 "cores.")]
BackendOption = Annotated[str, typer.Option("--backend", help="loky (local processes) or dask (a "
                                                                "dask.distributed cluster, see --scheduler).")]
SchedulerOption = Annotated[str | None, typer.Option("--scheduler", help="Address of the dask scheduler, e.g. "
                                                                         "tcp://HOST:8786 (with --backend dask).")]
CacheOption = Annotated[Path, typer.Option("--cache", help="Folder of finished cells and runs, keyed by their "
                                                           "content; re-runs skip what is there.")]
ForceOption = Annotated[bool, typer.Option("--force", help="Recompute everything, ignoring the cache.")]
ReportOption = Annotated[bool, typer.Option(help="Write the tables, figures and REPORT.md into OUT/report.")]


def load_teams(population: list[Path] | None, scenarios: list[str]) -> dict[str, list[object]]:
    """The population split by scenario, or a one-line failure naming the bad path or file."""
    from agents.checkpoint import CheckpointError
    from tournaments.population import PopulationError, default_population, load_population, require_teams

    try:
        members = load_population(population or default_population())
        return require_teams(members, scenarios)
    except (PopulationError, CheckpointError) as error:
        fail(str(error))


def check_cxx_compiler() -> None:
    """`--compile` on CPU builds C++ kernels: say so in one line, before any work, when there is no compiler."""
    import os
    import shutil

    compiler = os.environ.get("CXX", "g++")  # where Inductor looks first
    if shutil.which(compiler) is None:
        fail(f"--compile on CPU needs a C++ compiler and {compiler!r} is not on PATH; install g++ (or set CXX), "
             "or train without --compile")


def check_run_options(backend: str, scheduler: str | None, jobs: int | None, device: str) -> int:
    """The number of jobs, after checking the backend, scheduler and device settings."""
    import os

    from tournaments.scheduling import check_backend

    jobs = jobs if jobs is not None else os.cpu_count() or 1
    try:
        check_backend(backend, scheduler, jobs)
    except ValueError as error:
        fail(str(error))
    if device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            fail("--device cuda was asked for but torch sees no CUDA device")
    return jobs


def stamped(out: Path | None, command: str) -> Path:
    import time

    return out if out is not None else Path("runs") / f"{command}-{time.strftime('%Y%m%d-%H%M%S')}"


def progress_bar() -> object:
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TextColumn("{task.fields[note]}"), TimeElapsedColumn(), TimeRemainingColumn(),
                    console=console())


@app.command()
def crossplay(
    envs: EnvsOption = "all",
    population: PopulationOption = None,
    configs: Annotated[int, typer.Option("--configs", help="Evaluate on the first N of the 2500 fixed "
                                                           "configurations.")] = 2500,
    deterministic: Annotated[bool, typer.Option(help="Act with softmax(logits) instead of Gumbel-softmax "
                                                     "samples.")] = False,
    noise_seed: Annotated[int, typer.Option(help="Seed of the per-configuration Gumbel noise streams.")] = 0,
    jobs: JobsOption = None,
    backend: BackendOption = "loky",
    scheduler: SchedulerOption = None,
    out: Annotated[Path | None, typer.Option(help="Results folder (default runs/crossplay-<time>).")] = None,
    cache: CacheOption = Path("runs/cache"),
    force: ForceOption = False,
    profile: ProfileOption = "mpe2",
    device: DeviceOption = "cpu",
    report: ReportOption = True,
) -> None:
    """Every normal team of the population against every adversary team, per scenario (the paper's Figure 2).

    Writes episodes.csv (one row per cell and configuration), matrix.csv (per-cell means) and run.json.
    """
    import time

    from arena.files import write_csv, write_json
    from arena.profiles import get_profile
    from tournaments.crossplay import algorithm_table, crossplay, matrix_table, plan
    from tournaments.evaluation import EvaluationSettings
    from tournaments.provenance import provenance

    names = scenario_names(envs)
    try:
        get_profile(profile)
        settings = EvaluationSettings(count=configs, deterministic=deterministic, noise_seed=noise_seed,
                                      profile=profile, device=device)
    except ValueError as error:
        fail(str(error))
    jobs = check_run_options(backend, scheduler, jobs, device)
    out = stamped(out, "crossplay")
    check_out(out)
    teams = load_teams(population, names)
    others = sorted({m.checkpoint.meta["profile"] for ms in teams.values() for m in ms} - {profile})
    if others:
        typer.secho(f"note: some checkpoints were trained in the {', '.join(others)} world; evaluating in "
                    f"{profile}", err=True, fg=typer.colors.YELLOW)
    cells = plan(teams)
    started = time.perf_counter()
    counts = {"computed": 0, "cached": 0}
    with progress_bar() as bar:
        task = bar.add_task("cross-play cells", total=len(cells), note="")

        def on_cell(cell: object, computed: bool) -> None:
            counts["computed" if computed else "cached"] += 1
            bar.update(task, advance=1, note=f"{cell.scenario} ({counts['cached']} from cache)")

        try:
            episodes = crossplay(cells, settings, cache, jobs, backend, scheduler, force, on_cell)
        except KeyboardInterrupt:
            fail(f"interrupted: {sum(counts.values())} of {len(cells)} cells are finished and cached in {cache}; "
                 "run the same command again to continue")
        except ConnectionError as error:
            fail(str(error))
    out = writable_directory(out)
    matrix = matrix_table(episodes)
    write_csv(episodes, out / "episodes.csv")
    write_csv(matrix, out / "matrix.csv")
    write_json(provenance(names, settings=settings.as_dict(), cells=len(cells), **counts,
                          wall_time_s=round(time.perf_counter() - started, 3), cache=str(cache),
                          population=[{"checkpoint": m.label, "scenario": m.scenario, "sha256": m.sha256,
                                       "normal_algo": m.algorithm("normal"),
                                       "adversary_algo": m.algorithm("adversary")}
                                      for ms in teams.values() for m in ms]),
               out / "run.json")
    print_algorithm_table(algorithm_table(matrix), f"Cross-play: mean normal-team return over {configs} "
                                                   "configurations")
    typer.echo(f"{len(cells)} cells ({counts['cached']} from the cache) -> {out}")
    if report:
        make_report([out], out / "report")


def resolve_victims(victim: str, envs: str | None, population: list[Path] | None) -> list[object]:
    """The frozen teams: every checkpoint of the population whose normal team was trained with `victim`, or
    the checkpoint(s) at the path `victim`; one-line failures otherwise."""
    from agents.checkpoint import CheckpointError
    from agents.learner import ALGORITHMS
    from tournaments.population import PopulationError, load_population

    if victim in ALGORITHMS:
        names = scenario_names(envs or "all")
        teams = load_teams(population, names)
        chosen = {name: [m for m in members if m.algorithm("normal") == victim] for name, members in teams.items()}
        missing = [name for name, members in chosen.items() if not members]
        if missing:
            fail(f"the population has no checkpoint whose normal team is {victim} for {', '.join(missing)}; "
                 "choose --envs accordingly or add such checkpoints with --population")
        return [m for members in chosen.values() for m in members]
    if not Path(victim).exists():
        fail(f"unknown victim {victim!r}: give an algorithm ({', '.join(ALGORITHMS)}) or a checkpoint path")
    try:
        members = load_population([Path(victim)])
    except (PopulationError, CheckpointError) as error:
        fail(str(error))
    if not members:
        fail(f"no checkpoint found under {victim}")
    if envs is not None:
        names = scenario_names(envs)
        members = [m for m in members if m.scenario in names]
        if not members:
            fail(f"the victim {victim} has no checkpoint for {', '.join(names)}")
    return members


@app.command()
def disrupt(
    victim: Annotated[str, typer.Option("--victim", help="Whose normal team to freeze: an algorithm (every such "
                                                         "checkpoint of the population) or a checkpoint path.")],
    envs: Annotated[str | None, typer.Option("--envs", help="'all' or a comma-separated list (default: all, or "
                                                            "the victim checkpoint's scenario).")] = None,
    population: PopulationOption = None,
    seeds: Annotated[str, typer.Option(help="Comma-separated disruptor seeds.")] = "0",
    episodes: Annotated[int, typer.Option(help="Disruptor training episodes.")] = 20_000,
    eval_every: Annotated[int, typer.Option(help="Disruptor episodes between learning-curve points.")] = 1000,
    configs: Annotated[int, typer.Option(help="Fixed configurations behind each curve point (the final point "
                                              "always uses all 2500).")] = 2500,
    patience: Annotated[int, typer.Option(help="Stop once this many curve points bring no new low of the "
                                               "normal reward (beyond --tolerance); 0 trains for --episodes.")] = 0,
    tolerance: Annotated[float, typer.Option(help="Improvement in return units that counts as a new low.")] = 0.0,
    num_envs: Annotated[int, typer.Option(help="Parallel training worlds.")] = 100,
    deterministic: Annotated[bool, typer.Option(help="The victim acts with softmax(logits), not samples.")] = False,
    noise_seed: Annotated[int, typer.Option(help="Seed of the evaluation's Gumbel noise streams.")] = 0,
    lr_actor: Annotated[float, typer.Option(help="Adam learning rate of the disruptor's actor.")] = 1e-2,
    lr_critic: Annotated[float, typer.Option(help="Adam learning rate of its critic.")] = 1e-2,
    batch_size: Annotated[int, typer.Option(help="Minibatch size per update round.")] = 1024,
    buffer_size: Annotated[int, typer.Option(help="Replay capacity in transitions.")] = 1_000_000,
    learning_starts: Annotated[int, typer.Option(help="Transitions stored before the first update.")] = 25_600,
    jobs: JobsOption = None,
    backend: BackendOption = "loky",
    scheduler: SchedulerOption = None,
    out: Annotated[Path | None, typer.Option(help="Results folder (default runs/disrupt-<time>).")] = None,
    cache: CacheOption = Path("runs/cache"),
    force: ForceOption = False,
    profile: ProfileOption = "mpe2",
    device: DeviceOption = "cpu",
    report: ReportOption = True,
) -> None:
    """Freeze a victim's normal team and train disruptive DDPG adversaries on minus its reward (Figure 3).

    Writes curves.csv (the frozen team's reward every --eval-every episodes), final.csv (per run: before,
    after, gap), final_episodes.csv (per run and configuration), run.json and the disruptors as checkpoints.
    """
    import tempfile
    import threading
    import time
    from dataclasses import replace

    from agents.learner import Hyperparameters
    from arena.files import write_csv, write_json
    from arena.profiles import get_profile
    from tournaments.disruption import DisruptSettings, curves_table, disruptor_jobs, final_tables, write_disruptor
    from tournaments.provenance import provenance
    from tournaments.scheduling import ProgressFile, run_jobs

    seed_list = parse_ints(seeds, "--seeds")
    if min(seed_list) < 0:
        fail("--seeds must be zero or positive")
    try:
        get_profile(profile)
        hp = replace(Hyperparameters(), lr_actor=lr_actor, lr_critic=lr_critic, batch_size=batch_size,
                     buffer_size=buffer_size, learning_starts=learning_starts)
        settings = DisruptSettings(episodes=episodes, eval_every=eval_every, configs=configs, num_envs=num_envs,
                                   patience=patience, tolerance=tolerance, deterministic=deterministic,
                                   noise_seed=noise_seed, profile=profile, device=device, hp=hp)
    except ValueError as error:
        fail(str(error))
    jobs = check_run_options(backend, scheduler, jobs, device)
    out = stamped(out, "disrupt")
    check_out(out)
    victims = resolve_victims(victim, envs, population)
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="arena-progress-") as progress_dir, progress_bar() as bar:
        files: dict[tuple[str, str, int], ProgressFile] = {}
        tasks: dict[tuple[str, str, int], int] = {}

        def progress_for(job_id: tuple[str, str, int]) -> ProgressFile:
            files[job_id] = ProgressFile(Path(progress_dir) / f"{len(files)}.json")
            return files[job_id]

        jobs_list = disruptor_jobs(victims, seed_list, settings, cache, progress_for)
        by_label = {m.label: m for m in victims}
        by_id = {job.id: by_label[job.id[1]] for job in jobs_list}  # job ids are (scenario, label, seed)
        overall = bar.add_task("disruptor runs", total=len(jobs_list), note="")
        stop = threading.Event()

        def poll() -> None:  # workers write their progress files; this thread shows them
            while not stop.wait(0.5):
                for job_id, file in files.items():
                    update = file.read()
                    if update is None:
                        continue
                    if job_id not in tasks:
                        tasks[job_id] = bar.add_task(f"  {job_id[0]} {by_id[job_id].algorithm('normal')} "
                                                     f"seed {job_id[2]}", total=update["total"], note="")
                    bar.update(tasks[job_id], completed=update["episode"],
                               note=f"normal reward {update['normal_reward']:8.3f}")

        poller = threading.Thread(target=poll, daemon=True)
        poller.start()
        results, cached_runs = {}, 0
        try:
            for job_id, result, computed in run_jobs(jobs_list, jobs, backend, scheduler, force):
                results[job_id] = result
                cached_runs += not computed
                if job_id in tasks:
                    bar.update(tasks[job_id], completed=result["episodes"], visible=False)
                bar.update(overall, advance=1, note=f"last: {job_id[0]} seed {job_id[2]} -> "
                                                    f"{float(result['final']['normal_reward'].mean()):.3f}")
        except KeyboardInterrupt:
            fail(f"interrupted: {len(results)} of {len(jobs_list)} disruptor runs are finished and cached in "
                 f"{cache}; run the same command again to continue")
        except ConnectionError as error:
            fail(str(error))
        finally:
            stop.set()
    out = writable_directory(out)
    write_csv(curves_table(by_id, results), out / "curves.csv")
    summary, final_episodes = final_tables(by_id, results)
    write_csv(summary, out / "final.csv")
    write_csv(final_episodes, out / "final_episodes.csv")
    for job_id, result in results.items():
        member = by_id[job_id]
        write_disruptor(out / "disruptors" / job_id[0] / f"{member.algorithm('normal')}-{member.sha256[:12]}"
                        / f"seed-{job_id[2]}", result)
    write_json(provenance(sorted({m.scenario for m in victims}), settings=settings.as_dict(), runs=len(results),
                          cached=cached_runs, wall_time_s=round(time.perf_counter() - started, 3),
                          cache=str(cache), victims=[{"checkpoint": m.label, "scenario": m.scenario,
                                                      "sha256": m.sha256, "algo": m.algorithm("normal")}
                                                     for m in victims], seeds=seed_list),
               out / "run.json")
    print_disruption_table(summary)
    typer.echo(f"{len(results)} disruptor runs ({cached_runs} from the cache) -> {out}")
    if report:
        make_report([out], out / "report")


def print_disruption_table(summary: object) -> None:
    from rich.table import Table

    shown = Table(title="Frozen normal teams against disruptive adversaries (mean return)")
    for column in ("scenario", "victim", "victims", "runs", "before", "after", "gap"):
        shown.add_column(column, justify="left" if column in ("scenario", "victim") else "right")
    grouped = summary.groupby(["env", "victim_algo"], sort=False)
    for (env, algo), rows in grouped:
        shown.add_row(env, algo, str(rows.victim_sha256.nunique()), str(len(rows)),
                      f"{rows.initial_normal_reward.mean():.3f}", f"{rows.final_normal_reward.mean():.3f}",
                      f"{rows.gap.mean():.3f}")
    console().print(shown)


def print_algorithm_table(table: object, title: str) -> None:
    from rich.table import Table

    shown = Table(title=title)
    for column in ("scenario", "normal", "adversary", "normal return", "adversary return", "cells"):
        shown.add_column(column, justify="right" if "return" in column or column == "cells" else "left")
    for row in table.itertuples():
        shown.add_row(row.env, row.normal_algo, row.adversary_algo, f"{row.normal_reward:.3f}",
                      f"{row.adversary_reward:.3f}", str(row.cells))
    console().print(shown)


def make_report(runs: list[Path], out: Path) -> None:
    from results.loading import ReportError
    from results.report import write_report

    try:
        files = write_report(runs, out)
    except ReportError as error:
        fail(str(error))
    typer.echo(f"report: {len(files)} files -> {out / 'REPORT.md'}")


@app.command()
def report(
    runs: Annotated[list[Path], typer.Argument(help="Cross-play, disruption or training run directories (or "
                                                    "folders of them).")],
    out: Annotated[Path | None, typer.Option(help="Report folder (default: the first run's report/).")] = None,
) -> None:
    """Tables (CSV, Markdown, LaTeX), Figure-2/3 style plots (PNG, PDF) and REPORT.md from finished runs."""
    for run in runs:
        if not run.is_dir():
            fail(f"{run} does not exist" if not run.exists() else f"{run} is a file, not a run directory")
    make_report(runs, writable_directory(out if out is not None else runs[0] / "report"))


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
