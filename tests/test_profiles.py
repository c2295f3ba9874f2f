"""The mpe-2018 profile against mpe2 patched into the 2018 MPE, and each of its differences shown to matter.

The patches below are the 2018 world as openai/multiagent-particle-envs has it: velocity updated before position, the
movement sign flipped, the physical-deception adversary rewarded with minus the squared distance, actions passed
through without mpe2's clipping wrapper, every agent of a collaborative world given the sum of all rewards, and the
reference agents rewarded with minus the squared distance without mpe2's local_ratio, the world-communication
prey rewarded, not penalised, for their distance to the nearest food, and the cooperative-navigation agents given the
landmark term and every contact, their own included, without the local_ratio mix.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest
import torch
from mpe2._mpe_utils import core, simple_env
from mpe2.simple_adversary import simple_adversary
from mpe2.simple_reference import simple_reference
from mpe2.simple_spread import simple_spread
from mpe2.simple_world_comm import simple_world_comm
from pettingzoo.utils.wrappers import BaseWrapper, ClipOutOfBoundsWrapper

from arena.configs import load
from arena.configs.reference import mpe2_env
from arena.envs import make
from arena.profiles import PROFILES, get_profile
from arena.scenarios import NAMES, get
from tests.mpe2_rollout import engine_rollout, make_actions, reference_count, rollout

NUM_CONFIGS = 100
# the paper's four and the others, whose 2018 world the profile reproduces
PROFILED = [*NAMES, "simple", "cooperative-communication", "cooperative-reference", "cooperative-navigation",
            "world-communication"]
MOVING = [name for name in PROFILED if any(get(name).bodies.movable)]


def integrate_2018(world: core.World, p_force: list) -> None:
    for i, entity in enumerate(world.entities):
        if not entity.movable:
            continue
        entity.state.p_vel = entity.state.p_vel * (1 - world.damping)
        if p_force[i] is not None:
            entity.state.p_vel += (p_force[i] / entity.mass) * world.dt
        if entity.max_speed is not None:
            speed = np.sqrt(np.square(entity.state.p_vel[0]) + np.square(entity.state.p_vel[1]))
            if speed > entity.max_speed:
                entity.state.p_vel = entity.state.p_vel / speed * entity.max_speed
        entity.state.p_pos += entity.state.p_vel * world.dt


@pytest.fixture
def mpe_2018(monkeypatch: pytest.MonkeyPatch) -> None:
    set_action = simple_env.SimpleEnv._set_action

    def set_action_2018(self, action, agent, action_space, time=None) -> None:
        set_action(self, action, agent, action_space, time)
        if agent.movable:
            agent.action.u = -agent.action.u  # u = [a1 - a2, a3 - a4] * accel

    def squared_adversary_reward(self, agent, world) -> float:
        return -np.sum(np.square(agent.state.p_pos - agent.goal_a.state.p_pos))

    def squared_reference_reward(self, agent, world) -> float:
        return -np.sum(np.square(agent.goal_a.state.p_pos - agent.goal_b.state.p_pos))

    prey_reward = simple_world_comm.Scenario.agent_reward

    def prey_reward_2018(self, agent, world) -> float:  # + 0.05 x the nearest food's distance, where mpe2 has -
        nearest = min(np.sqrt(np.sum(np.square(food.state.p_pos - agent.state.p_pos))) for food in world.food)
        return prey_reward(self, agent, world) + 0.1 * nearest

    def navigation_reward_2018(self, agent, world) -> float:  # the landmark term and every contact, its own too
        return self.global_reward(world) - sum(self.is_collision(other, agent) for other in world.agents)

    execute = simple_env.SimpleEnv._execute_world_step

    def execute_2018(self) -> None:  # MultiAgentEnv.step: own rewards (no local_ratio), summed when collaborative
        execute(self)
        own = [float(self.scenario.reward(agent, self.world)) for agent in self.world.agents]
        for agent, reward in zip(self.world.agents, own, strict=True):
            self.rewards[agent.name] = float(np.sum(own)) if getattr(self.world, "collaborative", False) else reward

    monkeypatch.setattr(core.World, "integrate_state", integrate_2018)
    monkeypatch.setattr(simple_env.SimpleEnv, "_set_action", set_action_2018)
    monkeypatch.setattr(simple_adversary.Scenario, "adversary_reward", squared_adversary_reward)
    monkeypatch.setattr(simple_reference.Scenario, "reward", squared_reference_reward)
    monkeypatch.setattr(simple_env.SimpleEnv, "_execute_world_step", execute_2018)
    monkeypatch.setattr(simple_world_comm.Scenario, "agent_reward", prey_reward_2018)
    monkeypatch.setattr(simple_spread.Scenario, "reward", navigation_reward_2018)
    monkeypatch.setattr(ClipOutOfBoundsWrapper, "step", BaseWrapper.step)


@functools.cache
def reference_2018(name: str) -> tuple[list[np.ndarray], np.ndarray]:
    """The patched mpe2's rollouts of `name` under every kind of action, computed once for all the tests below (the
    reference is the same whichever profile the engine runs; only call it under the mpe_2018 fixture)."""
    assert core.World.integrate_state is integrate_2018, "the 2018 reference needs the mpe_2018 fixture"
    spec = get(name)
    n = reference_count(name, NUM_CONFIGS)
    actions = make_actions("every", n, 25, spec.num_agents, max(spec.act_dims), seed=7)
    obs, rewards, _ = rollout(mpe2_env(name), load(name)[:n], actions)
    return obs, rewards


def compare(name: str, profile) -> tuple[float, float]:
    """Largest observation and reward differences between the engine and the patched mpe2 over the rollouts."""
    spec = get(name)
    n = reference_count(name, NUM_CONFIGS)
    actions = make_actions("every", n, 25, spec.num_agents, max(spec.act_dims), seed=7)
    ref_obs, ref_rewards = reference_2018(name)
    obs, rewards = engine_rollout(make(name, n, profile=profile, dtype=torch.float64), load(name)[:n], actions)
    obs_error = max(np.abs(a - b).max() for a, b in zip(obs, ref_obs, strict=True))
    return float(obs_error), float(np.abs(rewards - ref_rewards).max())


@pytest.mark.parametrize("name", PROFILED)
def test_mpe_2018_profile_matches_the_2018_world(mpe_2018: None, name: str) -> None:
    obs_error, reward_error = compare(name, "mpe-2018")
    assert obs_error < 1e-6 and reward_error < 1e-6


@pytest.mark.parametrize(("field", "names"), [
    ("position_first", MOVING),
    ("action_sign", MOVING),
    ("squared_deception_adversary", ["physical-deception"]),
    ("clip_actions", PROFILED),
    ("shared_collaborative_reward", ["cooperative-communication", "cooperative-reference",
                                     "cooperative-navigation"]),
    ("squared_reference_reward", ["cooperative-reference"]),
    ("food_distance_bonus", ["world-communication"]),
    ("self_contact_navigation_reward", ["cooperative-navigation"]),
])
def test_each_2018_difference_matters(mpe_2018: None, field: str, names: list[str]) -> None:
    """Undo one difference and the 2018 world is no longer reproduced."""
    profile = dataclasses.replace(PROFILES["mpe-2018"], **{field: getattr(PROFILES["mpe2"], field)})
    for name in names:
        obs_error, reward_error = compare(name, profile)
        assert max(obs_error, reward_error) > 1e-3, f"{field} made no difference on {name}"


def test_profiles_by_name() -> None:
    assert get_profile("mpe2") is PROFILES["mpe2"]
    with pytest.raises(ValueError, match="mpe-2018"):
        get_profile("mpe-2017")
    assert make("keep-away", profile="mpe-2018").profile.name == "mpe-2018"
