"""Keep-away: mpe2 `simple_push_v3` (one good agent, one adversary, two landmarks, one of them the goal).

Good agent observation: [self_vel, goal_rel_pos, own_colour (3), landmark_rel_pos x2, landmark_colour x2,
adversary_rel_pos]; adversary: [self_vel, landmark_rel_pos x2, agent_rel_pos]. The good agent's colour
encodes the goal, the adversary sees no colours.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from arena.physics import Bodies
from arena.profiles import Profile
from arena.scenarios.base import Rules, ScenarioSpec, WorldState, distance, take

SPEC = ScenarioSpec(
    name="keep-away",
    mpe2_id="simple_push_v3",
    title="Keep-away",
    agents=("adversary_0", "agent_0"),
    normal_team=("agent_0",),
    adversary_team=("adversary_0",),
    obs_dims=(8, 19),
    num_landmarks=2,
    landmark_range=1.0,
    has_goal=True,
    has_key=False,
    dim_c=0,
    speaks=(False, False),
    bodies=Bodies(
        agent_size=(0.05, 0.05),
        landmark_size=(0.05, 0.05),
        agent_collide=(True, True),
        landmark_collide=(False, False),
        movable=(True, True),
    ),
)


def landmark_colours() -> np.ndarray:
    """(2, 3): mpe2 starts each at 0.1 and adds 0.8 to channel i + 1."""
    colours = np.full((2, 3), 0.1)
    for i in range(2):
        colours[i, i + 1] += 0.8
    return colours


def good_agent_colours() -> np.ndarray:
    """(2, 3), by goal index: mpe2 starts at 0.25 and adds 0.5 to channel goal + 1."""
    colours = np.full((2, 3), 0.25)
    for goal in range(2):
        colours[goal, goal + 1] += 0.5
    return colours


class KeepAwayRules(Rules):
    spec = SPEC

    def __init__(self, spec: ScenarioSpec, profile: Profile, dtype: torch.dtype, device: torch.device) -> None:
        super().__init__(spec, profile, dtype, device)
        self.landmark_colours = self.constant(landmark_colours().reshape(-1, 1))  # (6, 1)
        self.agent_colours = self.constant(good_agent_colours().T)  # (3, goal)

    def observe(self, state: WorldState) -> tuple[Tensor, ...]:
        pos, vel, landmarks = state.agent_pos, state.agent_vel, state.landmark_pos
        batch = pos.shape[-1]
        landmark_rel = (landmarks[None] - pos[:, None]).reshape(2, 4, batch)
        other_rel = pos.flip(0) - pos  # row 0: agent - adversary, row 1: adversary - agent
        adversary = torch.cat((vel[0], landmark_rel[0], other_rel[0]), 0)
        good = torch.cat((
            vel[1],
            take(landmarks, state.goal) - pos[1],
            self.agent_colours[:, state.goal],
            landmark_rel[1],
            self.landmark_colours.expand(-1, batch),
            other_rel[1],
        ), 0)
        return adversary, good

    def reward(self, state: WorldState) -> Tensor:
        dist = distance(state.agent_pos, take(state.landmark_pos, state.goal))  # (2, B)
        # good: minus its distance to the goal; adversary: the good agent's distance minus its own
        return torch.stack((dist[1] - dist[0], -dist[1]), 0)
