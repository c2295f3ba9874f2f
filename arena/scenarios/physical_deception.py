"""Physical deception: mpe2 `simple_adversary_v3` with N = 2 (two good agents, one adversary, two landmarks).

Good agent observation: [goal_rel_pos, landmark_rel_pos x2, other_rel_pos x2]; adversary: the same without
the goal. Nothing collides. Under the mpe-2018 profile the adversary is rewarded with minus the *squared*
distance to the goal.
"""

from __future__ import annotations

import torch
from torch import Tensor

from arena.physics import Bodies
from arena.scenarios.base import Rules, ScenarioSpec, WorldState, distance, relative_to_others, take

SPEC = ScenarioSpec(
    name="physical-deception",
    mpe2_id="simple_adversary_v3",
    title="Physical deception",
    agents=("adversary_0", "agent_0", "agent_1"),
    normal_team=("agent_0", "agent_1"),
    adversary_team=("adversary_0",),
    obs_dims=(8, 10, 10),
    act_dim=5,
    num_landmarks=2,
    landmark_range=1.0,
    has_goal=True,
    has_key=False,
    dim_c=0,
    bodies=Bodies(
        agent_size=(0.15, 0.15, 0.15),
        landmark_size=(0.08, 0.08),
        agent_collide=(False, False, False),
        landmark_collide=(False, False),
        movable=True,
    ),
)


class PhysicalDeceptionRules(Rules):
    spec = SPEC

    def observe(self, state: WorldState) -> tuple[Tensor, ...]:
        pos = state.agent_pos
        batch = pos.shape[-1]
        goal_rel = take(state.landmark_pos, state.goal) - pos
        landmark_rel = (state.landmark_pos[None] - pos[:, None]).reshape(3, 4, batch)
        others = relative_to_others(pos).reshape(3, 4, batch)
        obs = torch.cat((goal_rel, landmark_rel, others), 1)
        return obs[0, 2:], obs[1], obs[2]

    def reward(self, state: WorldState) -> Tensor:
        goal = take(state.landmark_pos, state.goal)
        dist = distance(state.agent_pos, goal)  # (3, B)
        good = dist[0] - dist[1:].min(0).values
        if self.profile.squared_deception_adversary:
            adversary = -(state.agent_pos[0] - goal).square().sum(0)
        else:
            adversary = -dist[0]
        return torch.stack((adversary, good, good), 0)
