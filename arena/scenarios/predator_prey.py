"""Predator-prey: mpe2 `simple_tag_v3` (3 predators, 1 prey, 2 obstacles).

The paper's normal team is the three slower predators (mpe2's "adversary_*"); its adversary is the faster prey
(mpe2's "agent_0"). Observation of every agent: [self_vel, self_pos, obstacle_rel_pos x2, other_rel_pos x3,
prey_vel (predators only)].
"""

from __future__ import annotations

import torch
from torch import Tensor

from arena.physics import Bodies
from arena.scenarios.base import Rules, ScenarioSpec, WorldState, distance, relative_to_others

PREDATORS = ("adversary_0", "adversary_1", "adversary_2")
PREY = "agent_0"
CATCH_REWARD = 10.0

SPEC = ScenarioSpec(
    name="predator-prey",
    mpe2_id="simple_tag_v3",
    title="Predator-prey",
    agents=(*PREDATORS, PREY),
    normal_team=PREDATORS,
    adversary_team=(PREY,),
    obs_dims=(16, 16, 16, 14),
    act_dim=5,
    num_landmarks=2,
    landmark_range=0.9,
    has_goal=False,
    has_key=False,
    dim_c=0,
    bodies=Bodies(
        agent_size=(0.075, 0.075, 0.075, 0.05),
        landmark_size=(0.2, 0.2),
        agent_collide=(True,) * 4,
        landmark_collide=(True, True),
        movable=True,
        accel=(3.0, 3.0, 3.0, 4.0),
        max_speed=(1.0, 1.0, 1.0, 1.3),
    ),
)


AGENTS = len(SPEC.agents)  # 4: the predators, then the prey
PREY_ROW = SPEC.agents.index(PREY)  # 3: the prey's row in state arrays
PREDATOR_ROWS = len(PREDATORS)  # 3: the predators are rows 0 to 2


def boundary_penalty(x: Tensor) -> Tensor:
    """mpe2's `bound` on |coordinate|: 0 below 0.9, linear to 1 below 1.0, then min(exp(2x - 2), 10)."""
    outside = torch.clamp(torch.exp(2 * x - 2), max=10.0)
    return torch.where(x < 0.9, 0.0, torch.where(x < 1.0, (x - 0.9) * 10, outside))


class PredatorPreyRules(Rules):
    spec = SPEC
    catch_dist = SPEC.bodies.agent_size[0] + SPEC.bodies.agent_size[PREY_ROW]

    def observe(self, state: WorldState) -> tuple[Tensor, ...]:
        pos, vel = state.agent_pos, state.agent_vel
        batch = pos.shape[-1]
        obstacles = (state.landmark_pos[None] - pos[:, None]).reshape(AGENTS, 2 * SPEC.num_landmarks, batch)
        others = relative_to_others(pos).reshape(AGENTS, 2 * (AGENTS - 1), batch)
        prey_vel = vel[PREY_ROW:PREY_ROW + 1].expand(AGENTS, -1, -1)  # the prey's own row is cut off below
        obs = torch.cat((vel, pos, obstacles, others, prey_vel), 1)
        return tuple(obs[i, :dim] for i, dim in enumerate(SPEC.obs_dims))

    def reward(self, state: WorldState) -> Tensor:
        pos = state.agent_pos
        prey_pos = pos[PREY_ROW:PREY_ROW + 1]
        caught = (distance(pos[:PREDATOR_ROWS], prey_pos) < self.catch_dist).sum(0).to(pos.dtype)
        prey = -CATCH_REWARD * caught - boundary_penalty(prey_pos[0].abs()).sum(0)
        return torch.cat(((CATCH_REWARD * caught).expand(PREDATOR_ROWS, -1), prey[None]), 0)
