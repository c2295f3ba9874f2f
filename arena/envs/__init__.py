"""Batched particle worlds: B environments of one scenario stepped at once, in torch.

>>> env = make("predator-prey", num_envs=64, dtype=torch.float64)
>>> obs = env.reset(load("predator-prey")[:64])
>>> obs, rewards, terminated, truncated = env.step(actions)

Semantics are mpe2 1.1.x (profile ``mpe2``) or the 2018 MPE (profile ``mpe-2018``), with mpe2's constructor
parameters: ``max_cycles`` (25), ``continuous_actions`` (here True, the paper's; False takes Discrete actions,
integer tensors of shape (B,), which mpe2 maps to one-hot movements and messages) and the scenario's parameters
(``num_good``, ``num_adversaries``, ``num_obstacles`` in predator-prey, ``N`` in physical deception, ...). Each agent
has its own action space, mpe2's (`act_dims`, `action_counts`): 5 movement entries if it moves, then its message
if it speaks; Discrete(moves x messages). Episodes
all last `max_cycles` steps and end by truncation, so the whole batch resets together; stepping an ended batch
is an error.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
import torch
from torch import Tensor

from arena.physics import MOVES, Dynamics, Physics
from arena.profiles import Profile, get_profile
from arena.scenarios import RULES, ScenarioSpec, WorldState, canonical_name, parameters, spec_with

if TYPE_CHECKING:
    from arena.configs import ConfigSet
    from arena.envs.pettingzoo_view import PettingZooView

MAX_CYCLES = 25
# the 2018 world reads a Box action's movement with the opposite sign (arena.profiles), so there discrete action k
# is the one-hot whose movement is mpe2's k: 1 -x, 2 +x, 3 -y, 4 +y (as the 2018 MPE's discrete_action_input)
MOVES_2018 = (0, 2, 1, 4, 3)


class Step(NamedTuple):
    obs: dict[str, Tensor]  # agent -> (B, obs_dim)
    rewards: dict[str, Tensor]  # agent -> (B,)
    terminated: Tensor  # (B,) bool; the particle worlds never terminate
    truncated: Tensor  # (B,) bool; True on the last step of the episode


class BatchedEnv:
    """`num_envs` worlds of one scenario.

    The API is batch-first: observations (B, obs_dim), rewards (B,) and actions (B, act_dims[agent]) per agent. The
    state (`env.state`, a `WorldState`) is stored entity-major and batch-last, (N, 2, B), which is what vectorises.
    Every agent's action, continuous or discrete, is laid out as its row of one world action (N, width, B): the 5
    movement entries where any agent moves, then the dim_c message entries. An agent's Box fills one contiguous
    slice of its row and the rest stays 0, which mpe2 reads as no force (an agent that does not move) and a zero
    message (a silent one).
    """

    def __init__(self, scenario: str, num_envs: int, profile: str | Profile = "mpe2",
                 dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu",
                 seed: int | Sequence[int] | None = None, max_cycles: int = MAX_CYCLES, compile: bool = False,
                 continuous_actions: bool = True, parameters: Mapping[str, float] | None = None,
                 dynamics: Dynamics | None = None) -> None:
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        seeds = [seed] if seed is None or isinstance(seed, int) else list(seed)
        if not seeds or num_envs % len(seeds):
            raise ValueError(f"{len(seeds)} world streams cannot split {num_envs} worlds evenly")
        if dtype not in (torch.float32, torch.float64):
            raise ValueError(f"dtype must be torch.float32 or torch.float64, got {dtype}")
        if not isinstance(max_cycles, int) or max_cycles < 1:
            raise ValueError(f"max_cycles must be a positive integer, got {max_cycles!r}")
        if not isinstance(continuous_actions, bool):
            raise ValueError(f"continuous_actions must be True or False, got {continuous_actions!r}")
        self.spec: ScenarioSpec = spec_with(scenario, parameters or {})
        self.profile = get_profile(profile)
        self.num_envs = num_envs
        self.dtype = dtype
        self.device = torch.device(device)
        self.max_cycles = max_cycles
        self.rules = RULES[self.spec.name](self.spec, self.profile, dtype, self.device)
        self.continuous_actions = continuous_actions
        self._lay_out_actions()
        self.shared_reward = self.spec.collaborative and self.profile.shared_collaborative_reward
        self.physics = Physics(self.spec.bodies, self.profile, dtype, self.device, blocks=len(seeds),
                               dynamics=dynamics)
        # unseeded envs take their seed from torch's global generator, so torch.manual_seed makes them repeatable.
        # Several seeds split the worlds into equal blocks, block r drawn from stream r: K runs' worlds as one env,
        # each run's draws what they would be in an env of its own
        self.generators = [torch.Generator(device=self.device).manual_seed(
            s if s is not None else int(torch.randint(2**62, (1,)).item())) for s in seeds]
        self.agents: list[str] = list(self.spec.agents)
        self.obs_dims: dict[str, int] = dict(zip(self.agents, self.spec.obs_dims, strict=True))
        self.act_dims: dict[str, int] = dict(zip(self.agents, self.spec.act_dims, strict=True))  # Box widths
        self.action_counts: dict[str, int] = dict(zip(self.agents, self.spec.action_counts, strict=True))  # Discrete
        self.normal_team: list[str] = list(self.spec.normal_team)
        self.adversary_team: list[str] = list(self.spec.adversary_team)
        self.state: WorldState | None = None
        self.t = 0
        # torch.compile fuses the whole step into a few vectorised loops (the README's speed table) at the price of
        # a one-off compilation (cached on disk); the eager path is the same function.
        self._transition = self.transition
        if compile:
            # every scenario, dtype, profile and batch size specialises the one `transition` function
            torch._dynamo.config.recompile_limit = max(torch._dynamo.config.recompile_limit, 64)
            self._transition = torch.compile(self.transition, fullgraph=True)

    def _lay_out_actions(self) -> None:
        """Where each agent's action goes in the world action: its Box's slice of the row, and a table whose row k
        (agent, k) is the world action mpe2's _set_action makes of discrete action k (move k % 5, message k // 5 for
        an agent that moves and speaks)."""
        spec = self.spec
        self.world_width = MOVES * any(spec.bodies.movable) + spec.dim_c
        message = self.world_width - spec.dim_c  # the first message entry
        self.action_slices = [slice(start, start + width) for start, width in
                              zip((0 if moves else message for moves in spec.bodies.movable), spec.act_dims,
                                  strict=True)]
        # the 2018 world reads a Box movement with the opposite sign, so there move k is the one-hot of MOVES_2018[k]
        moves_to = MOVES_2018 if self.profile.action_sign < 0 else range(MOVES)
        table = torch.zeros(spec.num_agents, max(spec.action_counts), self.world_width, dtype=self.dtype)
        for i, (moves, speaks, count) in enumerate(zip(spec.bodies.movable, spec.speaks, spec.action_counts,
                                                       strict=True)):
            for k in range(count):
                if moves:
                    table[i, k, moves_to[k % MOVES]] = 1.0
                if speaks:
                    table[i, k, message + (k // MOVES if moves else k)] = 1.0
        self.discrete_actions = table.to(self.device)
        self.agent_rows = torch.arange(spec.num_agents, device=self.device)[:, None]
        self.highest_actions = torch.tensor(spec.action_counts, device=self.device)[:, None] - 1
        # stacked Box actions (B, N, width) need one width, which fills every agent's whole row
        self.stackable = set(spec.act_dims) == {self.world_width}

    @property
    def generator(self) -> torch.Generator:
        """The stream of fresh draws of an env with one stream."""
        if len(self.generators) != 1:
            raise ValueError(f"this env draws its worlds from {len(self.generators)} streams; use env.generators")
        return self.generators[0]

    @property
    def name(self) -> str:
        return self.spec.name

    def __repr__(self) -> str:
        sizes = "".join(f", {key}={value}" for key, value in self.spec.sizes)
        if self.spec.local_ratio is not None:
            sizes += f", local_ratio={self.spec.local_ratio}"
        return (f"BatchedEnv({self.name!r}, num_envs={self.num_envs}, profile={self.profile.name!r}, "
                f"dtype={self.dtype}, device={self.device}, continuous_actions={self.continuous_actions}{sizes})")

    # ---- reset ---------------------------------------------------------------------------------------------

    def reset(self, configs: ConfigSet | None = None) -> dict[str, Tensor]:
        """Start a new episode in every world, from the given configurations or from fresh draws.

        `configs` must hold exactly `num_envs` configurations of this scenario (e.g. ``load(name)[idx]``).
        Without it, configurations are drawn from mpe2's reset distribution with this env's torch generator,
        so training never touches the fixed evaluation sets.
        """
        if configs is None:
            self.state = self.sample_state(self.num_envs)
        else:
            self.state = self.state_from_configs(configs)
        self.t = 0
        return dict(zip(self.agents, self.observe(self.state), strict=True))

    def sample_state(self, n: int) -> WorldState:
        """Fresh start states with mpe2's distribution: goal, key, agents in [-1, 1]^2, landmarks in [-r, r]^2;
        with several streams, each draws its block of n / streams worlds."""
        if len(self.generators) == 1:
            return self._start_state(*self._draw(n, self.generators[0]))
        blocks = [self._draw(n // len(self.generators), g) for g in self.generators]
        agent_pos, landmark_pos, goal, key = (torch.cat(parts, -1) for parts in zip(*blocks, strict=True))
        return self._start_state(agent_pos, landmark_pos, goal, key)

    def _draw(self, n: int, g: torch.Generator) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        spec = self.spec
        kw: dict[str, Any] = {"dtype": self.dtype, "device": self.device}
        index: dict[str, Any] = {"dtype": torch.int64, "device": self.device}
        goal = (torch.randint(spec.num_landmarks, (n,), generator=g, **index) if spec.has_goal
                else torch.full((n,), -1, **index))
        key = (torch.randint(spec.num_landmarks, (n,), generator=g, **index) if spec.has_key
               else torch.full((n,), -1, **index))
        agent_pos = torch.rand((spec.num_agents, 2, n), generator=g, **kw) * 2 - 1
        landmark_pos = (torch.rand((spec.num_landmarks, 2, n), generator=g, **kw) * 2 - 1) * spec.landmark_range
        return agent_pos, landmark_pos, goal, key

    def state_from_configs(self, configs: ConfigSet) -> WorldState:
        from arena.configs import ConfigSet

        if not isinstance(configs, ConfigSet):
            raise TypeError(f"reset() takes a ConfigSet (e.g. arena.configs.load(name)[idx]), got "
                            f"{type(configs).__name__}")
        if configs.scenario != self.name:
            raise ValueError(f"these configurations belong to {configs.scenario}, not {self.name}")
        if configs.sizes != self.spec.sizes:
            raise ValueError(f"these configurations have sizes {dict(configs.sizes)}, this env {dict(self.spec.sizes)}")
        if len(configs) != self.num_envs:
            raise ValueError(f"reset() needs exactly num_envs={self.num_envs} configurations, got {len(configs)}")

        def tensor(values: np.ndarray, dtype: torch.dtype) -> Tensor:
            return torch.tensor(values, dtype=dtype, device=self.device)

        def entity_major(positions: np.ndarray) -> Tensor:  # (B, K, 2) -> (K, 2, B)
            return tensor(positions.transpose(1, 2, 0), self.dtype).contiguous()

        return self._start_state(entity_major(configs.agent_pos), entity_major(configs.landmark_pos),
                                 tensor(configs.goal, torch.int64), tensor(configs.key, torch.int64))

    def _start_state(self, agent_pos: Tensor, landmark_pos: Tensor, goal: Tensor, key: Tensor) -> WorldState:
        n = agent_pos.shape[-1]
        return WorldState(
            agent_pos=agent_pos,
            agent_vel=torch.zeros_like(agent_pos),
            landmark_pos=landmark_pos,
            comm=torch.zeros((self.spec.num_agents, self.spec.dim_c, n), dtype=self.dtype, device=self.device),
            goal=goal,
            key=key,
        )

    # ---- step ----------------------------------------------------------------------------------------------

    def step(self, actions: dict[str, Tensor] | Tensor) -> Step:
        """Apply one action per agent in every world: a dict agent -> (B, act_dim), or a stacked (B, N, act_dim);
        with discrete actions, integer tensors: a dict agent -> (B,), or a stacked (B, N)."""
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        if self.t >= self.max_cycles:
            raise RuntimeError(f"the episode ended after {self.max_cycles} steps; call reset()")
        state, obs, rewards, valid = self._transition(self.state, self.entity_major_actions(actions))
        if not bool(valid.all()):  # checked on the result so the hot path has a single sync; state is kept
            agent = self.agents[int((~valid).nonzero()[0])]
            if self.continuous_actions:
                raise ValueError(f"action of {agent} contains NaN or infinity")
            raise ValueError(f"action of {agent} is outside Discrete({self.action_counts[agent]})")
        self.state = state
        self.t += 1
        terminated = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        truncated = torch.full_like(terminated, self.t >= self.max_cycles)
        return Step(dict(zip(self.agents, obs, strict=True)), dict(zip(self.agents, rewards, strict=True)),
                    terminated, truncated)

    def transition(self, state: WorldState,
                   actions: Tensor) -> tuple[WorldState, tuple[Tensor, ...], Tensor, Tensor]:
        """The pure step: (state, world actions (N, width, B), or discrete (N, B)) -> (next state, observations
        (B, obs_dim) per agent, rewards (N, B), whether each agent's actions were all finite, or all in its discrete
        range (N,)). `compile=True` compiles this."""
        if self.continuous_actions:
            valid = torch.isfinite(actions).flatten(1).all(1)
            if self.profile.clip_actions:  # mpe2's ClipOutOfBoundsWrapper
                actions = actions.clamp(0.0, 1.0)
        else:  # mpe2's AssertOutOfBoundsWrapper refuses what an agent's Discrete(n) does not contain
            valid = ((actions >= 0) & (actions <= self.highest_actions)).all(1)
            picked = actions.clamp(min=0).minimum(self.highest_actions)
            actions = self.discrete_actions[self.agent_rows, picked].permute(0, 2, 1)
        agent_pos, agent_vel = self.physics.step(state.agent_pos, state.agent_vel, state.landmark_pos, actions)
        comm = actions[:, -self.spec.dim_c:].contiguous() if self.spec.dim_c else state.comm
        state = state._replace(agent_pos=agent_pos, agent_vel=agent_vel, comm=comm)
        rewards = self.rules.reward(state)
        if self.shared_reward:  # the 2018 environment's shared_reward
            rewards = rewards.sum(0, keepdim=True).expand_as(rewards)
        return state, self.observe(state), rewards, valid

    def observe(self, state: WorldState) -> tuple[Tensor, ...]:
        """Observations (B, obs_dim) per agent, in agent order, as contiguous tensors."""
        return tuple(obs.T.contiguous() for obs in self.rules.observe(state))

    def entity_major_actions(self, actions: dict[str, Tensor] | Tensor) -> Tensor:
        """Check actions' agents, shapes, dtype and device (ValueError naming the agent) and lay them out as the
        world action (N, width, B), or discrete ones as (N, B) int64. Non-finite or out-of-range values are caught by
        `step`."""
        continuous = self.continuous_actions
        if isinstance(actions, Tensor):
            if continuous and not self.stackable:
                raise ValueError(f"{self.name}'s agents act with different widths {self.act_dims}: pass a dict "
                                 "agent -> (num_envs, width) instead of stacked actions")
            width = (self.world_width,) if continuous else ()
            expected = (self.num_envs, self.spec.num_agents, *width)
            if tuple(actions.shape) != expected:
                layout = "(num_envs, agents, act_dim)" if width else "(num_envs, agents)"
                raise ValueError(f"stacked actions must have shape {layout} = {expected}, got {tuple(actions.shape)}")
            self._check_tensor("stacked actions", actions)
            laid_out = actions.permute(1, 2, 0) if width else actions.T
        elif isinstance(actions, dict):
            unknown = set(actions) - set(self.agents)
            if unknown:
                raise ValueError(f"actions for unknown agents {sorted(unknown)}; agents are {self.agents}")
            for agent in self.agents:
                if agent not in actions:
                    raise ValueError(f"no action for agent {agent}")
                action = actions[agent]
                if not isinstance(action, Tensor):
                    raise ValueError(f"action of {agent} must be a torch.Tensor, got {type(action).__name__}")
                shape = (self.num_envs, self.act_dims[agent]) if continuous else (self.num_envs,)
                if tuple(action.shape) != shape:
                    raise ValueError(f"action of {agent} has shape {tuple(action.shape)}, expected {shape}")
                self._check_tensor(f"action of {agent}", action)
            if continuous:
                laid_out = torch.zeros((self.spec.num_agents, self.world_width, self.num_envs), dtype=self.dtype,
                                       device=self.device)
                for row, part, agent in zip(laid_out, self.action_slices, self.agents, strict=True):
                    row[part] = actions[agent].T
            else:
                laid_out = torch.stack([actions[agent] for agent in self.agents])
        else:
            raise TypeError(f"actions must be a dict agent -> tensor or a stacked tensor, got "
                            f"{type(actions).__name__}")
        return laid_out if continuous else laid_out.long()

    def _check_tensor(self, what: str, action: Tensor) -> None:
        if self.continuous_actions and action.dtype != self.dtype:
            raise ValueError(f"{what} has dtype {action.dtype}, expected {self.dtype}")
        if not self.continuous_actions and (action.dtype.is_floating_point or action.dtype.is_complex
                                            or action.dtype == torch.bool):
            raise ValueError(f"{what} has dtype {action.dtype}; discrete actions are integers")
        if action.device != self.device:
            raise ValueError(f"{what} is on {action.device}, expected {self.device}")

    def team_reward(self, rewards: Mapping[str, Tensor]) -> Tensor:
        """The normal team's reward (B,): the mean over its members (who all get the same reward anyway)."""
        return torch.stack([rewards[agent] for agent in self.normal_team]).mean(0)


