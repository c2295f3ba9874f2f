"""Covert communication: mpe2 `simple_crypto_v3` (Eve, Bob, Alice; nobody moves).

Alice observes [goal_colour (4), key (4)], Bob [key (4), Alice's message (4)], Eve [Alice's message (4)].
Every action is the agent's message, which the state holds until the next step. A listener's reward term counts
only when its message is not exactly all zeros, as in mpe2 (the "zero-message rule").
"""

from __future__ import annotations

import torch
from torch import Tensor

from arena.physics import Bodies
from arena.profiles import Profile
from arena.scenarios.base import Rules, ScenarioSpec, WorldState

EVE, BOB, ALICE = 0, 1, 2
DIM_C = 4

SPEC = ScenarioSpec(
    name="covert-communication",
    mpe2_id="simple_crypto_v3",
    title="Covert communication",
    agents=("eve_0", "bob_0", "alice_0"),
    normal_team=("alice_0", "bob_0"),
    adversary_team=("eve_0",),
    obs_dims=(4, 8, 8),
    num_landmarks=2,
    landmark_range=1.0,
    has_goal=True,
    has_key=True,
    dim_c=DIM_C,
    speaks=(True,) * 3,
    bodies=Bodies(
        agent_size=(0.05,) * 3,
        landmark_size=(0.05,) * 2,
        agent_collide=(False,) * 3,
        landmark_collide=(False,) * 2,
        movable=(False,) * 3,
    ),
)


def squared_error_if_sent(message: Tensor, target: Tensor) -> Tensor:
    """sum((message - target)^2) over (4, B), or 0 where the message is exactly zero (mpe2 skips it)."""
    sent = (message != 0).any(0)
    return torch.where(sent, (message - target).square().sum(0), 0.0)


class CovertCommunicationRules(Rules):
    spec = SPEC

    def __init__(self, spec: ScenarioSpec, profile: Profile, dtype: torch.dtype, device: torch.device) -> None:
        super().__init__(spec, profile, dtype, device)
        self.colours = torch.eye(DIM_C, dtype=self.dtype, device=self.device)  # column i: landmark i's colour

    def observe(self, state: WorldState) -> tuple[Tensor, ...]:
        goal, key, said = self.colours[:, state.goal], self.colours[:, state.key], state.comm[ALICE]
        return said, torch.cat((key, said), 0), torch.cat((goal, key), 0)

    def reward(self, state: WorldState) -> Tensor:
        goal = self.colours[:, state.goal]
        eve = squared_error_if_sent(state.comm[EVE], goal)
        good = eve - squared_error_if_sent(state.comm[BOB], goal)
        return torch.stack((-eve, good, good), 0)
