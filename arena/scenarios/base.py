"""What every scenario is made of: its static description and its batched observation and reward rules."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import torch
from torch import Tensor

from arena.physics import MOVES, Bodies
from arena.profiles import Profile


class WorldState(NamedTuple):
    """The state of B worlds, entity-major and batch-last (see `arena.physics`).

    Indices are -1 where a scenario has no goal or key.
    """

    agent_pos: Tensor  # (N, 2, B)
    agent_vel: Tensor  # (N, 2, B)
    landmark_pos: Tensor  # (L, 2, B)
    comm: Tensor  # (N, dim_c, B); dim_c is 0 where every agent is silent, and a silent agent's row is zeros
    goal: Tensor  # (B,) int64, index of the goal landmark (simple_reference: the one agent_0 knows)
    # (B,) int64, index of the landmark whose colour is the crypto key, or simple_reference's second goal (the one
    # agent_1 knows): mpe2 draws either second, right after the goal
    key: Tensor


@dataclass(frozen=True)
class ScenarioSpec:
    """A scenario's identity, roles and sizes: everything that does not need torch."""

    name: str  # the paper's name, canonical here
    mpe2_id: str  # e.g. "simple_tag_v3"
    title: str
    agents: tuple[str, ...]  # mpe2 names in mpe2 order
    normal_team: tuple[str, ...]  # the paper's "agents"
    adversary_team: tuple[str, ...]  # the paper's one adversary
    obs_dims: tuple[int, ...]  # per agent, in agent order
    num_landmarks: int
    landmark_range: float  # landmarks spawn uniformly in [-r, r]^2 (agents in [-1, 1]^2)
    has_goal: bool  # a goal landmark is drawn first
    has_key: bool  # crypto: a key landmark is drawn second
    dim_c: int  # communication channel carried in the state (0: all silent)
    speaks: tuple[bool, ...]  # per agent: whether it sends a message of dim_c (mpe2's `not agent.silent`)
    bodies: Bodies
    sizes: tuple[tuple[str, int], ...] = ()  # mpe2's size parameters where they differ from its defaults
    local_ratio: float | None = None  # mpe2's weight of an agent's own reward, where the scenario takes one
    # the 2018 scenario's `world.collaborative`, under which the 2018 environment gives every agent the sum of all
    # rewards (arena.profiles); set where the engine reproduces the 2018 reward
    collaborative: bool = False
    landmarks_drawn_again: int = 0  # the last k landmarks, which mpe2's reset_world draws a second time, in order

    @property
    def mpe2_module(self) -> str:
        return f"mpe2.{self.mpe2_id}"

    @property
    def num_agents(self) -> int:
        return len(self.agents)

    @property
    def act_dims(self) -> tuple[int, ...]:
        """Each agent's Box(0, 1, (width,)), as mpe2 builds it: 5 movement entries if it moves, then its message."""
        return tuple(MOVES * moves + self.dim_c * speaks
                     for moves, speaks in zip(self.bodies.movable, self.speaks, strict=True))

    @property
    def action_counts(self) -> tuple[int, ...]:
        """Each agent's Discrete(n), as mpe2 builds it: its 5 moves (1 if it does not move) times its dim_c messages
        (1 if it is silent)."""
        return tuple((MOVES if moves else 1) * (self.dim_c if speaks else 1)
                     for moves, speaks in zip(self.bodies.movable, self.speaks, strict=True))

    @property
    def act_dim(self) -> int:
        """The one action width of a scenario whose agents all share it (the learners' and tournaments' layout)."""
        widths = set(self.act_dims)
        if len(widths) != 1:
            raise ValueError(f"{self.name}'s agents act with different widths {self.act_dims}; use spec.act_dims")
        return widths.pop()

    @property
    def action_width(self) -> int:
        """The width the learners, teams and evaluator lay every agent's action out at: the widest agent's, each
        agent's own Box in its first act_dims[i] entries (= act_dim where the agents act alike)."""
        return max(self.act_dims)

    def output_widths(self, discrete: Collection[str] = ()) -> tuple[int, ...]:
        """Each agent's network output, in agent order: the logits of its Discrete(n) where it is among `discrete`
        (it acts with discrete actions), else its Box width."""
        return tuple(count if agent in discrete else width
                     for agent, count, width in zip(self.agents, self.action_counts, self.act_dims, strict=True))

    def logit_width(self, discrete: Collection[str] = ()) -> int:
        """The width stacked outputs are laid out at: `action_width`, or more where one of the `discrete` agents
        has more discrete actions than its Box has entries (simple_reference's Discrete(50) of a Box 15)."""
        return max(self.action_width, *self.output_widths(discrete))

    @property
    def mixed_widths(self) -> bool:
        """Whether the agents act with Boxes of different widths, so the padded layout has padding to mask."""
        return len(set(self.act_dims)) > 1

    def role(self, agent: str) -> str:
        return "normal" if agent in self.normal_team else "adversary"


class Rules(ABC):
    """A scenario's observations and rewards as batched tensor functions of the world state."""

    spec: ScenarioSpec  # the class's: at mpe2's default sizes; an instance's: at its own
    sizes: ClassVar[Mapping[str, int]] = {}  # mpe2's size parameters (its constructor's names) and defaults
    # the spec at every one of `sizes` (checked by the caller), where a scenario has any
    make_spec: ClassVar[Callable[..., ScenarioSpec] | None] = None

    def __init__(self, spec: ScenarioSpec, profile: Profile, dtype: torch.dtype, device: torch.device) -> None:
        self.spec = spec
        self.profile = profile
        self.dtype = dtype
        self.device = device

    def constant(self, values: object) -> Tensor:
        return torch.tensor(values, dtype=self.dtype, device=self.device)

    @abstractmethod
    def observe(self, state: WorldState) -> tuple[Tensor, ...]:
        """One (obs_dim, B) observation per agent in agent order, laid out as mpe2's `Scenario.observation`."""

    @abstractmethod
    def reward(self, state: WorldState) -> Tensor:
        """Rewards (N, B) of the state reached by a step, as mpe2's `Scenario.reward`."""


def off_diagonal(pairs: Tensor) -> Tensor:
    """(N, N, ...) -> (N, N-1, ...): row i without its entry i, in order, taken with reshapes so no index tensor
    is needed."""
    n, rest = pairs.shape[0], pairs.shape[2:]
    return pairs.reshape(n * n, *rest)[1:].reshape(n - 1, n + 1, *rest)[:, :-1].reshape(n, n - 1, *rest)


def relative_to_others(pos: Tensor) -> Tensor:
    """(N, 2, B) positions -> (N, N-1, 2, B): for each agent, every other agent's position minus its own, in order."""
    return off_diagonal(pos[None] - pos[:, None])  # [i, j] = pos_j - pos_i


def take(values: Tensor, index: Tensor) -> Tensor:
    """values (K, D, B) at index (B,) along dim 0, giving (D, B): e.g. the goal landmark's position."""
    return values.gather(0, index.expand(1, values.shape[1], -1))[0]


def distance(a: Tensor, b: Tensor) -> Tensor:
    """Euclidean distance over the coordinate dimension (-2), as mpe2's sqrt(sum(square(a - b)))."""
    return (a - b).square().sum(-2).sqrt()
