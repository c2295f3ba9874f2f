"""The batched engine against mpe2 itself: whole 25-step rollouts from the fixed configurations, never
re-synchronised, observations and rewards equal to 1e-6 in float64. One reference rollout per scenario takes
every kind of action, each on its own configurations (`tests.mpe2_rollout.make_actions`)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from arena.configs import load
from arena.configs.reference import mpe2_env
from arena.envs import make
from arena.scenarios import ENGINE_NAMES, NAMES, get
from tests.mpe2_rollout import KINDS, engine_rollout, make_actions, reference_count, rollout

NUM_CONFIGS = 100
STEPS = 25


@pytest.mark.parametrize("name", ENGINE_NAMES)
def test_rollout_matches_mpe2(name: str) -> None:
    spec = get(name)
    n = reference_count(name, NUM_CONFIGS)
    configs = load(name)[:n]
    actions = make_actions("every", n, STEPS, spec.num_agents, max(spec.act_dims), seed=ENGINE_NAMES.index(name))
    ref_obs, ref_rewards, ref_public = rollout(mpe2_env(name), configs, actions)
    env = make(name, n, dtype=torch.float64)
    obs, rewards = engine_rollout(env, configs, actions)
    # float64 torch against float64 numpy: measured within 3.4e-10 (predator-prey), where every action moved by
    # a few float64 ulps, as another CPU's kernels would round, moves a rollout by under 1e-12; so 1e-6 holds on
    # any CPU, and still fails a damping of 0.2500001 for 0.25
    for start, kind in enumerate(KINDS):
        part = slice(start, None, len(KINDS))  # the configurations that took this kind of action
        for k, agent in enumerate(spec.agents):
            np.testing.assert_allclose(obs[k][part], ref_obs[k][part], rtol=0, atol=1e-6,
                                       err_msg=f"{name} {agent} observations, {kind} actions")
            # what mpe2 hands out is the float32 rounding of the same numbers: one float32 ulp apart at most
            np.testing.assert_allclose(obs[k][part].astype(np.float32), ref_public[k][part],
                                       rtol=np.finfo(np.float32).eps, atol=1e-6, err_msg=f"{name} {agent} {kind}")
        np.testing.assert_allclose(rewards[part], ref_rewards[part], rtol=0, atol=1e-6,
                                   err_msg=f"{name} rewards, {kind} actions")


def test_rollouts_are_not_trivial() -> None:
    """The differential test would be hollow if nothing moved or nothing was rewarded: check that it exercises
    contacts, catches, the boundary penalty, speed limits and the crypto zero-message rule."""
    configs = load("predator-prey")[:NUM_CONFIGS]
    actions = make_actions("corners", NUM_CONFIGS, STEPS, 4, 5, seed=NAMES.index("predator-prey"))
    env = make("predator-prey", NUM_CONFIGS, dtype=torch.float64)
    _, rewards = engine_rollout(env, configs, actions)
    assert (rewards[..., 0] >= 10).any(), "no predator ever caught the prey"
    assert ((rewards[..., 3] % 10) != 0).any(), "the prey never met the boundary penalty"
    env.reset(configs)
    for t in range(STEPS):
        env.step(torch.as_tensor(actions[:, t]))
    speed = env.state.agent_vel.square().sum(1).sqrt()
    assert torch.isclose(speed[:3], torch.tensor(1.0, dtype=torch.float64)).any(), "no predator at its speed limit"
    crypto = make("covert-communication", 1, dtype=torch.float64)
    crypto.reset(load("covert-communication")[:1])
    silent_eve = torch.tensor([[[0.0] * 4, [1.0, 0, 0, 0], [0, 1.0, 0, 0]]], dtype=torch.float64)
    reward = crypto.step(silent_eve).rewards
    assert reward["eve_0"].item() == 0.0  # Eve's all-zero message is not scored


def test_world_communication_rollouts_are_not_trivial() -> None:
    """The forests hide (a predator sees zeros for another agent), prey eat food and are caught, and only the leader
    speaks: the differential test exercises each."""
    n = NUM_CONFIGS
    configs = load("world-communication")[:n]
    spec = get("world-communication")
    env = make("world-communication", n, dtype=torch.float64)
    obs, rewards = engine_rollout(env, configs, make_actions("corners", n, STEPS, spec.num_agents, 9, seed=1))
    others = obs[1][..., 14:24].reshape(n, STEPS + 1, 5, 2)  # adversary_0's view of the five other agents
    assert (others == 0).all(-1).any(), "no agent was ever hidden"
    assert (rewards[..., 4:] > 0).any(), "no prey ever ate"
    assert (rewards[..., 0] >= 5).any(), "no prey was ever caught"
    assert env.state is not None and (env.state.comm[1:] == 0).all() and (env.state.comm[0] != 0).any()


@pytest.mark.parametrize("name", ENGINE_NAMES)
def test_float32_tracks_float64(name: str) -> None:
    spec = get(name)
    configs = load(name)[:NUM_CONFIGS]
    actions = make_actions("uniform", NUM_CONFIGS, STEPS, spec.num_agents, max(spec.act_dims))
    obs64, rewards64 = engine_rollout(make(name, NUM_CONFIGS, dtype=torch.float64), configs, actions)
    obs32, rewards32 = engine_rollout(make(name, NUM_CONFIGS, dtype=torch.float32), configs, actions)
    # float32 rounding over 25 steps, which another CPU's kernels change: measured up to 2.1e-5 (predator-prey),
    # and up to 5.1e-5 with every action moved by one float32 ulp to simulate other kernels: 20x below 1e-3
    for a, b in zip(obs32, obs64, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-3)
    np.testing.assert_allclose(rewards32, rewards64, rtol=0, atol=1e-3)


@pytest.mark.parametrize("name", ENGINE_NAMES)
def test_compiled_step_equals_eager(name: str) -> None:
    spec = get(name)
    n = 64
    configs = load(name)[:n]
    actions = make_actions("corners", n, STEPS, spec.num_agents, max(spec.act_dims))
    eager_obs, eager_rewards = engine_rollout(make(name, n, dtype=torch.float64), configs, actions)
    compiled_obs, compiled_rewards = engine_rollout(make(name, n, dtype=torch.float64, compile=True), configs,
                                                    actions)
    # generated code rounds differently from eager (its own fusions and vector widths per CPU), by ulps of float64
    # that 25 steps grow to 9e-16 here; 1e-9 leaves any CPU's rounding a wide margin
    for a, b in zip(compiled_obs, eager_obs, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    np.testing.assert_allclose(compiled_rewards, eager_rewards, rtol=0, atol=1e-9)
