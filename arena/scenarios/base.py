"""What every scenario is made of: its static description and its batched observation and reward rules."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import torch
from torch import Tensor

from arena.physics import Bodies
from arena.profiles import Profile


class WorldState(NamedTuple):
    """The state of B worlds, entity-major and batch-last (see `arena.physics`).

    Indices are -1 where a scenario has no goal or key.
    """

    agent_pos: Tensor  # (N, 2, B)
    agent_vel: Tensor  # (N, 2, B)
    landmark_pos: Tensor  # (L, 2, B)
    comm: Tensor  # (N, dim_c, B); dim_c is 0 where every agent is silent
    goal: Tensor  # (B,) int64, index of the goal landmark
    key: Tensor  # (B,) int64, index of the landmark whose colour is the crypto key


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
    act_dim: int  # every agent of a scenario has the same Box(0, 1, (act_dim,))
    num_landmarks: int
    landmark_range: float  # landmarks spawn uniformly in [-r, r]^2 (agents in [-1, 1]^2)
    has_goal: bool  # a goal landmark is drawn first
    has_key: bool  # crypto: a key landmark is drawn second
    dim_c: int  # communication channel carried in the state (0: all silent)
    bodies: Bodies
    sizes: tuple[tuple[str, int], ...] = ()  # mpe2's size parameters where they differ from its defaults
    local_ratio: float | None = None  # mpe2's weight of an agent's own reward, where the scenario takes one

    @property
    def mpe2_module(self) -> str:
        return f"mpe2.{self.mpe2_id}"

    @property
    def num_agents(self) -> int:
        return len(self.agents)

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
