"""Predator-prey: mpe2 `simple_tag_v3` (by default 3 predators, 1 prey, 2 obstacles).

The paper's normal team is the slower predators (mpe2's "adversary_*"); its adversary is the faster prey
(mpe2's "agent_*"). mpe2's `num_adversaries`, `num_good` and `num_obstacles` set the sizes. Observation of every
agent: [self_vel, self_pos, obstacle_rel_pos per obstacle, other_rel_pos per other agent, the velocity of every
prey but itself].
"""

from __future__ import annotations

import torch
from torch import Tensor

from arena.physics import Bodies
from arena.profiles import Profile
from arena.scenarios.base import Rules, ScenarioSpec, WorldState, distance, off_diagonal, relative_to_others

CATCH_REWARD = 10.0
SIZES = {"num_good": 1, "num_adversaries": 3, "num_obstacles": 2}  # mpe2's simple_tag_v3 defaults


def make_spec(num_good: int, num_adversaries: int, num_obstacles: int) -> ScenarioSpec:
    predators = tuple(f"adversary_{i}" for i in range(num_adversaries))
    prey = tuple(f"agent_{i}" for i in range(num_good))
    agents = num_adversaries + num_good
    common = 4 + 2 * num_obstacles + 2 * (agents - 1)  # own velocity and position, obstacles, other agents
    sizes = {"num_good": num_good, "num_adversaries": num_adversaries, "num_obstacles": num_obstacles}
    return ScenarioSpec(
        name="predator-prey",
        mpe2_id="simple_tag_v3",
        title="Predator-prey",
        agents=(*predators, *prey),
        normal_team=predators,
        adversary_team=prey,
        obs_dims=(common + 2 * num_good,) * num_adversaries + (common + 2 * (num_good - 1),) * num_good,
        num_landmarks=num_obstacles,
        landmark_range=0.9,
        has_goal=False,
        has_key=False,
        dim_c=0,
        speaks=(False,) * agents,
        bodies=Bodies(
            agent_size=(0.075,) * num_adversaries + (0.05,) * num_good,
            landmark_size=(0.2,) * num_obstacles,
            agent_collide=(True,) * agents,
            landmark_collide=(True,) * num_obstacles,
            movable=(True,) * agents,
            accel=(3.0,) * num_adversaries + (4.0,) * num_good,
            max_speed=(1.0,) * num_adversaries + (1.3,) * num_good,
        ),
        sizes=tuple((name, value) for name, value in sizes.items() if value != SIZES[name]),
    )


SPEC = make_spec(**SIZES)


def boundary_penalty(x: Tensor) -> Tensor:
    """mpe2's `bound` on |coordinate|: 0 below 0.9, linear to 1 below 1.0, then min(exp(2x - 2), 10)."""
    outside = torch.clamp(torch.exp(2 * x - 2), max=10.0)
    return torch.where(x < 0.9, 0.0, torch.where(x < 1.0, (x - 0.9) * 10, outside))


class PredatorPreyRules(Rules):
    spec = SPEC
    sizes = SIZES
    make_spec = staticmethod(make_spec)

    def __init__(self, spec: ScenarioSpec, profile: Profile, dtype: torch.dtype, device: torch.device) -> None:
        super().__init__(spec, profile, dtype, device)
        self.predators = len(spec.normal_team)  # rows 0 .. predators - 1; the prey follow
        self.catch_dist = spec.bodies.agent_size[0] + spec.bodies.agent_size[-1]

    def observe(self, state: WorldState) -> tuple[Tensor, ...]:
        pos, vel = state.agent_pos, state.agent_vel
        agents, batch = pos.shape[0], pos.shape[-1]
        obstacles = (state.landmark_pos[None] - pos[:, None]).reshape(agents, 2 * self.spec.num_landmarks, batch)
        others = relative_to_others(pos).reshape(agents, 2 * (agents - 1), batch)
        common = torch.cat((vel, pos, obstacles, others), 1)
        prey_vel = vel[self.predators:]  # (G, 2, B)
        good = prey_vel.shape[0]
        seen_by_predators = prey_vel.reshape(1, 2 * good, batch).expand(self.predators, -1, -1)
        seen_by_prey = off_diagonal(prey_vel[None].expand(good, -1, -1, -1)).reshape(good, 2 * (good - 1), batch)
        return (*torch.cat((common[:self.predators], seen_by_predators), 1),
                *torch.cat((common[self.predators:], seen_by_prey), 1))

    def reward(self, state: WorldState) -> Tensor:
        pos = state.agent_pos
        # caught[a, g]: predator a touches prey g
        caught = (distance(pos[:self.predators, None], pos[None, self.predators:]) < self.catch_dist).to(pos.dtype)
        predators = (CATCH_REWARD * caught.sum((0, 1)))[None].expand(self.predators, -1)
        prey = -CATCH_REWARD * caught.sum(0) - boundary_penalty(pos[self.predators:].abs()).sum(1)
        return torch.cat((predators, prey), 0)
