"""World communication: mpe2 `simple_world_comm_v3` (a leader and other predators, prey, obstacles, food, forests).

Agents in mpe2 order: the leader `leadadversary_0`, the other predators `adversary_*`, then the prey `agent_*`;
landmarks: the obstacles (which collide), the food, then the forests. As in predator-prey, the paper's mapping
makes the slower predators the normal team and the faster prey the adversary. Only the leader speaks (a 4-entry
message, Box(9) = 5 moves then the message, Discrete(20)); everyone moves and collides with everyone and with the
obstacles. Forests hide: an agent sees another's position (and a prey's velocity) only when both are in a common
forest, or neither is in any forest, or it is the leader; otherwise it sees zeros.

Observation of a predator (the leader too): [self_vel, self_pos, landmark_rel_pos per landmark, other_rel_pos per
other agent, the velocity of every prey, in_forest per forest (+1 / -1), the leader's message]; of a prey: the same
without the message, the forests before the velocities of the other prey. Rewards: a prey gets -5 per predator
touching it, minus twice the boundary penalty per coordinate, +2 per food it touches and -0.05 times its distance
to the nearest food (+0.05 in the 2018 world); a predator -0.1 times its distance to the nearest prey and +5 per
touching predator-prey pair.
"""

from __future__ import annotations

import torch
from torch import Tensor

from arena.physics import Bodies
from arena.profiles import Profile
from arena.scenarios.base import Rules, ScenarioSpec, WorldState, distance, off_diagonal, relative_to_others
from arena.scenarios.predator_prey import boundary_penalty

DIM_C = 4
FOREST_SIZE = 0.3
FOOD_SIZE = 0.03
SIZES = {"num_good": 2, "num_adversaries": 4, "num_obstacles": 1, "num_food": 2, "num_forests": 2}  # mpe2's


def make_spec(num_good: int, num_adversaries: int, num_obstacles: int, num_food: int,
              num_forests: int) -> ScenarioSpec:
    predators = ("leadadversary_0", *(f"adversary_{i}" for i in range(num_adversaries - 1)))
    prey = tuple(f"agent_{i}" for i in range(num_good))
    agents = num_adversaries + num_good
    landmarks = num_obstacles + num_food + num_forests
    common = 4 + 2 * landmarks + 2 * (agents - 1) + num_forests
    sizes = {"num_good": num_good, "num_adversaries": num_adversaries, "num_obstacles": num_obstacles,
             "num_food": num_food, "num_forests": num_forests}
    return ScenarioSpec(
        name="world-communication",
        mpe2_id="simple_world_comm_v3",
        title="World communication",
        agents=(*predators, *prey),
        normal_team=predators,
        adversary_team=prey,
        obs_dims=(common + 2 * num_good + DIM_C,) * num_adversaries + (common + 2 * (num_good - 1),) * num_good,
        num_landmarks=landmarks,
        landmark_range=0.9,
        has_goal=False,
        has_key=False,
        dim_c=DIM_C,
        speaks=(True,) + (False,) * (agents - 1),
        bodies=Bodies(
            agent_size=(0.075,) * num_adversaries + (0.045,) * num_good,
            landmark_size=(0.2,) * num_obstacles + (FOOD_SIZE,) * num_food + (FOREST_SIZE,) * num_forests,
            agent_collide=(True,) * agents,
            landmark_collide=(True,) * num_obstacles + (False,) * (num_food + num_forests),
            movable=(True,) * agents,
            accel=(3.0,) * num_adversaries + (4.0,) * num_good,
            max_speed=(1.0,) * num_adversaries + (1.3,) * num_good,
        ),
        sizes=tuple((name, value) for name, value in sizes.items() if value != SIZES[name]),
        landmarks_drawn_again=num_food + num_forests,
    )


SPEC = make_spec(**SIZES)


class WorldCommunicationRules(Rules):
    spec = SPEC
    sizes = SIZES
    make_spec = staticmethod(make_spec)

    def __init__(self, spec: ScenarioSpec, profile: Profile, dtype: torch.dtype, device: torch.device) -> None:
        super().__init__(spec, profile, dtype, device)
        self.predators = len(spec.normal_team)  # rows 0 .. predators - 1, the leader first; the prey follow
        size = spec.bodies.agent_size
        self.catch_dist = size[0] + size[-1]
        self.agent_size = self.constant(size)[:, None, None]  # (N, 1, 1)
        sizes = {**SIZES, **dict(spec.sizes)}
        self.first_food = sizes["num_obstacles"]
        self.first_forest = self.first_food + sizes["num_food"]

    def observe(self, state: WorldState) -> tuple[Tensor, ...]:
        pos, vel = state.agent_pos, state.agent_vel
        agents, batch, p = pos.shape[0], pos.shape[-1], self.predators
        forests = state.landmark_pos[self.first_forest:]
        in_forest = distance(pos[:, None], forests[None]) < self.agent_size + FOREST_SIZE  # (N, Fo, B)
        in_any = in_forest.any(1)  # (N, B)
        visible = (in_forest[:, None] & in_forest[None]).any(2) | (~in_any[:, None] & ~in_any[None])  # [a, o]
        visible = torch.cat((torch.ones_like(visible[:1]), visible[1:]))  # the leader sees everyone
        seen = off_diagonal(visible)  # (N, N - 1, B)
        others = torch.where(seen[:, :, None], relative_to_others(pos), 0.0).reshape(agents, -1, batch)
        prey_vel = torch.where(visible[:, p:, None], vel[None, p:], 0.0)  # (N, G, 2, B)
        forest_flag = in_forest.to(pos.dtype) * 2 - 1
        landmarks = (state.landmark_pos[None] - pos[:, None]).reshape(agents, -1, batch)
        common = torch.cat((vel, pos, landmarks, others), 1)
        heard = state.comm[:1].expand(p, -1, -1)
        predator_obs = torch.cat((common[:p], prey_vel[:p].reshape(p, -1, batch), forest_flag[:p], heard), 1)
        good = agents - p
        other_prey_vel = off_diagonal(prey_vel[p:]).reshape(good, -1, batch)
        prey_obs = torch.cat((common[p:], forest_flag[p:], other_prey_vel), 1)
        return (*predator_obs, *prey_obs)

    def reward(self, state: WorldState) -> Tensor:
        pos, p = state.agent_pos, self.predators
        gap = distance(pos[:p, None], pos[None, p:])  # (A, G, B)
        caught = (gap < self.catch_dist).to(pos.dtype)
        food = state.landmark_pos[self.first_food:self.first_forest]
        food_gap = distance(pos[p:, None], food[None])  # (G, F, B)
        food_sign = 1.0 if self.profile.food_distance_bonus else -1.0  # the 2018 scenario's sign, and mpe2's
        prey = (-5 * caught.sum(0) - 2 * boundary_penalty(pos[p:].abs()).sum(1)
                + 2 * (food_gap < self.spec.bodies.agent_size[-1] + FOOD_SIZE).to(pos.dtype).sum(1)
                + food_sign * 0.05 * food_gap.min(1).values)
        predators = -0.1 * gap.min(1).values + 5 * caught.sum((0, 1))
        return torch.cat((predators, prey), 0)
