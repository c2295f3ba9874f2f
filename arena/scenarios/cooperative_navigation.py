"""Cooperative navigation: mpe2 `simple_spread_v3` (N agents and N landmarks, N = 3 by default; no adversary).

Observation of every agent: [self_vel, self_pos, landmark_rel_pos x N, other_rel_pos x (N - 1), the others'
messages x (N - 1)]; everyone is silent, so the messages are zeros, as mpe2 observes them. Agents collide with
each other, not with landmarks. Each agent's reward mixes the shared one, minus the sum over landmarks of the
nearest agent's distance, with its own, minus one per other agent it touches, as mpe2's `local_ratio` says:
shared * (1 - local_ratio) + own * local_ratio. The 2018 world (`mpe-2018`) has no local_ratio: an agent's own
reward is the shared term minus one per agent it touches, itself included, and the world is collaborative, so each
agent gets the sum over agents.
"""

from __future__ import annotations

import torch
from torch import Tensor

from arena.physics import Bodies
from arena.scenarios.base import Rules, ScenarioSpec, WorldState, distance, off_diagonal, relative_to_others

SIZES = {"N": 3}  # mpe2's simple_spread_v3 default
LOCAL_RATIO = 0.5  # mpe2's default
DIM_C = 2  # mpe2's world.dim_c: the width of each (silent) agent's message in the observations


def make_spec(N: int, local_ratio: float = LOCAL_RATIO) -> ScenarioSpec:  # mpe2's name
    agents = tuple(f"agent_{i}" for i in range(N))
    return ScenarioSpec(
        name="cooperative-navigation",
        mpe2_id="simple_spread_v3",
        title="Cooperative navigation",
        agents=agents,
        normal_team=agents,
        adversary_team=(),
        obs_dims=(4 + 2 * N + (2 + DIM_C) * (N - 1),) * N,
        num_landmarks=N,
        landmark_range=1.0,
        has_goal=False,
        has_key=False,
        dim_c=0,
        speaks=(False,) * N,
        bodies=Bodies(
            agent_size=(0.15,) * N,
            landmark_size=(0.05,) * N,  # mpe2's Entity default; landmarks neither collide nor show it
            agent_collide=(True,) * N,
            landmark_collide=(False,) * N,
            movable=(True,) * N,
        ),
        sizes=(("N", N),) if SIZES["N"] != N else (),
        local_ratio=local_ratio,
        collaborative=True,
    )


SPEC = make_spec(**SIZES)


class CooperativeNavigationRules(Rules):
    spec = SPEC
    sizes = SIZES
    make_spec = staticmethod(make_spec)

    def observe(self, state: WorldState) -> tuple[Tensor, ...]:
        pos, vel = state.agent_pos, state.agent_vel
        agents, batch = pos.shape[0], pos.shape[-1]
        landmarks = (state.landmark_pos[None] - pos[:, None]).reshape(agents, -1, batch)
        others = relative_to_others(pos).reshape(agents, -1, batch)
        silence = pos.new_zeros(agents, DIM_C * (agents - 1), batch)
        return tuple(torch.cat((vel, pos, landmarks, others, silence), 1))

    def reward(self, state: WorldState) -> Tensor:
        pos = state.agent_pos
        sizes = self.spec.bodies.agent_size
        touching = off_diagonal(distance(pos[:, None], pos[None]) < sizes[0] + sizes[1])  # (N, N - 1, B)
        own = -touching.sum(1).to(pos.dtype)
        shared = -distance(pos[:, None], state.landmark_pos[None]).min(0).values.sum(0)  # nearest agent per landmark
        if self.profile.self_contact_navigation_reward:  # the 2018 `is_collision(a, agent)` is true for a = agent
            return shared + (own - 1)
        ratio = self.spec.local_ratio
        assert ratio is not None, "cooperative navigation always has mpe2's local_ratio"
        return shared * (1 - ratio) + own * ratio
