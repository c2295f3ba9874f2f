"""The traitor threat: one agent of the normal team turned against it.

A traitor is trained as a disruptor is (`tournaments.disruption`): a DDPG policy for one agent of a frozen normal
team, learning on minus its team's reward, while its teammates stay frozen and the opponents, the checkpoint's
own adversary, stay as they are; its learning curve is the team's return with the traitor in it, on the
cross-play's configurations and noise. Traitors are cached jobs (one per normal team, agent and seed), trained
in batches like disruptors. At strength s the traitor takes over its agent's action with probability s per step
(a fixed stream, so common random numbers hold), sampling with the Gumbel noise the agent would have used.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import torch
from torch import Tensor
from torch.nn import functional

from agents.checkpoint import Checkpoint, checkpoint_meta
from agents.ensemble import EnsembleMLP
from agents.rollout import Rollout
from agents.sampling import softmax
from agents.teams import Lineup, TeamPolicy
from arena.configs import load
from arena.scenarios import ScenarioSpec
from tournaments.caching import cached, code_version
from tournaments.disruption import DisruptSettings, LearnerTeam, train_frozen_runs, zero_sum
from tournaments.evaluation import EpisodeReturns, EvaluationSettings, evaluate
from tournaments.scheduling import Execution, Job, run_job_batches
from tournaments.seating import cooperative
from tournaments.threats import Episode, Threat, ThreatError, register, require_teammates

if TYPE_CHECKING:
    from tournaments.population import Member


class Traitors(Rollout):
    """K traitor runs as one batch: in run r, agent `agent` of victim r's normal team learns with DDPG on minus
    the team's reward, against victim r's other normal agents and its adversary, frozen."""

    def __init__(self, victims: Sequence[Checkpoint], agent: str, seeds: Sequence[int],
                 settings: DisruptSettings) -> None:
        spec = victims[0].spec
        teammates = [a for a in spec.normal_team if a != agent]
        device = settings.device
        self.mates = [TeamPolicy(v, "normal", device=device, only=teammates) for v in victims]
        self.opponents = [TeamPolicy(v, "adversary", device=device) for v in victims]
        super().__init__(spec, [{agent: "ddpg"}] * len(victims),
                         [replace(settings.hp, hidden=v.hidden) for v in victims], list(seeds), settings.num_envs,
                         settings.profile, device,
                         frozen=[Lineup(m, o) for m, o in zip(self.mates, self.opponents, strict=True)],
                         deterministic_frozen=settings.deterministic,
                         objective=lambda env, rewards: zero_sum(env, rewards, 1))
        self.agent, self.victim_checkpoints, self.seeds, self.settings = agent, list(victims), list(seeds), settings
        self.teams = [Lineup(mates, LearnerTeam(self.learner, run, spec.action_width))
                      for run, mates in enumerate(self.mates)]

    def evaluate(self, run: int, count: int) -> EpisodeReturns:
        return evaluate(self.spec.name, self.teams[run], self.opponents[run], self.settings.evaluation(count))

    def checkpoint_meta(self, run: int, wall_time: float) -> dict[str, Any]:
        victim = self.victim_checkpoints[run]
        algorithms = {a.name: a.algorithm for a in victim.agents} | {self.agent: "ddpg"}
        origin = {"traitor": {"victim_sha256": victim.sha256, "victim_checkpoint": str(victim.path),
                              "agent": self.agent, "settings": self.settings.as_dict()}}
        return checkpoint_meta(self.spec, self.settings.profile, algorithms, victim.hidden,
                               self.learner.hps[run].as_dict(), origin, self.episodes, self.seeds[run], wall_time)

    def actor_tensors(self, run: int) -> dict[str, Tensor]:
        """A complete checkpoint: the victim's actors, the traitor's in place of its agent's."""
        tensors = {name: t for name, t in self.victim_checkpoints[run].tensors.items()
                   if name.split(".")[1] != self.agent}
        return {**tensors, **self.learner.actor_tensors(run)}


def train_traitor(key: dict[str, Any], victim: Checkpoint) -> dict[str, Any]:
    """The cached job: one traitor, its learning curve, final evaluation and weights."""
    return train_traitor_batch([{"key": key, "victim": victim}])[0]


