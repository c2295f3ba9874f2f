"""The one collect-and-update loop of every training run: `arena train` and the disruptive adversaries.

A rollout trains the learner's agents of a scenario (all of them for `arena train`, the adversary side for a
disruptor) in `num_envs` parallel worlds on fresh draws. Agents not learned are frozen: they act from a team
(`agents.teams.ActingTeam`) and are neither stored in the replay nor updated. Transitions are counted one per world
and step, and update rounds follow `update_rounds_due`, so a run equals the paper's in data and in number of updates
whatever the number of worlds.

K runs train as one (`Rollout`): every run's learners in one stacked learner, every run's worlds in one env, one
update round for all, each run with its own seed streams, so that it equals the run trained alone.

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
from agents.replay import Batch, ReplayBuffer
from agents.teams import ActingTeam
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
    """The scenario as a learner of only `agents` sees it: their names, observation sizes and action spaces (which
    follow from whether each moves and speaks); the learner's updates then cost those agents only."""
    if tuple(agents) == spec.agents:
        return spec
    rows = [spec.agents.index(a) for a in agents]
    return replace(spec, agents=tuple(agents), normal_team=tuple(a for a in spec.normal_team if a in agents),
                   obs_dims=tuple(spec.obs_dims[i] for i in rows), speaks=tuple(spec.speaks[i] for i in rows),
                   bodies=replace(spec.bodies, movable=tuple(spec.bodies.movable[i] for i in rows)))


def own_rewards(env: BatchedEnv, rewards: Mapping[str, Tensor], agents: Sequence[str]) -> Tensor:
    return torch.stack([rewards[agent] for agent in agents], 1)


