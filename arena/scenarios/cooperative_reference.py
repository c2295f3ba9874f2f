"""Cooperative reference: mpe2 `simple_reference_v3` (two agents that move and speak, three landmarks; no adversary).

Each agent knows the goal landmark of the other and must tell it: agent_0 knows `goal` (agent_1's), agent_1 knows
`key` (agent_0's), as mpe2 draws them in this order. Actions are 5 movement entries then a 10-entry message,
Box(0, 1, (15,)), or Discrete(50): move k % 5 and message k // 5. Observation of each agent: [self_vel,
landmark_rel_pos x 3, the colour of the goal it knows, the other's message]. Nothing collides. Agent i's own reward
is minus the distance between the other agent and the goal agent i knows; mpe2 mixes it with the mean over both
agents by `local_ratio`. The 2018 world uses the squared distance, without the mix, and gives each the sum of both.
"""

from __future__ import annotations

import torch
from torch import Tensor

from arena.physics import Bodies
from arena.profiles import Profile
from arena.scenarios.base import Rules, ScenarioSpec, WorldState, take

DIM_C = 10
LOCAL_RATIO = 0.5  # mpe2's default
LANDMARK_COLOURS = ((0.75, 0.25, 0.25), (0.25, 0.75, 0.25), (0.25, 0.25, 0.75))  # mpe2's reset_world


SPEC = ScenarioSpec(
    name="cooperative-reference",
    mpe2_id="simple_reference_v3",
    title="Cooperative reference",
    agents=("agent_0", "agent_1"),
    normal_team=("agent_0", "agent_1"),
    adversary_team=(),
    obs_dims=(21, 21),
    num_landmarks=3,
    landmark_range=1.0,
    has_goal=True,
    has_key=True,
    dim_c=DIM_C,
    speaks=(True, True),
    bodies=Bodies(
        agent_size=(0.05, 0.05),  # mpe2's Entity default, for drawing only
        landmark_size=(0.05,) * 3,
        agent_collide=(False, False),
        landmark_collide=(False,) * 3,
        movable=(True, True),
    ),
    local_ratio=LOCAL_RATIO,
    collaborative=True,
)


class CooperativeReferenceRules(Rules):
    spec = SPEC

    def __init__(self, spec: ScenarioSpec, profile: Profile, dtype: torch.dtype, device: torch.device) -> None:
        super().__init__(spec, profile, dtype, device)
        self.colours = self.constant(LANDMARK_COLOURS).T  # column i: landmark i's colour

    def observe(self, state: WorldState) -> tuple[Tensor, ...]:
        pos = state.agent_pos
        batch = pos.shape[-1]
        landmarks = (state.landmark_pos[None] - pos[:, None]).reshape(2, -1, batch)
        known = torch.stack((self.colours[:, state.goal], self.colours[:, state.key]))  # (2, 3, B)
        heard = state.comm.flip(0)  # row i: the other agent's message
        return tuple(torch.cat((state.agent_vel, landmarks, known, heard), 1))

    def reward(self, state: WorldState) -> Tensor:
        goals = torch.stack((take(state.landmark_pos, state.goal), take(state.landmark_pos, state.key)))
        squared = (state.agent_pos.flip(0) - goals).square().sum(1)  # row i: the other agent to the goal i knows
        if self.profile.squared_reference_reward:
            return -squared
        own = -squared.sqrt()
        ratio = self.spec.local_ratio
        assert ratio is not None, "cooperative reference always has mpe2's local_ratio"
        return own.mean(0, keepdim=True) * (1 - ratio) + own * ratio