def train_traitor_batch(kwargs: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """`train_traitor` jobs of one scenario, agent and network size trained as one batch; their results."""
    keys = [k["key"] for k in kwargs]
    settings = DisruptSettings.from_dict(keys[0]["settings"])
    runs = Traitors([k["victim"] for k in kwargs], keys[0]["agent"], [key["seed"] for key in keys], settings)
    return train_frozen_runs(runs, settings, [None] * len(keys))


def traitor_key(victim: Member, agent: str, seed: int, settings: DisruptSettings) -> dict[str, Any]:
    return {"job": "traitor", "scenario": victim.scenario, "victim_sha256": victim.sha256, "agent": agent,
            "seed": seed, "configs_sha256": load(victim.scenario).sha256, "settings": settings.as_dict(),
            "code_version": code_version()}


def traitor_network(tensors: dict[str, np.ndarray], agent: str, hidden: Sequence[int], act_dim: int,
                    dtype: torch.dtype, device: torch.device) -> EnsembleMLP:
    weights = [torch.from_numpy(tensors[f"actor.{agent}.{layer}.weight"]) for layer in range(len(hidden) + 1)]
    network = EnsembleMLP(1, weights[0].shape[0], tuple(hidden), act_dim, dtype=dtype,
                          device=device).requires_grad_(False)
    for layer, weight in enumerate(weights):
        network.weights[layer][0] = weight.to(dtype)
        network.biases[layer][0, 0] = torch.from_numpy(tensors[f"actor.{agent}.{layer}.bias"]).to(dtype)
    return network


@register
@dataclass(frozen=True)
class Traitor(Threat):
    """`agent` of the normal team (or each in turn) replaced, with probability `strength` per step, by a traitor
    trained for `episodes` episodes from `seed` (see the module docstring)."""

    name = "traitor"
    meaning = "probability per step that the traitor, not the agent's own policy, chooses the agent's action"
    high = 1.0
    suite = (0.0, 0.25, 0.5, 0.75, 1.0)
    label_fields: ClassVar[tuple[str, ...]] = ("agent",)
    agent: str | None = None
    seed: int = 0
    episodes: int = DisruptSettings.episodes
    eval_every: int = DisruptSettings.eval_every
    configs: int = DisruptSettings.configs
    traitor_sha256: str | None = None  # of the trained traitor's weights, once prepared
    tensors: dict[str, np.ndarray] | None = field(default=None, repr=False, compare=False)
    hidden: tuple[int, ...] = field(default=(), repr=False)
    curve: dict[str, list[float]] | None = field(default=None, repr=False, compare=False)

    def check(self, spec: ScenarioSpec) -> None:
        if self.side != "normal":
            raise ThreatError(f"{self.name}: turns an agent of the normal team; --side adversary does not apply")
        if cooperative(spec):  # minus the team's reward against the frozen rest of it is exactly a disruptor
            raise ThreatError(f"{self.name} does not apply to {spec.name}: it is cooperative, so a member turned "
                              "against its team is `arena disrupt`'s disruptor, one per seat")
        require_teammates(self, spec, self.agent)

    def check_team(self, member: Member) -> None:
        if member.checkpoint.models:
            raise ThreatError(f"{self.name} does not apply to {member.label}: a traitor trains among stacked "
                              "weights, and its normal team runs as ONNX graphs in onnxruntime")

    def variants(self, spec: ScenarioSpec) -> list[Threat]:
        return [self] if self.agent is not None else [replace(self, agent=a) for a in self.agents(spec)]

    def training(self, settings: EvaluationSettings) -> DisruptSettings:
        return DisruptSettings(episodes=self.episodes, eval_every=self.eval_every, configs=self.configs,
                               deterministic=settings.deterministic, noise_seed=settings.noise_seed,
                               profile=settings.profile, device=settings.device)

    def prepare(self, members: Sequence[Member], settings: EvaluationSettings,
                execution: Execution) -> dict[str, Threat]:
        """Train (or load from the cache) the traitor of every team; each team's threat holds its traitor."""
        if self.agent is None:
            raise ThreatError(f"{self.name}: prepare its variants (one per agent)")
        training = self.training(settings)
        function = cached(train_traitor, execution.cache, ignore=["victim"])
        jobs = [Job(member.sha256, function, {"key": traitor_key(member, self.agent, self.seed, training),
                                              "victim": member.checkpoint}) for member in members]
        by_sha = {member.sha256: member for member in members}
        bound: dict[str, Threat] = {}
        for sha, result, _ in run_job_batches(jobs, execution, lambda job: tuple(job.kwargs["victim"].hidden),
                                              train_traitor_batch):
            tensors = {name: array for name, array in result["tensors"].items()
                       if name.startswith(f"actor.{self.agent}.")}
            bound[sha] = replace(self, traitor_sha256=sha_of(tensors), tensors=tensors,
                                 hidden=tuple(by_sha[sha].checkpoint.hidden), curve=result["curve"])
        return bound

    def act(self, actions: Tensor, episode: Episode) -> Tensor:
        if self.tensors is None or self.agent is None:
            raise ThreatError(f"{self.name}: evaluate the threat `prepare` made for each team")
        key = f"{self.label}:network"
        row = episode.spec.agents.index(self.agent)
        width = episode.spec.act_dims[row]  # the traitor's own Box, padded with zeros to the actions' width
        if key not in episode.memory:
            episode.memory[key] = traitor_network(self.tensors, self.agent, self.hidden, width, episode.dtype,
                                                  episode.device)
        logits = episode.memory[key](episode.obs[self.agent][None])[0]
        betrayal = softmax(logits if episode.noise is None else logits + episode.noise[row][..., :width])
        betrayal = functional.pad(betrayal, (0, actions.shape[-1] - width))
        takes_over = episode.draws("traitor", 1, "uniform")[row] < self.strength
        out = actions.clone()
        out[row] = torch.where(takes_over, betrayal, actions[row])
        return out


def sha_of(tensors: dict[str, np.ndarray]) -> str:
    """A hash of a traitor's weights, for the cache keys of the cells it plays in."""
    digest = hashlib.sha256()
    for name in sorted(tensors):
        digest.update(name.encode() + b"\0" + np.ascontiguousarray(tensors[name]).tobytes())
    return digest.hexdigest()


__all__ = ["Traitor", "Traitors", "train_traitor", "train_traitor_batch", "traitor_key"]
