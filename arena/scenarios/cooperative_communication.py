"""Cooperative communication: mpe2 `simple_speaker_listener_v4` (a speaker and a listener, three landmarks, one of
them the goal; no adversary).

The speaker does not move and says one of 3 messages: its action is Box(0, 1, (3,)) or Discrete(3), its
observation the goal landmark's colour. The listener moves and is silent: Box(0, 1, (5,)) or Discrete(5), observing
[self_vel, landmark_rel_pos x 3, the speaker's message]. Nothing collides. Both are rewarded with minus the
listener's squared distance to the goal; the 2018 world is collaborative, so there each gets the sum of both.
"""

from __future__ import annotations

import torch
from torch import Tensor

from arena.physics import Bodies
from arena.profiles import Profile
from arena.scenarios.base import Rules, ScenarioSpec, WorldState, take

SPEAKER, LISTENER = 0, 1
DIM_C = 3
LANDMARK_COLOURS = ((0.65, 0.15, 0.15), (0.15, 0.65, 0.15), (0.15, 0.15, 0.65))  # mpe2's reset_world

SPEC = ScenarioSpec(
    name="cooperative-communication",
    mpe2_id="simple_speaker_listener_v4",
    title="Cooperative communication",
    agents=("speaker_0", "listener_0"),
    normal_team=("speaker_0", "listener_0"),
    adversary_team=(),
    obs_dims=(3, 11),
    num_landmarks=3,
    landmark_range=1.0,
    has_goal=True,
    has_key=False,
    dim_c=DIM_C,
    speaks=(True, False),
    bodies=Bodies(
        agent_size=(0.075, 0.075),
        landmark_size=(0.04,) * 3,
        agent_collide=(False, False),
        landmark_collide=(False,) * 3,
        movable=(False, True),
    ),
    collaborative=True,
)


class CooperativeCommunicationRules(Rules):
    spec = SPEC

    def __init__(self, spec: ScenarioSpec, profile: Profile, dtype: torch.dtype, device: torch.device) -> None:
        super().__init__(spec, profile, dtype, device)
        self.colours = self.constant(LANDMARK_COLOURS).T  # column i: landmark i's colour

    def observe(self, state: WorldState) -> tuple[Tensor, ...]:
        pos = state.agent_pos[LISTENER]
        batch = pos.shape[-1]
        landmarks = (state.landmark_pos - pos).reshape(-1, batch)
        return self.colours[:, state.goal], torch.cat((state.agent_vel[LISTENER], landmarks, state.comm[SPEAKER]), 0)

    def reward(self, state: WorldState) -> Tensor:
        reward = -(state.agent_pos[LISTENER] - take(state.landmark_pos, state.goal)).square().sum(0)
        return reward[None].expand(2, -1)
