"""Disruptive adversaries (section 5, Figure 3): a new adversary trained from scratch against a frozen normal team.

As the paper builds them: (1) the victim's normal agents are fixed; (2) the disruptor's reward is minus the
normal team's reward, so the game is zero-sum; (3) the disruptor learns with DDPG (a local critic
Q(o_adv, a_adv)), with the paper's training configuration unless told otherwise. The victim acts as in
evaluation, with Gumbel-softmax samples (softmax of its logits under `deterministic`).

The learning curve is the frozen team's mean return on the first `configs` fixed configurations, measured with
the cross-play evaluator (same noise streams, so every point is comparable with a cross-play cell) before any
training (episode 0) and every `eval_every` disruptor episodes; the final point uses all 2500.

Stopping: at `episodes`, or earlier by this convergence rule when `patience` > 0: stop at an evaluation point
once `patience` consecutive points have not brought the normal reward below its lowest value so far by more
than `tolerance` (return units). The disruptor is a minimiser, so "no new low" is what convergence means here.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import pandas as pd
import torch
from torch import Tensor

import arena
from agents.checkpoint import Checkpoint, write_checkpoint
from agents.learner import Hyperparameters, Learner
from agents.policy import TeamPolicy
from agents.replay import Batch, ReplayBuffer
from agents.training import update_rounds_due
from arena.configs import SET_SIZE, load
from arena.envs import MAX_CYCLES, BatchedEnv, make
from tournaments.caching import cached, code_version
from tournaments.evaluation import EpisodeReturns, EvaluationSettings, evaluate
from tournaments.population import Member
from tournaments.scheduling import Job

CURVE_COLUMNS = ["episode", "normal_reward", "adversary_reward", "configs", "update_rounds", "wall_time_s"]


@dataclass(frozen=True)
class DisruptSettings:
    episodes: int = 20_000
    eval_every: int = 1000
    configs: int = SET_SIZE  # fixed configurations behind every curve point
    num_envs: int = 100
    patience: int = 0  # 0: train for `episodes`; see the module docstring
    tolerance: float = 0.0
    deterministic: bool = False
    noise_seed: int = 0
    profile: str = "mpe2"
    device: str = "cpu"
    hp: Hyperparameters = field(default_factory=Hyperparameters)

    def __post_init__(self) -> None:
        for name in ("episodes", "eval_every", "num_envs"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name.replace('_', '-')} must be a positive integer, got {value!r}")
        if self.patience < 0 or self.tolerance < 0:
            raise ValueError("patience and tolerance must be zero or positive")
        self.evaluation(self.configs)  # validates configs, profile, device

    def evaluation(self, count: int) -> EvaluationSettings:
        return EvaluationSettings(count=count, deterministic=self.deterministic, noise_seed=self.noise_seed,
                                  profile=self.profile, device=self.device)

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "hp": self.hp.as_dict()}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> DisruptSettings:
        hp = dict(values["hp"])
        return cls(**{**values, "hp": Hyperparameters(**{**hp, "hidden": tuple(hp["hidden"])})})


class LearnerTeam:
    """The disruptor's live actors as an evaluator team."""

    def __init__(self, learner: Learner) -> None:
        self.learner = learner
        self.agents = list(learner.spec.agents)

    def logits(self, obs: dict[str, Tensor]) -> Tensor:
        return self.learner.actors(self.learner.pad_observations(obs).transpose(0, 1))