MAKE_KEYWORDS = ("num_envs", "profile", "dtype", "device", "seed", "compile", "max_cycles", "continuous_actions")
VIEW_KEYWORDS = ("profile", "seed", "device", "render_mode", "max_cycles", "continuous_actions", "dynamic_rescaling")


def _scenario_parameters(function: str, scenario: str, keywords: tuple[str, ...],
                         given: Mapping[str, Any]) -> dict[str, float]:
    """The keywords beyond `function`'s own, which must be the scenario's mpe2 parameters; one-line TypeError
    listing the accepted ones otherwise."""
    name = canonical_name(scenario)
    accepted = parameters(name)
    unknown = [key for key in given if key not in accepted]
    if unknown:
        own = f", and {name}'s {', '.join(accepted)}" if accepted else ""
        raise TypeError(f"{function}() got an unexpected keyword argument {unknown[0]!r}; it accepts "
                        f"{', '.join(keywords)}{own}")
    return dict(given)


def make(scenario: str, num_envs: int = 1, profile: str | Profile = "mpe2", dtype: torch.dtype = torch.float32,
         device: str | torch.device = "cpu", seed: int | Sequence[int] | None = None, compile: bool = False,
         max_cycles: int = MAX_CYCLES, continuous_actions: bool = True, dynamics: Dynamics | None = None,
         **options: float) -> BatchedEnv:
    """A batched env of a scenario (canonical name or mpe2 id); see `BatchedEnv`. `dynamics` shifts its physics
    (`arena.physics.Dynamics`). Keywords beyond these are the scenario's mpe2 parameters, e.g.
    ``make("predator-prey", num_good=2)``."""
    return BatchedEnv(scenario, num_envs, profile=profile, dtype=dtype, device=device, seed=seed,
                      max_cycles=max_cycles, compile=compile, continuous_actions=continuous_actions,
                      parameters=_scenario_parameters("make", scenario, MAKE_KEYWORDS, options), dynamics=dynamics)


