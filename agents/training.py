"""Training runs: B parallel worlds on fresh draws, the paper's sample budget and update-to-data ratio.

`--episodes` counts episodes over all parallel worlds; transitions are counted one per world and step, and an
update round runs for every `update_every` transitions once `learning_starts` have been stored, so a run equals
the paper's in data and in number of updates whatever the number of worlds. A run writes, in its directory:
`curve.csv` (mean episode reward per agent every `log_every` episodes), intermediate checkpoints under
`intermediate/`, `training_state.safetensors` with `training_state.json` (critics, targets, optimisers, replay
buffer, random generators, counters), from which `resume` continues bit for bit, and, once the run is finished,
its checkpoint (`weights.safetensors`, `meta.json`). Every file appears whole or not at all, so a run killed at
any moment resumes from its last saved state. The collect-and-update loop and its seeding are `agents.rollout`'s,
shared with the disruptive adversaries.
"""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file
from torch import Tensor

from agents.algorithms import ALGORITHMS, check_algorithm
from agents.checkpoint import checkpoint_meta, save_tensors, write_checkpoint
from agents.errors import TrainingStateError
from agents.learner import Hyperparameters, unshared_field
from agents.replay import ReplayBuffer
from agents.rollout import Rollout
from arena.devices import check_compiler, check_device, device_setting, free_memory
from arena.envs import MAX_CYCLES
from arena.errors import ArenaError, SettingsError
from arena.files import OutputError, write_json, write_rows
from arena.locks import output_folder
from arena.profiles import get_profile, profile_setting
from arena.scenarios import get
from arena.settings import setting

__all__ = ["BatchError", "Diverged", "Progress", "Runs", "TrainConfig", "batch_problem", "saved_episodes", "train",
           "train_runs", "train_seeds", "untrained_checkpoint"]

STATE = "training_state.safetensors"
STATE_META = "training_state.json"
STATE_KEY = "training_state"  # the counters' key in the state file's safetensors metadata
CURVE = "curve.csv"