class Disruptor:
    """One disruptor run: the frozen victim, the DDPG learner of the adversary side, its replay and worlds."""

    def __init__(self, victim: Checkpoint, seed: int, settings: DisruptSettings) -> None:
        spec = victim.spec
        self.spec, self.victim_checkpoint, self.seed, self.settings = spec, victim, seed, settings
        device = torch.device(settings.device)
        adversaries = spec.adversary_team
        # the learner sees only the adversary side, so its updates cost one DDPG agent, not the whole scenario
        own = replace(spec, agents=adversaries, normal_team=(),
                      obs_dims=tuple(spec.obs_dims[spec.agents.index(a)] for a in adversaries))
        hp = replace(settings.hp, hidden=victim.hidden)  # one network size per checkpoint
        streams = [int(s) for s in torch.randint(2**62, (4,), generator=torch.Generator().manual_seed(seed))]
        self.act_generator = torch.Generator(device=device).manual_seed(streams[1])
        self.update_generator = torch.Generator(device=device).manual_seed(streams[2])
        self.env_seed = streams[3]
        self.learner = Learner(own, dict.fromkeys(adversaries, "ddpg"), hp, torch.Generator().manual_seed(streams[0]),
                               device=device)
        self.replay = ReplayBuffer(hp.buffer_size, len(adversaries), self.learner.max_obs, spec.act_dim,
                                   device=device)
        self.victim = TeamPolicy(victim, "normal", device=device)
        self.team = LearnerTeam(self.learner)
        self.envs: dict[int, BatchedEnv] = {}
        self.episodes = self.transitions = self.update_rounds = 0

    def env(self, num_envs: int) -> BatchedEnv:
        if num_envs not in self.envs:
            env = make(self.spec.name, num_envs, profile=self.settings.profile, device=self.settings.device,
                       seed=self.env_seed)
            if self.envs:  # a smaller last batch continues the same stream of world draws
                env.generator.set_state(next(iter(self.envs.values())).generator.get_state())
            self.envs[num_envs] = env
        return self.envs[num_envs]

    def run_batch(self, episodes: int) -> None:
        """One episode in each of `episodes` fresh worlds, the disruptor learning as transitions arrive."""
        hp, learner = self.learner.hp, self.learner
        env = self.env(episodes)
        obs = env.reset()
        own = learner.pad_observations(obs)
        adversaries = learner.spec.agents
        for _ in range(MAX_CYCLES):
            with torch.no_grad():
                actions = self.victim.act(obs, self.act_generator, self.settings.deterministic)
                own_actions = learner.act(own, self.act_generator)
            actions.update(zip(adversaries, own_actions.unbind(1), strict=True))
            step = env.step(actions)
            reward = -env.team_reward(step.rewards)  # zero-sum: minus the normal team's reward
            next_own = learner.pad_observations(step.obs)
            self.replay.add(Batch(own, own_actions, reward[:, None].expand(-1, len(adversaries)), next_own))
            before, self.transitions = self.transitions, self.transitions + episodes
            for _ in range(update_rounds_due(before, self.transitions, hp)):
                learner.update(self.replay, self.update_generator)
                self.update_rounds += 1
            obs, own = step.obs, next_own
        self.episodes += episodes

    def evaluate(self, count: int) -> EpisodeReturns:
        return evaluate(self.spec.name, self.victim, self.team, self.settings.evaluation(count))

    def checkpoint_meta(self, wall_time: float) -> dict[str, Any]:
        victim = self.victim_checkpoint
        algorithms = {agent.name: agent.algorithm for agent in victim.agents}
        algorithms.update(dict.fromkeys(self.spec.adversary_team, "ddpg"))
        return {
            "scenario": self.spec.name,
            "profile": self.settings.profile,
            "agents": [{"name": a.name, "role": a.role, "algorithm": algorithms[a.name], "obs_dim": a.obs_dim,
                        "act_dim": a.act_dim} for a in victim.agents],
            "hidden": list(victim.hidden),
            "hyperparameters": self.learner.hp.as_dict(),
            "disruptor": {"victim_sha256": victim.sha256, "victim_checkpoint": str(victim.path),
                          "victim_algo": victim.algorithm("normal"), "settings": self.settings.as_dict()},
            "episodes": self.episodes,
            "seed": self.seed,
            "arena_version": arena.__version__,
            "torch_version": torch.__version__,
            "wall_time_s": round(wall_time, 3),
        }

    def actor_tensors(self) -> dict[str, Tensor]:
        """A complete checkpoint: the victim's normal actors as they were and the disruptor's actors."""
        tensors = {name: tensor for name, tensor in self.victim_checkpoint.tensors.items()
                   if name.split(".")[1] in self.spec.normal_team}
        return {**tensors, **self.learner.actor_tensors()}


def converged(points: list[float], patience: int, tolerance: float) -> bool:
    """The convergence rule of the module docstring, on the normal rewards of the curve so far."""
    if patience < 1 or len(points) <= patience:
        return False
    best_before = min(points[:-patience])
    return min(points[-patience:]) >= best_before - tolerance


