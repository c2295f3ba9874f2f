"""Training runs: B parallel worlds on fresh draws, the paper's sample budget and update-to-data ratio.

`--episodes` counts episodes over all parallel worlds; transitions are counted one per world and step, and an
update round runs for every `update_every` transitions once `learning_starts` have been stored, so a run equals
the paper's in data and in number of updates whatever the number of worlds. A run writes, in its directory:
the checkpoint (`weights.safetensors`, `meta.json`), `curve.csv` (mean episode reward per agent every
`log_every` episodes), intermediate checkpoints under `intermediate/`, and `training_state.safetensors` with
`training_state.json` (critics, targets, optimisers, replay buffer, random generators), from which `resume`
continues bit for bit.
"""

from __future__ import annotations

import csv
import json
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import torch
from safetensors.torch import load_file
from torch import Tensor

import arena
from agents.checkpoint import CheckpointError, save_tensors, write_checkpoint
from agents.learner import ALGORITHMS, Hyperparameters, Learner
from agents.replay import Batch, ReplayBuffer
from arena.envs import MAX_CYCLES, BatchedEnv, make
from arena.files import write_json, write_rows
from arena.profiles import get_profile
from arena.scenarios import get

STATE = "training_state.safetensors"
STATE_META = "training_state.json"
CURVE = "curve.csv"


@dataclass(frozen=True)
class TrainConfig:
    scenario: str
    normal_algo: str = "maddpg"
    adversary_algo: str = "maddpg"
    seed: int = 0
    episodes: int = 60_000
    num_envs: int = 100
    profile: str = "mpe2"
    device: str = "cpu"
    log_every: int = 1000
    save_every: int = 10_000
    compile: bool = False  # torch.compile the update round and the env step
    hp: Hyperparameters = field(default_factory=Hyperparameters)

    def __post_init__(self) -> None:
        object.__setattr__(self, "scenario", get(self.scenario).name)
        get_profile(self.profile)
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


