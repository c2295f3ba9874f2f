"""The algorithm registry: what each learning algorithm supplies to the stacked learner (`agents.learner`).

The learner stacks every learning agent of every run in one ensemble and runs one update round for all of them;
an algorithm says, for its own members of that stack, which agents its critics read (its critic inputs), at
which actions the target critics are evaluated (its target, Eq. 14 for M3DDPG) and at which actions the critics
judge the actors (its actor loss, Eq. 13). Everything else, the TD error, the deterministic policy gradient, the
clipping, Adam and Polyak averaging, is shared. A new algorithm is a module that subclasses `Algorithm` and
calls `register`; `Learner` has no branch per algorithm.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import torch
from torch import Tensor

from arena.errors import SettingsError
from arena.scenarios import ScenarioSpec

if TYPE_CHECKING:
    from agents.learner import CriticsAt, Hyperparameters


@dataclass(frozen=True)
class Member:
    """One learner of the stack: agent `agent` (an index into `spec.agents`) of a run with hyper-parameters hp,
    at row `row` of the stacked networks."""

    row: int
    agent: int
    spec: ScenarioSpec
    hp: Hyperparameters


class Algorithm:
    """An algorithm's part of the learner, for its members of a stack of `rows` learners.

    The defaults are MADDPG's: a centralised critic, and the buffer's (target) actions as they are. Hooks get and
    return every row's actions (rows, b, N, A) and must leave the rows of other algorithms' members unchanged.
    """

    name: ClassVar[str]

    def __init__(self, members: Sequence[Member], rows: int, dtype: torch.dtype, device: torch.device) -> None:
        self.members, self.rows, self.dtype, self.device = list(members), rows, dtype, device

    @classmethod
    def critic_inputs(cls, member: Member) -> tuple[int, ...]:
        """The agents whose observations and actions the member's critic reads: all of them (centralised)."""
        return tuple(range(member.spec.num_agents))

    def target_actions(self, critics: CriticsAt, actions: Tensor) -> Tensor:
        """The next actions at which the target critics give the TD target r + gamma Q'(o', a')."""
        return actions

    def actor_actions(self, critics: CriticsAt, actions: Tensor) -> Tensor:
        """The actions at which the critics score the actors (each row's own action is its fresh sample)."""
        return actions


ALGORITHMS: dict[str, type[Algorithm]] = {}


def register(algorithm: type[Algorithm]) -> type[Algorithm]:
    """Make `algorithm` trainable under its name (`arena train --algo <name>`, checkpoints, the zoo)."""
    if algorithm.name in ALGORITHMS and ALGORITHMS[algorithm.name] is not algorithm:
        raise ValueError(f"an algorithm named {algorithm.name!r} is registered already")
    ALGORITHMS[algorithm.name] = algorithm
    return algorithm


def check_algorithm(name: str) -> type[Algorithm]:
    if name not in ALGORITHMS:
        raise SettingsError(f"unknown algorithm {name!r}; choose from {', '.join(ALGORITHMS)}")
    return ALGORITHMS[name]


from agents.algorithms import ddpg, m3ddpg, maddpg  # noqa: E402  the built-ins register themselves

__all__ = ["ALGORITHMS", "Algorithm", "Member", "check_algorithm", "ddpg", "m3ddpg", "maddpg", "register"]