def to_pettingzoo(scenario: str, profile: str | Profile = "mpe2", seed: int | None = None,
                  device: str | torch.device = "cpu", render_mode: str | None = None, max_cycles: int = MAX_CYCLES,
                  continuous_actions: bool = False, dynamic_rescaling: bool = True,
                  **options: float) -> PettingZooView:
    """A single-env PettingZoo ParallelEnv view of the batched engine, in float64 like mpe2's worlds, taking
    mpe2's constructor parameters with mpe2's defaults (Discrete actions, unlike `make`).

    `seed` seeds the view's own numpy stream of worlds (None: OS entropy, as mpe2's env); `reset(seed=s)` gives
    mpe2's world for seed `s` whatever it is. `render_mode` ("rgb_array" or "human") and `dynamic_rescaling`
    are mpe2's; keywords beyond these are the scenario's mpe2 parameters.
    """
    from arena.envs.pettingzoo_view import PettingZooView

    env = BatchedEnv(scenario, 1, profile=profile, dtype=torch.float64, device=device, seed=seed,
                     max_cycles=max_cycles, continuous_actions=continuous_actions,
                     parameters=_scenario_parameters("to_pettingzoo", scenario, VIEW_KEYWORDS, options))
    return PettingZooView(env, seed=seed, render_mode=render_mode, dynamic_rescaling=dynamic_rescaling)


__all__ = ["MAX_CYCLES", "BatchedEnv", "Step", "make", "to_pettingzoo"]