class Rollout:
    """The live objects of K training runs trained as one: the stacked learner of every run's learned agents,
    each run's frozen members, the replay, the worlds (every run's as one env), generators and counters.

    Runs share the scenario, the number of worlds and the schedule, so they step in lockstep; each keeps its own
    seed streams, algorithms and per-run hyper-parameters, so a run's numbers are those it gets alone. A run
    whose losses or actions turn non-finite is stopped (`diverged`): its rows keep computing, its actions are
    zeros to the env, and the others go on."""

    def __init__(self, spec: ScenarioSpec, algorithms: Sequence[Mapping[str, str]], hp: Sequence[Hyperparameters],
                 seeds: Sequence[int], num_envs: int, profile: str = "mpe2", device: str = "cpu",
                 compile: bool = False, frozen: Sequence[ActingTeam] | None = None,
                 deterministic_frozen: bool = False, objective: Objective | None = None) -> None:
        self.spec, self.num_envs, self.profile, self.device, self.compile = spec, num_envs, profile, device, compile
        self.runs = len(seeds)
        self.frozen, self.deterministic_frozen = list(frozen) if frozen is not None else None, deterministic_frozen
        learned = [agent for agent in spec.agents if agent in algorithms[0]]
        if any([agent for agent in spec.agents if agent in algos] != learned for algos in algorithms):
            raise ValueError(f"{spec.name}: every run of a batch must learn the same agents")
        for team in self.frozen or ():
            if sorted([*learned, *team.agents]) != sorted(spec.agents):
                raise ValueError(f"{spec.name}: learned {learned} and frozen {team.agents} agents must make up "
                                 f"{list(spec.agents)}")
        self.learned = learned
        self.objective = objective or (lambda env, rewards: own_rewards(env, rewards, learned))
        torch_device = torch.device(device)
        streams = [seed_streams(seed) for seed in seeds]
        self.act_generators = [torch.Generator(device=torch_device).manual_seed(s[1]) for s in streams]
        self.update_generators = [torch.Generator(device=torch_device).manual_seed(s[2]) for s in streams]
        self.env_seeds = [s[3] for s in streams]
        # weights are drawn on the CPU, then moved
        self.learner = Learner(learned_part(spec, learned), [dict(a) for a in algorithms], list(hp),
                               [torch.Generator().manual_seed(s[0]) for s in streams], device=torch_device,
                               compile=compile)
        self.replay = ReplayBuffer(hp[0].buffer_size, len(learned), self.learner.max_obs,
                                   self.learner.spec.action_width, device=torch_device, runs=self.runs)
        self.envs: dict[int, BatchedEnv] = {}
        self.episodes = self.transitions = self.update_rounds = 0
        self.diverged: dict[int, str] = {}  # run -> what happened

    def env(self, num_envs: int) -> BatchedEnv:
        """Every run's `num_envs` worlds as one env; run r's block drawn from its stream `env_seed_r + num_envs`
        (a smaller final batch continues the stream of the first)."""
        if num_envs not in self.envs:
            env = make(self.spec.name, num_envs * self.runs, profile=self.profile, device=self.device,
                       seed=[seed + num_envs for seed in self.env_seeds], compile=self.compile)
            if self.envs:  # a smaller final batch continues the same stream of world draws
                for generator, first in zip(env.generators, next(iter(self.envs.values())).generators, strict=True):
                    generator.set_state(first.get_state())
            self.envs[num_envs] = env
        return self.envs[num_envs]

    def act(self, obs: dict[str, Tensor], learner_obs: Tensor) -> tuple[dict[str, Tensor] | Tensor, Tensor]:
        """(the env's actions, the learners' actions (K, B, N, A)) for the env's observations and the learners'
        (K, B, N, max_obs)."""
        worlds = learner_obs.shape[1]
        frozen = None
        if self.frozen is not None:  # run r's frozen members draw from its acting stream first, as alone
            per_run = [team.act({agent: obs[agent][r * worlds:(r + 1) * worlds] for agent in team.agents},
                                self.act_generators[r], self.deterministic_frozen)
                       for r, team in enumerate(self.frozen)]
            env = self.env(worlds)
            box = env.discrete_actions  # agent i's discrete action k, as the env steps it: box[i, k]
            # each agent's own Box: its slice of the world action, or the first act_dims entries of its padded row
            seats = {agent: (env.agents.index(agent), env.action_slices[env.agents.index(agent)],
                             env.act_dims[agent]) for agent in per_run[0]}
            frozen = {agent: torch.cat([box[i, actions[agent]][:, part] if agent in team.discrete_agents
                                        else actions[agent][:, :width]
                                        for actions, team in zip(per_run, self.frozen, strict=True)])
                      for agent, (i, part, width) in seats.items()}
        actions = self.learner.act(learner_obs, self.act_generators)
        if self.diverged:
            actions[list(self.diverged)] = 0.0
        else:
            finite = torch.isfinite(actions).flatten(1).all(1)
            if not bool(finite.all()):
                for run in (~finite).nonzero().flatten().tolist():
                    self.stop(run, "non-finite actions")
                actions[list(self.diverged)] = 0.0
        stacked = actions.flatten(0, 1)  # (K * B, N, A), the env's worlds
        if frozen is None and not self.spec.mixed_widths:
            return stacked, actions
        widths = self.learner.spec.act_dims  # each learned agent's own Box: the first act_dims entries of its row
        own = {agent: row[:, :width] for agent, row, width in zip(self.learned, stacked.unbind(1), widths, strict=True)}
        return {**(frozen or {}), **own}, actions

    def stop(self, run: int, why: str) -> None:
        if run not in self.diverged:
            self.diverged[run] = f"diverged at episode {self.episodes}, update round {self.update_rounds} ({why})"

    def update(self) -> None:
        """One update round of every run; a run whose losses are not finite is stopped."""
        losses = self.learner.update(self.replay, self.update_generators)
        self.update_rounds += 1
        finite = torch.stack([torch.isfinite(loss).view(self.runs, -1).all(1) for loss in losses.values()])
        if not bool(finite.all()):
            for name, row in zip(losses, finite, strict=True):
                for run in (~row).nonzero().flatten().tolist():
                    self.stop(run, f"non-finite {name.replace('_', ' ')}")

    def run_batch(self, episodes: int) -> Tensor:
        """One episode in each of `episodes` worlds of every run, learning as transitions arrive; the learners'
        episode returns (K, B, N)."""
        hp = self.learner.hp
        env = self.env(episodes)
        obs = env.reset()
        learner_obs = self.learner.pad_observations(obs).unflatten(0, (self.runs, episodes))
        returns = torch.zeros(self.runs, episodes, len(self.learned), device=learner_obs.device)
        for _ in range(MAX_CYCLES):
            with torch.no_grad():
                env_actions, actions = self.act(obs, learner_obs)
            step = env.step(env_actions)
            next_obs = self.learner.pad_observations(step.obs).unflatten(0, (self.runs, episodes))
            rewards = self.objective(env, step.rewards).unflatten(0, (self.runs, episodes))
            self.replay.add(Batch(learner_obs, actions, rewards, next_obs))
            before, self.transitions = self.transitions, self.transitions + episodes
            for _ in range(update_rounds_due(before, self.transitions, hp)):
                self.update()
            returns += rewards
            obs, learner_obs = step.obs, next_obs
        self.episodes += episodes
        return returns