def update_rounds_due(before: int, after: int, hp: Hyperparameters) -> int:
    """Update rounds owed as the transition count goes from `before` to `after`: one at every multiple of
    `update_every` that is at least `learning_starts`. This is the released code's schedule (a round at every
    environment step t with t % 100 == 0 once 1024 * 25 transitions are stored) whatever the number of worlds
    adding transitions at once: a batched step that crosses `learning_starts` owes only the multiples above it."""
    first = max(before, hp.learning_starts - 1)  # multiples m with first < m <= after, i.e. m >= learning_starts
    return max(0, after // hp.update_every - first // hp.update_every)


class Run:
    """One training run's live objects: env, learner, replay, generators and counters."""

    def __init__(self, config: TrainConfig) -> None:
        self.config = config
        self.spec = get(config.scenario)
        hp = config.hp
        device = torch.device(config.device)
        seeds = torch.Generator().manual_seed(config.seed)
        # independent streams for initialisation, acting, updates and world draws, all from the one seed
        streams = [int(s) for s in torch.randint(2**62, (4,), generator=seeds)]
        init = torch.Generator().manual_seed(streams[0])  # weights are drawn on the CPU, then moved
        self.act_generator = torch.Generator(device=device).manual_seed(streams[1])
        self.update_generator = torch.Generator(device=device).manual_seed(streams[2])
        self.env_seed = streams[3]
        self.learner = Learner(self.spec, config.algorithms(), hp, init, device=device, compile=config.compile)
        self.replay = ReplayBuffer(hp.buffer_size, self.spec.num_agents, self.learner.max_obs, self.spec.act_dim,
                                   device=device)
        self.envs: dict[int, BatchedEnv] = {}
        self.episodes = self.transitions = self.update_rounds = 0
        self.wall_time = 0.0
        self.curve: list[dict[str, float]] = []

    def env(self, num_envs: int) -> BatchedEnv:
        if num_envs not in self.envs:
            env = make(self.spec.name, num_envs, profile=self.config.profile, device=self.config.device,
                       seed=self.env_seed + num_envs, compile=self.config.compile)
            if self.envs:  # a smaller final batch continues the same stream of world draws
                env.generator.set_state(next(iter(self.envs.values())).generator.get_state())
            self.envs[num_envs] = env
        return self.envs[num_envs]

    def run_batch(self) -> Tensor:
        """One episode in each of up to `num_envs` worlds, learning as transitions arrive; returns (B, N)."""
        hp = self.config.hp
        batch = min(self.config.num_envs, self.config.episodes - self.episodes)
        env = self.env(batch)
        obs = self.learner.pad_observations(env.reset())
        returns = torch.zeros(batch, self.spec.num_agents, device=obs.device)
        for _ in range(MAX_CYCLES):
            with torch.no_grad():
                actions = self.learner.act(obs, self.act_generator)
            step = env.step(actions)
            next_obs = self.learner.pad_observations(step.obs)
            rewards = torch.stack([step.rewards[agent] for agent in self.spec.agents], 1)
            self.replay.add(Batch(obs, actions, rewards, next_obs))
            before, self.transitions = self.transitions, self.transitions + batch
            for _ in range(update_rounds_due(before, self.transitions, hp)):
                self.learner.update(self.replay, self.update_generator)
                self.update_rounds += 1
            returns += rewards
            obs = next_obs
        self.episodes += batch
        return returns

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
        algorithms = self.config.algorithms()
        return {
            "scenario": self.spec.name,
            "profile": self.config.profile,
            "agents": [{"name": agent, "role": self.spec.role(agent), "algorithm": algorithms[agent],
                        "obs_dim": dim, "act_dim": self.spec.act_dim}
                       for agent, dim in zip(self.spec.agents, self.spec.obs_dims, strict=True)],
            "hidden": list(self.config.hp.hidden),
            "hyperparameters": self.config.hp.as_dict(),
            "training": {**self.config.as_dict(), "episodes_trained": self.episodes,
                         "transitions": self.transitions, "update_rounds": self.update_rounds},
            "episodes": self.episodes,
            "seed": self.config.seed,
            "arena_version": arena.__version__,
            "torch_version": torch.__version__,
            "machine": platform.platform(),
            "wall_time_s": round(self.wall_time, 3),
        }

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

    def save(self, out: Path) -> None:
        write_checkpoint(out, self.learner.actor_tensors(), self.meta())
        save_tensors(out / STATE, self.training_tensors())
        state = {"config": self.config.as_dict(), "episodes": self.episodes, "transitions": self.transitions,
                 "update_rounds": self.update_rounds, "wall_time_s": self.wall_time, "cursor": self.replay.cursor,
                 "envs": sorted(self.envs)}
        write_json(state, out / STATE_META)

    def restore(self, out: Path) -> None:
        try:
            state = json.loads((out / STATE_META).read_text())
            tensors = load_file(out / STATE)
        except (OSError, ValueError) as error:
            raise CheckpointError(f"{out}: no resumable training state ({error})") from None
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
    """Train one seed into `out`; with `resume`, continue the run whose training state is there."""
    out = Path(out)
    run = Run(config)
    if resume:
        run.restore(out)
    elif (out / STATE_META).exists() or (out / "meta.json").exists():
        raise CheckpointError(f"{out} already holds a run; pass --resume to continue it or choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter() - run.wall_time
    recent: list[Tensor] = []
    steps_window = (time.perf_counter(), run.transitions)
    while run.episodes < config.episodes:
        returns = run.run_batch()
        recent.append(returns)
        run.wall_time = time.perf_counter() - started
        if run.episodes % config.log_every < returns.shape[0] or run.episodes == config.episodes:
            run.curve.append(run.curve_row(torch.cat(recent)[-config.log_every:]))
            write_curve(out, run.curve)
            recent = []
        if run.episodes % config.save_every < returns.shape[0] and run.episodes < config.episodes:
            run.save(out)
            write_checkpoint(out / "intermediate" / f"episode-{run.episodes:07d}", run.learner.actor_tensors(),
                             run.meta())
        if progress is not None:
            now = time.perf_counter()
            rate = (run.transitions - steps_window[1]) / max(now - steps_window[0], 1e-9)
            steps_window = (now, run.transitions)
            progress(Progress(run.episodes, config.episodes, run.transitions, run.update_rounds, rate,
                              run.team_means(returns)))
    run.save(out)
    return out
