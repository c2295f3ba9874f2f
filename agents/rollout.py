"""The one collect-and-update loop of every training run: `arena train` and the disruptive adversaries.

A rollout trains the learner's agents of a scenario (all of them for `arena train`, the adversary side for a
disruptor) in `num_envs` parallel worlds on fresh draws. Agents not learned are frozen: they act from a
`TeamPolicy` and are neither stored in the replay nor updated. Transitions are counted one per world and step,
and update rounds follow `update_rounds_due`, so a run equals the paper's in data and in number of updates
whatever the number of worlds.

Seeding. One seed gives four independent streams: weight initialisation, acting (the learners' Gumbel noise, and
the frozen members' before it), update minibatches and world draws. The worlds of a batch of B are seeded with
`env_seed + B` (a smaller last batch continues the stream of the first): this is how `arena train` has always
seeded them, so its runs repeat bit for bit across this refactoring; disruptors, which used to seed with
`env_seed` alone, share it since, so their numbers changed once.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace

import torch
from torch import Tensor

from agents.learner import Hyperparameters, Learner
from agents.policy import TeamPolicy
from agents.replay import Batch, ReplayBuffer
from arena.envs import MAX_CYCLES, BatchedEnv, make
from arena.scenarios import ScenarioSpec

# the learners' rewards (B, K) from the env and its per-agent rewards; default: each learner's own
Objective = Callable[[BatchedEnv, Mapping[str, Tensor]], Tensor]


def update_rounds_due(before: int, after: int, hp: Hyperparameters) -> int:
    """Update rounds owed as the transition count goes from `before` to `after`: one at every multiple of
    `update_every` that is at least `learning_starts`. This is the released code's schedule (a round at every
    environment step t with t % 100 == 0 once 1024 * 25 transitions are stored) whatever the number of worlds
    adding transitions at once: a batched step that crosses `learning_starts` owes only the multiples above it."""
    first = max(before, hp.learning_starts - 1)  # multiples m with first < m <= after, i.e. m >= learning_starts
    return max(0, after // hp.update_every - first // hp.update_every)


def seed_streams(seed: int) -> list[int]:
    """Seeds of the initialisation, acting, update and world-draw streams, all from the one seed."""
    return [int(s) for s in torch.randint(2**62, (4,), generator=torch.Generator().manual_seed(seed))]


def learned_part(spec: ScenarioSpec, agents: Sequence[str]) -> ScenarioSpec:
    """The scenario as a learner of only `agents` sees it: their names and observation sizes; the learner's
    updates then cost those agents only."""
    if tuple(agents) == spec.agents:
        return spec
    return replace(spec, agents=tuple(agents), normal_team=tuple(a for a in spec.normal_team if a in agents),
                   obs_dims=tuple(spec.obs_dims[spec.agents.index(a)] for a in agents))


def own_rewards(env: BatchedEnv, rewards: Mapping[str, Tensor], agents: Sequence[str]) -> Tensor:
    return torch.stack([rewards[agent] for agent in agents], 1)


class Rollout:
    """One training run's live objects: the learner of `algorithms`' agents, frozen members, replay, worlds,
    generators and counters."""

    def __init__(self, spec: ScenarioSpec, algorithms: Mapping[str, str], hp: Hyperparameters, seed: int,
                 num_envs: int, profile: str = "mpe2", device: str = "cpu", compile: bool = False,
                 frozen: TeamPolicy | None = None, deterministic_frozen: bool = False,
                 objective: Objective | None = None) -> None:
        self.spec, self.num_envs, self.profile, self.device, self.compile = spec, num_envs, profile, device, compile
        self.frozen, self.deterministic_frozen = frozen, deterministic_frozen
        learned = [agent for agent in spec.agents if agent in algorithms]
        if frozen is not None and sorted([*learned, *frozen.agents]) != sorted(spec.agents):
            raise ValueError(f"{spec.name}: learned {learned} and frozen {frozen.agents} agents must make up "
                             f"{list(spec.agents)}")
        self.learned = learned
        self.objective = objective or (lambda env, rewards: own_rewards(env, rewards, learned))
        torch_device = torch.device(device)
        init, act, update, self.env_seed = seed_streams(seed)
        self.act_generator = torch.Generator(device=torch_device).manual_seed(act)
        self.update_generator = torch.Generator(device=torch_device).manual_seed(update)
        # weights are drawn on the CPU, then moved
        self.learner = Learner(learned_part(spec, learned), dict(algorithms), hp, torch.Generator().manual_seed(init),
                               device=torch_device, compile=compile)
        self.replay = ReplayBuffer(hp.buffer_size, len(learned), self.learner.max_obs, spec.act_dim,
                                   device=torch_device)
        self.envs: dict[int, BatchedEnv] = {}
        self.episodes = self.transitions = self.update_rounds = 0

    def env(self, num_envs: int) -> BatchedEnv:
        if num_envs not in self.envs:
            env = make(self.spec.name, num_envs, profile=self.profile, device=self.device,
                       seed=self.env_seed + num_envs, compile=self.compile)
            if self.envs:  # a smaller final batch continues the same stream of world draws
                env.generator.set_state(next(iter(self.envs.values())).generator.get_state())
            self.envs[num_envs] = env
        return self.envs[num_envs]

    def act(self, obs: dict[str, Tensor], learner_obs: Tensor) -> tuple[dict[str, Tensor] | Tensor, Tensor]:
        """(the env's actions, the learners' actions (B, K, A))."""
        frozen = (self.frozen.act(obs, self.act_generator, self.deterministic_frozen)
                  if self.frozen is not None else None)
        actions = self.learner.act(learner_obs, self.act_generator)
        if frozen is None:
            return actions, actions
        return {**frozen, **dict(zip(self.learned, actions.unbind(1), strict=True))}, actions

    def run_batch(self, episodes: int) -> Tensor:
        """One episode in each of `episodes` worlds, learning as transitions arrive; the learners' episode
        returns (B, K)."""
        hp = self.learner.hp
        env = self.env(episodes)
        obs = env.reset()
        learner_obs = self.learner.pad_observations(obs)
        returns = torch.zeros(episodes, len(self.learned), device=learner_obs.device)
        for _ in range(MAX_CYCLES):
            with torch.no_grad():
                env_actions, actions = self.act(obs, learner_obs)
            step = env.step(env_actions)
            next_obs = self.learner.pad_observations(step.obs)
            rewards = self.objective(env, step.rewards)
            self.replay.add(Batch(learner_obs, actions, rewards, next_obs))
            before, self.transitions = self.transitions, self.transitions + episodes
            for _ in range(update_rounds_due(before, self.transitions, hp)):
                self.learner.update(self.replay, self.update_generator)
                self.update_rounds += 1
            returns += rewards
            obs, learner_obs = step.obs, next_obs
        self.episodes += episodes
        return returns
