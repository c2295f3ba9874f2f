"""Simple: mpe2 `simple_v3` (one agent, one landmark; no adversary), mpe2's debugging scenario.

Observation: [self_vel, landmark_rel_pos]. Nothing collides. The reward is minus the squared distance to the
landmark, in mpe2 as in the 2018 world.
"""

from __future__ import annotations

import torch
from torch import Tensor

from arena.physics import Bodies
from arena.scenarios.base import Rules, ScenarioSpec, WorldState

SPEC = ScenarioSpec(
    name="simple",
    mpe2_id="simple_v3",
    title="Simple",
    agents=("agent_0",),
    normal_team=("agent_0",),
    adversary_team=(),
    obs_dims=(4,),
    num_landmarks=1,
    landmark_range=1.0,
    has_goal=False,
    has_key=False,
    dim_c=0,
    speaks=(False,),
    bodies=Bodies(
        agent_size=(0.05,),  # mpe2's Entity default, for drawing only
        landmark_size=(0.05,),
        agent_collide=(False,),
        landmark_collide=(False,),
        movable=(True,),
    ),
)


class SimpleRules(Rules):
    spec = SPEC

    def observe(self, state: WorldState) -> tuple[Tensor, ...]:
        return (torch.cat((state.agent_vel[0], state.landmark_pos[0] - state.agent_pos[0]), 0),)

    def reward(self, state: WorldState) -> Tensor:
        return -(state.agent_pos - state.landmark_pos[:1]).square().sum(1)