def train_disruptor(key: dict[str, Any], victim: Checkpoint,
                    progress: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """The cached job: one disruptor run against `victim`, its learning curve, final evaluation and weights."""
    settings = DisruptSettings.from_dict(key["settings"])
    run = Disruptor(victim, key["seed"], settings)
    started = time.perf_counter()
    curve: dict[str, list[float]] = {column: [] for column in CURVE_COLUMNS}

    def record(returns: EpisodeReturns) -> None:
        row = {"episode": run.episodes, "normal_reward": float(returns.normal.mean()),
               "adversary_reward": float(returns.adversary.mean()), "configs": len(returns.config),
               "update_rounds": run.update_rounds, "wall_time_s": round(time.perf_counter() - started, 3)}
        for column in CURVE_COLUMNS:
            curve[column].append(row[column])
        report_progress()

    def report_progress() -> None:  # the episodes so far and the latest curve point
        if progress is not None:
            progress({"episode": run.episodes, "total": settings.episodes,
                      "normal_reward": curve["normal_reward"][-1]})

    record(run.evaluate(settings.configs))  # episode 0: the victim against an untrained disruptor
    stopped_early = False
    while True:
        next_point = min((run.episodes // settings.eval_every + 1) * settings.eval_every, settings.episodes)
        while run.episodes < next_point:
            run.run_batch(min(settings.num_envs, next_point - run.episodes))
            report_progress()
        done = run.episodes >= settings.episodes
        returns = run.evaluate(settings.configs)
        if not done and converged([*curve["normal_reward"], float(returns.normal.mean())], settings.patience,
                                  settings.tolerance):
            stopped_early = done = True
        if done:
            if len(returns.config) < SET_SIZE:  # the final point always uses every configuration
                returns = run.evaluate(SET_SIZE)
            record(returns)
            break
        record(returns)
    wall_time = time.perf_counter() - started
    return {
        "curve": curve,
        "final": {"config": returns.config, "normal_reward": returns.normal, "adversary_reward": returns.adversary},
        "episodes": run.episodes,
        "converged": stopped_early,
        "update_rounds": run.update_rounds,
        "wall_time_s": wall_time,
        "tensors": {name: tensor.cpu().numpy() for name, tensor in run.actor_tensors().items()},
        "meta": run.checkpoint_meta(wall_time),
    }


# ---- runs over a population -------------------------------------------------------------------------------


def run_key(victim: Member, seed: int, settings: DisruptSettings) -> dict[str, Any]:
    """What determines a disruptor run, and so its cache entry."""
    return {"job": "disruptor", "scenario": victim.scenario, "victim_sha256": victim.sha256, "seed": seed,
            "configs_sha256": load(victim.scenario).sha256, "settings": settings.as_dict(),
            "code_version": code_version()}


def disruptor_jobs(victims: list[Member], seeds: list[int], settings: DisruptSettings, cache: str | Path,
                   progress: Callable[[tuple[str, str, int]], Any] | None = None) -> list[Job]:
    """One job per victim and disruptor seed; `progress(job id)` gives each job its progress callback."""
    function = cached(train_disruptor, cache, ignore=["victim", "progress"])
    jobs = []
    for victim in victims:
        for seed in seeds:
            job_id = (victim.scenario, victim.label, seed)
            jobs.append(Job(job_id, function, {"key": run_key(victim, seed, settings),
                                               "victim": victim.checkpoint,
                                               "progress": progress(job_id) if progress else None}))
    return jobs


def curves_table(victims: dict[tuple[str, str, int], Member], results: dict[tuple[str, str, int], Any]
                 ) -> pd.DataFrame:
    frames = []
    for job_id, result in results.items():
        victim = victims[job_id]
        frame = pd.DataFrame(result["curve"])
        frame.insert(0, "env", victim.scenario)
        frame.insert(1, "victim_checkpoint", victim.label)
        frame.insert(2, "victim_algo", victim.algorithm("normal"))
        frame.insert(3, "disruptor_seed", job_id[2])
        frame.insert(4, "victim_sha256", victim.sha256)
        frames.append(frame)
    return pd.concat(frames, ignore_index=True)


def final_tables(victims: dict[tuple[str, str, int], Member], results: dict[tuple[str, str, int], Any]
                 ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(one row per run: the normal reward before and after disruption and the gap; one row per run and
    final configuration)."""
    summary, episodes = [], []
    for job_id, result in results.items():
        victim = victims[job_id]
        ids = {"env": victim.scenario, "victim_checkpoint": victim.label, "victim_algo": victim.algorithm("normal"),
               "disruptor_seed": job_id[2]}
        curve, final = result["curve"], result["final"]
        summary.append({**ids, "victim_sha256": victim.sha256, "episodes": result["episodes"],
                        "converged_early": result["converged"], "initial_normal_reward": curve["normal_reward"][0],
                        "final_normal_reward": float(final["normal_reward"].mean()),
                        "gap": curve["normal_reward"][0] - float(final["normal_reward"].mean()),
                        "final_configs": len(final["config"]), "wall_time_s": round(result["wall_time_s"], 3)})
        episodes.append(pd.DataFrame({**ids, "config": final["config"], "normal_reward": final["normal_reward"],
                                      "adversary_reward": final["adversary_reward"]}))
    return pd.DataFrame(summary), pd.concat(episodes, ignore_index=True)


def write_disruptor(directory: Path, result: dict[str, Any]) -> None:
    write_checkpoint(directory, {name: torch.from_numpy(array) for name, array in result["tensors"].items()},
                     result["meta"])
