"""Physical deception: mpe2 `simple_adversary_v3` (N good agents, one adversary, N landmarks, one of them the goal;
the paper's N = 2 is mpe2's default).

Good agent observation: [goal_rel_pos, landmark_rel_pos x N, other_rel_pos x N]; adversary: the same without
the goal. Nothing collides. Under the mpe-2018 profile the adversary is rewarded with minus the *squared*
distance to the goal.
"""

from __future__ import annotations

import torch
from torch import Tensor

from arena.physics import Bodies
from arena.scenarios.base import Rules, ScenarioSpec, WorldState, distance, relative_to_others, take

SIZES = {"N": 2}  # mpe2's simple_adversary_v3 default


def make_spec(N: int) -> ScenarioSpec:  # mpe2's name
    return ScenarioSpec(
        name="physical-deception",
        mpe2_id="simple_adversary_v3",
        title="Physical deception",
        agents=("adversary_0", *(f"agent_{i}" for i in range(N))),
        normal_team=tuple(f"agent_{i}" for i in range(N)),
        adversary_team=("adversary_0",),
        obs_dims=(4 * N,) + (4 * N + 2,) * N,
        num_landmarks=N,
        landmark_range=1.0,
        has_goal=True,
        has_key=False,
        dim_c=0,
        speaks=(False,) * (N + 1),
        bodies=Bodies(
            agent_size=(0.15,) * (N + 1),
            landmark_size=(0.08,) * N,
            agent_collide=(False,) * (N + 1),
            landmark_collide=(False,) * N,
            movable=(True,) * (N + 1),
        ),
        sizes=(("N", N),) if SIZES["N"] != N else (),
    )


SPEC = make_spec(**SIZES)


class PhysicalDeceptionRules(Rules):
    spec = SPEC
    sizes = SIZES
    make_spec = staticmethod(make_spec)

    def observe(self, state: WorldState) -> tuple[Tensor, ...]:
        pos = state.agent_pos
        agents, batch = pos.shape[0], pos.shape[-1]
        goal_rel = take(state.landmark_pos, state.goal) - pos
        landmark_rel = (state.landmark_pos[None] - pos[:, None]).reshape(agents, -1, batch)
        others = relative_to_others(pos).reshape(agents, -1, batch)
        obs = torch.cat((goal_rel, landmark_rel, others), 1)
        return obs[0, 2:], *obs[1:]

    def reward(self, state: WorldState) -> Tensor:
        goal = take(state.landmark_pos, state.goal)
        dist = distance(state.agent_pos, goal)  # (N + 1, B)
        good = dist[0] - dist[1:].min(0).values
        if self.profile.squared_deception_adversary:
            adversary = -(state.agent_pos[0] - goal).square().sum(0)
        else:
            adversary = -dist[0]
        return torch.cat((adversary[None], good[None].expand(dist.shape[0] - 1, -1)), 0)