@dataclass(frozen=True)
class TrainConfig:
    """One training run besides its hyper-parameters; every field with a help text is an `arena train` flag."""

    scenario: str
    normal_algo: str = setting("maddpg", f"Algorithm of the normal team: {', '.join(ALGORITHMS)}.")
    adversary_algo: str = setting("maddpg", f"Algorithm of the adversary: {', '.join(ALGORITHMS)}; a cooperative "
                                            "scenario has none, and its whole team trains with the normal one.")
    seed: int = setting(0, "Random seed of a single run.")
    episodes: int = setting(60_000, "Episodes to train, counted over all parallel worlds.")
    num_envs: int = setting(100, "Parallel worlds; the data and update budget do not depend on it.")
    profile: str = profile_setting()
    device: str = device_setting()
    log_every: int = setting(1000, "Episodes per learning-curve row.")
    save_every: int = setting(10_000, "Episodes between intermediate checkpoints.")
    compile: bool = setting(False, "torch.compile the update round and the env step (speed: see the README); "
                                   "needs a C++ compiler on CPU. Results are as repeatable, but not bit-identical "
                                   "to an eager run.")
    hp: Hyperparameters = field(default_factory=Hyperparameters)

    def __post_init__(self) -> None:
        spec = get(self.scenario)
        object.__setattr__(self, "scenario", spec.name)
        get_profile(self.profile)
        check_device(self.device)
        if self.compile:
            check_compiler(self.device)
        for side in (self.normal_algo, self.adversary_algo):
            check_algorithm(side)
        for name in ("episodes", "num_envs", "log_every", "save_every"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise SettingsError(f"{name.replace('_', '-')} must be a positive integer, got {getattr(self, name)!r}")
        if self.seed < 0:
            raise SettingsError(f"seed must be zero or positive, got {self.seed}")

    def algorithms(self) -> dict[str, str]:
        spec = get(self.scenario)
        return {agent: self.normal_algo if spec.role(agent) == "normal" else self.adversary_algo
                for agent in spec.agents}

    def as_dict(self) -> dict[str, object]:
        return {"scenario": self.scenario, "normal_algo": self.normal_algo, "adversary_algo": self.adversary_algo,
                "seed": self.seed, "episodes": self.episodes, "num_envs": self.num_envs, "profile": self.profile,
                "device": self.device, "log_every": self.log_every, "save_every": self.save_every,
                "compile": self.compile, "hyperparameters": self.hp.as_dict()}


@dataclass
class Progress:
    episodes: int
    total: int
    transitions: int
    update_rounds: int
    env_steps_per_s: float
    team_rewards: dict[str, float]  # mean episode reward of the normal and adversary teams, recent episodes


class BatchError(ArenaError):
    """Runs that cannot train in one batch, or a batch that does not fit the device."""


class Diverged(RuntimeError):
    """Runs of a batch stopped for non-finite losses or actions; the others finished."""


def batch_problem(configs: Sequence[TrainConfig], names: Sequence[str]) -> str | None:
    """Why the runs cannot train as one batch (naming two of them), or None: they must share the scenario,
    world, device, schedule, network sizes and every hyper-parameter but the per-run ones (`PER_RUN`)."""
    first = configs[0].as_dict()
    for j, config in enumerate(configs[1:], 1):
        values = config.as_dict()
        for name in ("scenario", "profile", "device", "compile", "episodes", "num_envs", "log_every", "save_every"):
            if values[name] != first[name]:
                return (f"{names[0]} and {names[j]} cannot train in one batch: their {name.replace('_', '-')} "
                        f"differs ({first[name]} and {values[name]}); train them in separate commands")
        if (different := unshared_field([configs[0].hp, config.hp])) is not None:
            name = different[0]
            return (f"{names[0]} and {names[j]} cannot train in one batch: their {name.replace('_', '-')} differs "
                    f"({getattr(configs[0].hp, name)} and {getattr(config.hp, name)}); train them in separate "
                    "commands")
    return None


def batch_bytes(configs: Sequence[TrainConfig]) -> int:
    """The memory a batch's replays take once filled (the networks and optimisers are a rounding error)."""
    spec = get(configs[0].scenario)
    width = ReplayBuffer.row_bytes(spec.num_agents, max(spec.obs_dims), spec.action_width)
    return sum(min(c.hp.buffer_size, c.episodes * MAX_CYCLES) * width for c in configs)


def check_batch(configs: Sequence[TrainConfig], names: Sequence[str]) -> None:
    """BatchError, before anything is allocated, for runs that cannot share a batch or do not fit the device."""
    if (problem := batch_problem(configs, names)) is not None:
        raise BatchError(problem)
    needed, free = batch_bytes(configs), free_memory(configs[0].device)
    if needed > free:
        per_run = needed / len(configs)
        raise BatchError(f"{len(configs)} runs ({', '.join(names[:3])}{', ...' if len(configs) > 3 else ''}) need "
                         f"{needed / 2**30:.1f} GiB of replay on {configs[0].device} and {free / 2**30:.1f} GiB is "
                         f"free: train at most {max(1, int(free // per_run))} per process (--batch), or lower "
                         "--buffer-size")


class Runs(Rollout):
    """K `arena train` runs trained as one batch (`agents.rollout.Rollout`): each with its curve, files and
    resumable state."""

    def __init__(self, configs: Sequence[TrainConfig], names: Sequence[str] | None = None) -> None:
        names = list(names) if names is not None else [f"seed {c.seed}" for c in configs]
        check_batch(configs, names)
        first = configs[0]
        super().__init__(get(first.scenario), [c.algorithms() for c in configs], [c.hp for c in configs],
                         [c.seed for c in configs], first.num_envs, first.profile, first.device, first.compile)
        self.configs, self.names = list(configs), names
        self.wall_time = 0.0
        self.curves: list[list[dict[str, float]]] = [[] for _ in configs]

    def rows(self, run: int) -> slice:
        """Run `run`'s rows of the stacked networks."""
        n = len(self.learned)
        return slice(run * n, (run + 1) * n)

    def team_means(self, returns: Tensor) -> dict[str, float]:
        """Mean episode returns of the normal and adversary teams for one run's returns (B, N); a cooperative
        scenario has the normal team only."""
        means = returns.mean(0)
        return {side: float(means[[self.spec.agents.index(a) for a in team]].mean())
                for side, team in (("normal", self.spec.normal_team), ("adversary", self.spec.adversary_team))
                if team}

    def curve_row(self, returns: Tensor) -> dict[str, float]:
        row: dict[str, float] = {"episodes": self.episodes, "transitions": self.transitions,
                                 "update_rounds": self.update_rounds, "wall_time_s": round(self.wall_time, 3)}
        means = returns.mean(0)
        row.update({f"reward_{agent}": float(means[i]) for i, agent in enumerate(self.spec.agents)})
        # every curve has both team columns (`results.loading` reads them); no adversary is NaN, not a number
        row.update({"reward_normal_team": float("nan"), "reward_adversary_team": float("nan"),
                    **{f"reward_{side}_team": value for side, value in self.team_means(returns).items()}})
        return row

    # ---- persistence -----------------------------------------------------------------------------------------

    def actor_tensors(self, run: int) -> dict[str, Tensor]:
        return self.learner.actor_tensors(run)

    def meta(self, run: int) -> dict[str, object]:
        config = self.configs[run]
        training = {**config.as_dict(), "episodes_trained": self.episodes, "transitions": self.transitions,
                    "update_rounds": self.update_rounds}
        return checkpoint_meta(self.spec, config.profile, config.algorithms(), config.hp.hidden, config.hp.as_dict(),
                               {"training": training}, self.episodes, config.seed, self.wall_time)

    def training_tensors(self, run: int) -> dict[str, Tensor]:
        learner, rows = self.learner, self.rows(run)
        tensors = dict(self.replay.state(run))
        for prefix, module in (("actors", learner.actors), ("critics", learner.critics),
                               ("target_actors", learner.target_actors), ("target_critics", learner.target_critics)):
            tensors.update({f"{prefix}.{k}": v[rows] for k, v in module.state_dict().items()})
        for prefix, optimizer in (("actor_adam", learner.actor_optimizer), ("critic_adam", learner.critic_optimizer)):
            for index, state in learner.optimizer_state(optimizer, run).items():
                tensors.update({f"{prefix}.{index}.{k}": v for k, v in state.items()})
        tensors["rng.act_generator"] = self.act_generators[run].get_state()
        tensors["rng.update_generator"] = self.update_generators[run].get_state()
        for num_envs, env in self.envs.items():
            tensors[f"rng.env.{num_envs}"] = env.generators[run].get_state()
        return tensors

    def save_state(self, run: int, out: Path) -> None:
        """Run `run`'s resumable state, as one file: the tensors, and the counters in its metadata, so that no kill
        between two writes can pair tensors with other counters. training_state.json repeats the counters."""
        state = {"config": self.configs[run].as_dict(), "episodes": self.episodes, "transitions": self.transitions,
                 "update_rounds": self.update_rounds, "wall_time_s": self.wall_time, "cursor": self.replay.cursor,
                 "envs": sorted(self.envs)}
        save_tensors(out / STATE, self.training_tensors(run), {STATE_KEY: json.dumps(state)})
        write_json(state, out / STATE_META)

    def restore(self, outs: Sequence[Path]) -> None:
        """Every run from its saved state; the states must stand at the same counters (`train_runs` sees to it)."""
        saved = [read_state(out) for out in outs]
        for out, config, (state, _) in zip(outs, self.configs, saved, strict=True):
            if state["config"] != config.as_dict():
                raise TrainingStateError(f"{out}: the run there was started with other settings; resume it with the "
                                      "same flags or train into a new --out")
        state = saved[0][0]
        if any(other["episodes"] != state["episodes"] for other, _ in saved):
            raise TrainingStateError(f"{', '.join(map(str, outs))}: saved at different episodes; resume them apart")
        learner = self.learner
        for prefix, module in (("actors", learner.actors), ("critics", learner.critics),
                               ("target_actors", learner.target_actors), ("target_critics", learner.target_critics)):
            with torch.no_grad():  # in place: the runs' parameter views share the stacked memory
                for key, param in module.state_dict().items():
                    param.copy_(torch.cat([tensors[f"{prefix}.{key}"] for _, tensors in saved]))
        for prefix, optimizer in (("actor_adam", learner.actor_optimizer), ("critic_adam", learner.critic_optimizer)):
            states = []
            for _, tensors in saved:
                adam: dict[int, dict[str, Tensor]] = {}
                for key, value in tensors.items():
                    if key.startswith(prefix + "."):
                        _, index, name = key.split(".", 2)
                        adam.setdefault(int(index), {})[name] = value
                states.append(adam)
            learner.load_optimizer_states(optimizer, states)
        for run, (counters, tensors) in enumerate(saved):
            self.replay.load_state(tensors, counters["cursor"], run)
            self.act_generators[run].set_state(tensors["rng.act_generator"])
            self.update_generators[run].set_state(tensors["rng.update_generator"])
            for num_envs in counters["envs"]:
                self.env(num_envs).generators[run].set_state(tensors[f"rng.env.{num_envs}"])
        self.episodes, self.transitions = state["episodes"], state["transitions"]
        self.update_rounds, self.wall_time = state["update_rounds"], state["wall_time_s"]
        for run, out in enumerate(outs):
            if (out / CURVE).is_file():  # rows logged after the last save are dropped: those episodes run again
                with (out / CURVE).open() as handle:
                    rows = [{k: float(v) if any(c in v for c in ".einf") else int(v) for k, v in row.items()}
                            for row in csv.DictReader(handle)]
                self.curves[run] = [row for row in rows if row["episodes"] <= self.episodes]


def read_counters(out: Path) -> dict[str, Any]:
    """The counters of the training state in `out`, from the tensors' own file (training_state.json only for
    states written before they were kept there), without loading the tensors."""
    try:
        with safe_open(out / STATE, "pt") as handle:
            metadata = handle.metadata() or {}
        return dict(json.loads(metadata[STATE_KEY] if STATE_KEY in metadata else (out / STATE_META).read_text()))
    except (OSError, ValueError, TypeError, SafetensorError) as error:
        raise TrainingStateError(f"{out}: no resumable training state ({error})") from None


def read_state(out: Path) -> tuple[dict[str, Any], dict[str, Tensor]]:
    """The counters and tensors of the training state in `out`."""
    counters = read_counters(out)
    try:
        return counters, load_file(out / STATE)
    except (OSError, SafetensorError) as error:
        raise TrainingStateError(f"{out}: no resumable training state ({error})") from None


def saved_episodes(out: Path) -> int | None:
    """The episodes behind the resumable state in `out` (None if there is none): where `--resume` continues."""
    try:
        return int(read_counters(out)["episodes"])
    except (TrainingStateError, KeyError, TypeError, ValueError):
        return None


def untrained_checkpoint(directory: str | Path, scenario: str, normal_algo: str = "maddpg",
                         adversary_algo: str | None = None, seed: int = 0) -> Path:
    """A checkpoint of freshly initialised actors, written as a trained one would be: a random-policy baseline
    for populations, and the cheapest real checkpoint for tests and benchmarks."""
    config = TrainConfig(scenario, normal_algo=normal_algo, adversary_algo=adversary_algo or normal_algo,
                         seed=seed, episodes=1, hp=replace(Hyperparameters(), buffer_size=16))
    runs = Runs([config])
    write_checkpoint(Path(directory), runs.actor_tensors(0), runs.meta(0))
    return Path(directory)


def write_curve(out: Path, rows: list[dict[str, float]]) -> None:
    if rows:
        write_rows(rows, out / CURVE)


def train(config: TrainConfig, out: str | Path, resume: bool = False,
          progress: Callable[[Progress], None] | None = None) -> Path:
    """Train one seed into `out`; with `resume`, continue the run whose training state is there (or start it if
    `out` holds no run yet), so the same call finishes a run however often it was interrupted.

    Every `save_every` episodes an intermediate checkpoint and then the training state are saved; the run's own
    checkpoint is written once, when it finishes. Another process training into `out` is refused."""
    return train_runs([config], [Path(out)], resume, progress)[0]


def train_runs(configs: Sequence[TrainConfig], outs: Sequence[str | Path], resume: bool = False,
               progress: Callable[[Progress], None] | None = None) -> list[Path]:
    """Train every config into its own directory as one batch (`Runs`), each run as `train` would alone.

    On `resume`, runs saved at fewer episodes than others first catch up, as a smaller batch, so the whole batch
    continues in lockstep. A run that diverges stops alone; the others finish, then `Diverged` names it."""
    folders = [Path(out) for out in outs]
    if len(folders) != len(configs) or len(set(folders)) != len(folders):
        raise BatchError(f"a batch needs one distinct output folder per run, got {len(folders)} for {len(configs)}")
    names = [str(out) for out in folders]
    check_batch(configs, names)  # before any folder is locked or anything allocated
    with ExitStack() as stack:
        for out in folders:
            stack.enter_context(output_folder(out))
        saved = []
        for out in folders:
            if not resume and ((out / STATE_META).exists() or (out / "meta.json").exists()):
                raise OutputError(f"{out} already holds a run; pass --resume to continue it or choose another "
                                      "--out")
            holds = resume and ((out / STATE).exists() or (out / "meta.json").exists())
            saved.append((saved_episodes(out) or 0) if holds else None)
        counts = sorted({count or 0 for count in saved})
        diverged: dict[int, str] = {}
        for stage, until in enumerate([*counts[1:], configs[0].episodes]):
            members = [i for i, count in enumerate(saved) if (count or 0) <= counts[stage] and i not in diverged]
            if members:
                stopped = _train_batch([configs[i] for i in members], [folders[i] for i in members],
                                       [saved[i] is not None or stage > 0 for i in members], until, progress)
                diverged.update({members[run]: why for run, why in stopped.items()})
        if diverged:
            others = len(folders) - len(diverged)
            raise Diverged("; ".join(f"{folders[i]}: {why}" for i, why in sorted(diverged.items()))
                           + (f"; the other {others} finished" if others else ""))
    return folders


def _train_batch(configs: Sequence[TrainConfig], outs: Sequence[Path], restore: Sequence[bool], until: int,
                 progress: Callable[[Progress], None] | None) -> dict[int, str]:
    """Train a batch whose runs stand at the same count up to `until` episodes (the end, or where other runs of
    the batch were saved); the runs that diverged, and why."""
    runs = Runs(configs, [str(out) for out in outs])
    if any(restore):
        runs.restore(outs)
    config = configs[0]
    started = time.perf_counter() - runs.wall_time
    recent: list[Tensor] = []
    steps_window = (time.perf_counter(), runs.transitions)
    alive = list(range(len(configs)))
    while runs.episodes < until and alive:
        returns = runs.run_batch(min(config.num_envs, until - runs.episodes))
        alive = [run for run in alive if run not in runs.diverged]
        recent.append(returns)
        runs.wall_time = time.perf_counter() - started
        batch = returns.shape[1]
        if runs.episodes % config.log_every < batch or runs.episodes == config.episodes:
            window = torch.cat(recent, 1)[:, -config.log_every:]
            for run in alive:
                runs.curves[run].append(runs.curve_row(window[run]))
                write_curve(outs[run], runs.curves[run])
            recent = []
        if runs.episodes % config.save_every < batch and runs.episodes < config.episodes:
            for run in alive:  # the snapshot before the state, so a resumed run never skips a snapshot
                write_checkpoint(outs[run] / "intermediate" / f"episode-{runs.episodes:07d}",
                                 runs.actor_tensors(run), runs.meta(run))
                runs.save_state(run, outs[run])
        if progress is not None and alive:
            now = time.perf_counter()
            rate = (runs.transitions - steps_window[1]) / max(now - steps_window[0], 1e-9)
            steps_window = (now, runs.transitions)
            means = [runs.team_means(returns[run]) for run in alive]
            progress(Progress(runs.episodes, config.episodes, runs.transitions, runs.update_rounds, rate,
                              {side: sum(m[side] for m in means) / len(means) for side in means[0]}))
    for run in alive:
        runs.save_state(run, outs[run])
        if until == config.episodes:
            write_checkpoint(outs[run], runs.actor_tensors(run), runs.meta(run))
    return runs.diverged


def _train_in_process(configs: list[TrainConfig], outs: list[Path], resume: bool, threads: int) -> list[Path]:
    """A joblib job: a batch of seeds, in its own process, with its share of the cores."""
    torch.set_num_threads(threads)
    return train_runs(configs, outs, resume=resume)


def train_seeds(config: TrainConfig, seeds: Sequence[int], out: str | Path, jobs: int = 1,
                resume: bool = False, batch: int = 0) -> Iterator[Path]:
    """`config` once per seed, into `out/seed-<s>`: `batch` seeds at a time trained as one batch (0: the seeds
    split evenly over the jobs), `jobs` batches at a time in processes of their own; yields each run's directory
    as its batch finishes."""
    import math
    import os

    from joblib import delayed

    from arena.processes import local_processes

    if jobs < 1 or batch < 0:
        raise SettingsError(f"jobs must be at least 1 and batch zero or positive, got {jobs} and {batch}")
    if len(set(seeds)) != len(seeds):
        raise SettingsError(f"seeds must be distinct, got {list(seeds)}")
    size = batch or math.ceil(len(seeds) / jobs)
    groups = [list(seeds[i:i + size]) for i in range(0, len(seeds), size)]
    configs = [[replace(config, seed=seed) for seed in group] for group in groups]
    outs = [[Path(out) / f"seed-{seed}" for seed in group] for group in groups]
    for group_configs, group_outs in zip(configs, outs, strict=True):  # bad batches fail before any training
        check_batch(group_configs, [str(o) for o in group_outs])
    threads = max(1, (os.cpu_count() or 1) // min(jobs, len(groups)))
    tasks = [delayed(_train_in_process)(c, o, resume, threads) for c, o in zip(configs, outs, strict=True)]
    for paths in local_processes(jobs)(tasks):
        yield from paths
