"""Property-based check of one step from arbitrary states (overlapping bodies, high speeds, any actions),
which the fixed configurations rarely reach: engine and mpe2 agree to 1e-9 in float64."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from arena.configs import load
from arena.configs.reference import impose, mpe2_env
from arena.envs import make
from arena.scenarios import get
from tests import mpe2_rollout  # noqa: F401 (silences mpe2's out-of-bound warnings for float64 actions)

coordinates = st.floats(-1.6, 1.6, allow_nan=False, width=64)
velocities = st.floats(-2.0, 2.0, allow_nan=False, width=64)
unit = st.floats(0.0, 1.0, allow_nan=False, width=64)


@pytest.mark.parametrize("name", ["predator-prey", "keep-away", "physical-deception"])
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_one_step_from_any_state(name: str, data: st.DataObject) -> None:
    spec = get(name)
    n, num_landmarks = spec.num_agents, spec.num_landmarks
    agent_pos = data.draw(arrays(np.float64, (n, 2), elements=coordinates))
    if data.draw(st.booleans()):  # pile two bodies almost on top of each other: deep penetration
        agent_pos[1] = agent_pos[0] + data.draw(arrays(np.float64, 2, elements=st.floats(-0.02, 0.02)))
    agent_vel = data.draw(arrays(np.float64, (n, 2), elements=velocities))
    landmark_pos = data.draw(arrays(np.float64, (num_landmarks, 2), elements=coordinates))
    actions = data.draw(arrays(np.float64, (n, spec.act_dim), elements=unit))
    entities = np.concatenate((agent_pos, landmark_pos))
    gaps = np.linalg.norm(entities[:, None] - entities[None], axis=-1) + np.eye(len(entities))
    if gaps.min() == 0.0:
        return  # coincident bodies divide by zero in mpe2 too

    template = load(name)[:1]
    reference = mpe2_env(name)
    impose(reference, template, 0)
    world = reference.unwrapped.world
    for agent, pos, vel in zip(world.agents, agent_pos, agent_vel, strict=True):
        agent.state.p_pos, agent.state.p_vel = pos.copy(), vel.copy()
    for landmark, pos in zip(world.landmarks, landmark_pos, strict=True):
        landmark.state.p_pos = pos.copy()
    _, ref_rewards, *_ = reference.step({a: actions[k] for k, a in enumerate(spec.agents)})

    env = make(name, 1, dtype=torch.float64)
    env.reset(template)
    env.state = env.state._replace(  # the engine's layout is (entity, coordinate, world)
        agent_pos=torch.tensor(agent_pos)[..., None],
        agent_vel=torch.tensor(agent_vel)[..., None],
        landmark_pos=torch.tensor(landmark_pos)[..., None],
    )
    step = env.step(torch.tensor(actions)[None])
    # one float64 step: torch and numpy round apart by float64 ulps (measured at most 4e-13, deep contacts
    # included), whatever the CPU's kernels; 1e-9 is 2000x that
    for k, agent in enumerate(spec.agents):
        expected = reference.unwrapped.scenario.observation(world.agents[k], world)
        np.testing.assert_allclose(step.obs[agent][0].numpy(), expected, rtol=0, atol=1e-9)
        assert step.rewards[agent].item() == pytest.approx(ref_rewards[agent], abs=1e-9)
