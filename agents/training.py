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
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file
from torch import Tensor

from agents.checkpoint import CheckpointError, checkpoint_meta, save_tensors, write_checkpoint
from agents.learner import ALGORITHMS, Hyperparameters
from agents.rollout import Rollout
from arena.devices import check_compiler, check_device, device_setting
from arena.files import write_json, write_rows
from arena.locks import output_folder
from arena.profiles import get_profile, profile_setting
from arena.scenarios import get
from arena.settings import setting

__all__ = ["Progress", "Run", "TrainConfig", "saved_episodes", "train", "train_seeds", "untrained_checkpoint"]

STATE = "training_state.safetensors"
STATE_META = "training_state.json"
STATE_KEY = "training_state"  # the counters' key in the state file's safetensors metadata
CURVE = "curve.csv"


@dataclass(frozen=True)
class TrainConfig:
    """One training run besides its hyper-parameters; every field with a help text is an `arena train` flag."""

    scenario: str
    normal_algo: str = setting("maddpg", f"Algorithm of the normal team: {', '.join(ALGORITHMS)}.")
    adversary_algo: str = setting("maddpg", f"Algorithm of the adversary: {', '.join(ALGORITHMS)}.")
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
        object.__setattr__(self, "scenario", get(self.scenario).name)
        get_profile(self.profile)
        check_device(self.device)
        if self.compile:
            check_compiler(self.device)
        for side in (self.normal_algo, self.adversary_algo):
            if side not in ALGORITHMS:
                raise ValueError(f"unknown algorithm {side!r}; choose from {', '.join(ALGORITHMS)}")
        for name in ("episodes", "num_envs", "log_every", "save_every"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise ValueError(f"{name.replace('_', '-')} must be a positive integer, got {getattr(self, name)!r}")
        if self.seed < 0:
            raise ValueError(f"seed must be zero or positive, got {self.seed}")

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


class Run(Rollout):
    """One `arena train` run: a rollout of every agent of the scenario, its curve, and resumable state."""

    def __init__(self, config: TrainConfig) -> None:
        super().__init__(get(config.scenario), config.algorithms(), config.hp, config.seed, config.num_envs,
                         config.profile, config.device, config.compile)
        self.config = config
        self.wall_time = 0.0
        self.curve: list[dict[str, float]] = []

    def team_means(self, returns: Tensor) -> dict[str, float]:
        means = returns.mean(0)
        return {side: float(means[[self.spec.agents.index(a) for a in team]].mean())
                for side, team in (("normal", self.spec.normal_team), ("adversary", self.spec.adversary_team))}

    def curve_row(self, returns: Tensor) -> dict[str, float]:
        row: dict[str, float] = {"episodes": self.episodes, "transitions": self.transitions,
                                 "update_rounds": self.update_rounds, "wall_time_s": round(self.wall_time, 3)}
        means = returns.mean(0)
        row.update({f"reward_{agent}": float(means[i]) for i, agent in enumerate(self.spec.agents)})
        row.update({f"reward_{side}_team": value for side, value in self.team_means(returns).items()})
        return row

    # ---- persistence -----------------------------------------------------------------------------------------

    def meta(self) -> dict[str, object]:
        training = {**self.config.as_dict(), "episodes_trained": self.episodes, "transitions": self.transitions,
                    "update_rounds": self.update_rounds}
        return checkpoint_meta(self.spec, self.config.profile, self.config.algorithms(), self.config.hp.hidden,
                               self.config.hp.as_dict(), {"training": training}, self.episodes, self.config.seed,
                               self.wall_time)

    def training_tensors(self) -> dict[str, Tensor]:
        learner = self.learner
        tensors = dict(self.replay.state())
        for prefix, module in (("actors", learner.actors), ("critics", learner.critics),
                               ("target_actors", learner.target_actors), ("target_critics", learner.target_critics)):
            tensors.update({f"{prefix}.{k}": v for k, v in module.state_dict().items()})
        for prefix, optimizer in (("actor_adam", learner.actor_optimizer), ("critic_adam", learner.critic_optimizer)):
            for index, state in optimizer.state_dict()["state"].items():
                tensors.update({f"{prefix}.{index}.{k}": v for k, v in state.items()})
        for name in ("act_generator", "update_generator"):
            tensors[f"rng.{name}"] = getattr(self, name).get_state()
        for num_envs, env in self.envs.items():
            tensors[f"rng.env.{num_envs}"] = env.generator.get_state()
        return tensors

    def save_state(self, out: Path) -> None:
        """The resumable state, as one file: the tensors, and the counters in its metadata, so that no kill between
        two writes can pair tensors with other counters. training_state.json repeats the counters for readers."""
        state = {"config": self.config.as_dict(), "episodes": self.episodes, "transitions": self.transitions,
                 "update_rounds": self.update_rounds, "wall_time_s": self.wall_time, "cursor": self.replay.cursor,
                 "envs": sorted(self.envs)}
        save_tensors(out / STATE, self.training_tensors(), {STATE_KEY: json.dumps(state)})
        write_json(state, out / STATE_META)

    def restore(self, out: Path) -> None:
        state, tensors = read_state(out)
        if state["config"] != self.config.as_dict():
            raise CheckpointError(f"{out}: the run there was started with other settings; resume it with the "
                                  "same flags or train into a new --out")
        learner = self.learner
        for prefix, module in (("actors", learner.actors), ("critics", learner.critics),
                               ("target_actors", learner.target_actors), ("target_critics", learner.target_critics)):
            module.load_state_dict({k[len(prefix) + 1:]: v for k, v in tensors.items() if k.startswith(prefix + ".")})
        for prefix, optimizer in (("actor_adam", learner.actor_optimizer), ("critic_adam", learner.critic_optimizer)):
            current = optimizer.state_dict()
            saved: dict[int, dict[str, Tensor]] = {}
            for key, value in tensors.items():
                if key.startswith(prefix + "."):
                    _, index, name = key.split(".", 2)
                    saved.setdefault(int(index), {})[name] = value
            optimizer.load_state_dict({"state": saved, "param_groups": current["param_groups"]})
        self.replay.load_state(tensors, state["cursor"])
        self.act_generator.set_state(tensors["rng.act_generator"])
        self.update_generator.set_state(tensors["rng.update_generator"])
        for num_envs in state["envs"]:
            self.env(num_envs).generator.set_state(tensors[f"rng.env.{num_envs}"])
        self.episodes, self.transitions = state["episodes"], state["transitions"]
        self.update_rounds, self.wall_time = state["update_rounds"], state["wall_time_s"]
        if (out / CURVE).is_file():  # rows logged after the last save are dropped: those episodes run again
            with (out / CURVE).open() as handle:
                rows = [{k: float(v) if any(c in v for c in ".einf") else int(v) for k, v in row.items()}
                        for row in csv.DictReader(handle)]
            self.curve = [row for row in rows if row["episodes"] <= self.episodes]


def read_counters(out: Path) -> dict[str, Any]:
    """The counters of the training state in `out`, from the tensors' own file (training_state.json only for
    states written before they were kept there), without loading the tensors."""
    try:
        with safe_open(out / STATE, "pt") as handle:
            metadata = handle.metadata() or {}
        return dict(json.loads(metadata[STATE_KEY] if STATE_KEY in metadata else (out / STATE_META).read_text()))
    except (OSError, ValueError, TypeError, SafetensorError) as error:
        raise CheckpointError(f"{out}: no resumable training state ({error})") from None


def read_state(out: Path) -> tuple[dict[str, Any], dict[str, Tensor]]:
    """The counters and tensors of the training state in `out`."""
    counters = read_counters(out)
    try:
        return counters, load_file(out / STATE)
    except (OSError, SafetensorError) as error:
        raise CheckpointError(f"{out}: no resumable training state ({error})") from None


def saved_episodes(out: Path) -> int | None:
    """The episodes behind the resumable state in `out` (None if there is none): where `--resume` continues."""
    try:
        return int(read_counters(out)["episodes"])
    except (CheckpointError, KeyError, TypeError, ValueError):
        return None


def untrained_checkpoint(directory: str | Path, scenario: str, normal_algo: str = "maddpg",
                         adversary_algo: str | None = None, seed: int = 0) -> Path:
    """A checkpoint of freshly initialised actors, written as a trained one would be: a random-policy baseline
    for populations, and the cheapest real checkpoint for tests and benchmarks."""
    config = TrainConfig(scenario, normal_algo=normal_algo, adversary_algo=adversary_algo or normal_algo,
                         seed=seed, episodes=1, hp=replace(Hyperparameters(), buffer_size=16))
    run = Run(config)
    write_checkpoint(Path(directory), run.learner.actor_tensors(), run.meta())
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
    out = Path(out)
    with output_folder(out):
        run = Run(config)
        if resume and ((out / STATE).exists() or (out / "meta.json").exists()):
            run.restore(out)
        elif (out / STATE_META).exists() or (out / "meta.json").exists():
            raise CheckpointError(f"{out} already holds a run; pass --resume to continue it or choose another --out")
        started = time.perf_counter() - run.wall_time
        recent: list[Tensor] = []
        steps_window = (time.perf_counter(), run.transitions)
        while run.episodes < config.episodes:
            returns = run.run_batch(min(config.num_envs, config.episodes - run.episodes))
            recent.append(returns)
            run.wall_time = time.perf_counter() - started
            if run.episodes % config.log_every < returns.shape[0] or run.episodes == config.episodes:
                run.curve.append(run.curve_row(torch.cat(recent)[-config.log_every:]))
                write_curve(out, run.curve)
                recent = []
            if run.episodes % config.save_every < returns.shape[0] and run.episodes < config.episodes:
                # the snapshot before the state, so a resumed run never skips a snapshot
                write_checkpoint(out / "intermediate" / f"episode-{run.episodes:07d}", run.learner.actor_tensors(),
                                 run.meta())
                run.save_state(out)
            if progress is not None:
                now = time.perf_counter()
                rate = (run.transitions - steps_window[1]) / max(now - steps_window[0], 1e-9)
                steps_window = (now, run.transitions)
                progress(Progress(run.episodes, config.episodes, run.transitions, run.update_rounds, rate,
                                  run.team_means(returns)))
        run.save_state(out)
        write_checkpoint(out, run.learner.actor_tensors(), run.meta())
    return out


def _train_in_process(config: TrainConfig, out: Path, resume: bool, threads: int) -> Path:
    """A joblib job: one seed, in its own process, with its share of the cores."""
    torch.set_num_threads(threads)
    return train(config, out, resume=resume)


def train_seeds(config: TrainConfig, seeds: Sequence[int], out: str | Path, jobs: int = 1,
                resume: bool = False) -> Iterator[Path]:
    """`config` once per seed, into `out/seed-<s>`, `jobs` seeds at a time in processes of their own; yields each
    run's directory as it finishes."""
    import os

    from joblib import Parallel, delayed

    if jobs < 1:
        raise ValueError(f"jobs must be at least 1, got {jobs}")
    threads = max(1, (os.cpu_count() or 1) // jobs)
    tasks = [delayed(_train_in_process)(replace(config, seed=seed), Path(out) / f"seed-{seed}", resume, threads)
             for seed in seeds]
    yield from Parallel(n_jobs=jobs, return_as="generator_unordered")(tasks)
