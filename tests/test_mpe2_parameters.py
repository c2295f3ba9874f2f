"""mpe2's constructor parameters on the engine and its PettingZoo view: discrete actions, scenario parameters
(sizes, local_ratio) and max_cycles, against mpe2 itself over whole seeded rollouts (float64 to 1e-6, as
tests/test_exactness.py)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from pettingzoo.test import parallel_api_test

from arena.configs import ConfigSetError, load
from arena.configs.reference import generate, mpe2_env
from arena.envs import make, to_pettingzoo
from arena.scenarios import ENGINE_NAMES, get, spec_with
from tests.mpe2_rollout import engine_rollout, make_actions, reference_count, rollout

# discrete actions uniform over each agent's Discrete(n): 50 configurations x 25 steps draw each action of the
# widest space (cooperative reference's 50) about 25 times
NUM_CONFIGS = 50
# a size parameter changes every configuration's entities, so half as many still fail a planted size bug
SIZED_CONFIGS = 50
STEPS = 25
# scenario parameters away from mpe2's defaults, with the fewest and more of every kind of entity
SETTINGS = [
    ("predator-prey", {"num_good": 2, "num_adversaries": 4, "num_obstacles": 3}),
    ("predator-prey", {"num_good": 3, "num_adversaries": 1, "num_obstacles": 1}),
    ("physical-deception", {"N": 1}),
    ("physical-deception", {"N": 4}),
    ("cooperative-navigation", {"N": 5, "local_ratio": 0.2}),
    ("cooperative-navigation", {"N": 2, "local_ratio": 1.0}),
    ("cooperative-reference", {"local_ratio": 0.0}),
    ("cooperative-reference", {"local_ratio": 1.0}),
    ("world-communication", {"num_good": 1, "num_adversaries": 1, "num_obstacles": 2, "num_food": 1,
                             "num_forests": 1}),
    ("world-communication", {"num_good": 3, "num_adversaries": 2, "num_obstacles": 1, "num_food": 3,
                             "num_forests": 3}),
]


def discrete_actions(n: int, steps: int, counts: tuple[int, ...], seed: int) -> np.ndarray:
    """(n, steps, agents) int64, each agent's uniform over its Discrete(count)."""
    return np.random.default_rng(seed).integers(0, counts, (n, steps, len(counts)))


def assert_rollouts_match(reference: Any, env: Any, configs: Any, actions: np.ndarray, what: str) -> float:
    """The engine's float64 rollout against mpe2's; returns the worst absolute difference."""
    ref_obs, ref_rewards, _ = rollout(reference, configs, actions)
    obs, rewards = engine_rollout(env, configs, actions)
    # discrete action k is mpe2's one-hot force, the same arithmetic as a continuous corner action, so the
    # continuous differential test's bound carries over: measured within 1e-9, 1e-6 on any CPU
    worst = 0.0
    for k, agent in enumerate(env.agents):
        np.testing.assert_allclose(obs[k], ref_obs[k], rtol=0, atol=1e-6, err_msg=f"{what} {agent} observations")
        worst = max(worst, float(np.abs(obs[k] - ref_obs[k]).max()))
    np.testing.assert_allclose(rewards, ref_rewards, rtol=0, atol=1e-6, err_msg=f"{what} rewards")
    return max(worst, float(np.abs(rewards - ref_rewards).max()))


@pytest.mark.parametrize("name", ENGINE_NAMES)
def test_discrete_rollout_matches_mpe2(name: str) -> None:
    spec = get(name)
    n = reference_count(name, NUM_CONFIGS)
    configs = load(name)[:n]
    actions = discrete_actions(n, STEPS, spec.action_counts, seed=ENGINE_NAMES.index(name))
    env = make(name, n, dtype=torch.float64, continuous_actions=False)
    assert_rollouts_match(mpe2_env(name, continuous_actions=False), env, configs, actions, f"{name} discrete")


@pytest.mark.parametrize(("name", "parameters"), SETTINGS)
@pytest.mark.parametrize("continuous", [True, False])
def test_sized_rollout_matches_mpe2(name: str, parameters: dict[str, Any], continuous: bool) -> None:
    n = reference_count(name, SIZED_CONFIGS)
    sizes = {key: value for key, value in parameters.items() if key != "local_ratio"}
    configs = generate(name, n, sizes=sizes)  # mpe2's reset(seed=i) at these sizes
    env = make(name, n, dtype=torch.float64, continuous_actions=continuous, **parameters)
    reference = mpe2_env(name, continuous_actions=continuous, parameters=parameters)
    assert reference.possible_agents == env.agents
    assert env.obs_dims == {agent: reference.observation_space(agent).shape[0] for agent in env.agents}
    spec = env.spec
    if continuous:
        actions = make_actions("corners", n, STEPS, spec.num_agents, max(spec.act_dims), seed=1)
    else:
        actions = discrete_actions(n, STEPS, spec.action_counts, seed=1)
    assert_rollouts_match(reference, env, configs, actions, f"{name} {parameters}")
    _, rewards = engine_rollout(env, configs, actions)
    if name == "predator-prey":  # every prey may be caught, by several predators at once
        prey = rewards[..., sizes["num_adversaries"]:]
        assert (prey <= -10).any() and (rewards[..., 0] >= 10).any()
    if name == "cooperative-navigation" and parameters["local_ratio"] == 1.0:  # own rewards only: touches
        assert (rewards <= -1).any()
    elif name == "cooperative-navigation":  # agents touch, so their rewards differ
        assert (rewards != rewards[..., :1]).any()
    if name == "cooperative-reference":  # shared rewards only at 0, each its own at 1
        assert bool((rewards[..., 0] == rewards[..., 1]).all()) == (parameters["local_ratio"] == 0.0)


def test_discrete_actions_are_mpe2s_moves_in_both_profiles() -> None:
    """k = 1..4 pushes -x, +x, -y, +y in mpe2 and in the 2018 world (its discrete_action_input), though the 2018
    world reads a Box action's movement with the opposite sign."""
    configs = load("keep-away")[:1]
    for profile in ("mpe2", "mpe-2018"):
        for k, direction in enumerate([(0, 0), (-1, 0), (1, 0), (0, -1), (0, 1)]):
            env = make("keep-away", 1, profile=profile, dtype=torch.float64, continuous_actions=False)
            env.reset(configs)
            env.step(torch.full((1, 2), k))
            assert env.state is not None
            velocity = env.state.agent_vel[1, :, 0].numpy()
            np.testing.assert_array_equal(np.sign(velocity), direction, err_msg=f"{profile} action {k}")


def test_discrete_actions_are_checked() -> None:
    env = make("predator-prey", 4, dtype=torch.float64, continuous_actions=False)
    env.reset(load("predator-prey")[:4])
    with pytest.raises(ValueError, match=r"agent_0 is outside Discrete\(5\)"):
        env.step(torch.tensor([[0, 1, 2, 5]] * 4))
    with pytest.raises(ValueError, match="adversary_0 is outside"):
        env.step(torch.tensor([[-1, 1, 2, 3]] * 4))
    with pytest.raises(ValueError, match="discrete actions are integers"):
        env.step(torch.zeros(4, 4, dtype=torch.float64))
    with pytest.raises(ValueError, match="shape"):
        env.step(torch.zeros(4, 4, 5, dtype=torch.int64))
    step = env.step({agent: torch.full((4,), 4) for agent in env.agents})  # a dict of (B,) integers
    assert step.obs["agent_0"].shape == (4, 14)
    view = to_pettingzoo("predator-prey", seed=0)
    view.reset()
    with pytest.raises(ValueError, match="integer of Discrete"):
        view.step(dict.fromkeys(view.agents, 1.0))


def test_max_cycles() -> None:
    env = make("keep-away", 3, max_cycles=7)
    env.reset()
    actions = torch.zeros(3, 2, 5)
    truncated = [bool(env.step(actions).truncated.all()) for _ in range(7)]
    assert truncated == [False] * 6 + [True]
    with pytest.raises(RuntimeError, match="after 7 steps"):
        env.step(actions)


@pytest.mark.parametrize("name", ENGINE_NAMES)
def test_view_defaults_are_mpe2s(name: str) -> None:
    view, reference = to_pettingzoo(name, seed=0), mpe2_env(name, continuous_actions=False)
    for agent in view.possible_agents:
        assert view.action_space(agent) == reference.action_space(agent)  # Discrete(5), or (4) in crypto
    parallel_api_test(view, num_cycles=100)
    view, reference = to_pettingzoo(name, seed=0, continuous_actions=True), mpe2_env(name)
    for agent in view.possible_agents:
        assert view.action_space(agent) == reference.action_space(agent)


@pytest.mark.parametrize(("name", "parameters"), SETTINGS[::2])
def test_sized_view_follows_mpe2(name: str, parameters: dict[str, Any]) -> None:
    """mpe2's call, unchanged: a seeded discrete episode at other sizes, with mpe2's max_cycles."""
    view = to_pettingzoo(name, max_cycles=40, **parameters)
    reference = mpe2_env(name, max_cycles=40, continuous_actions=False, parameters=parameters)
    parallel_api_test(to_pettingzoo(name, seed=0, **parameters), num_cycles=50)
    assert view.possible_agents == reference.possible_agents
    assert view.state_space.shape == reference.state_space.shape
    rng = np.random.default_rng(4)
    obs, _ = view.reset(seed=77)
    expected, _ = reference.reset(seed=77)
    steps = 0
    while reference.agents:  # float32 hand-outs of float64 worlds: one float32 ulp (tests/test_pettingzoo.py)
        for agent in view.possible_agents:
            np.testing.assert_allclose(obs[agent], expected[agent], atol=1e-6)
        actions = {agent: int(rng.integers(view.action_space(agent).n)) for agent in view.agents}
        obs, rewards, _, truncations, _ = view.step(actions)
        expected, expected_rewards, _, expected_truncations, _ = reference.step(actions)
        assert truncations == expected_truncations
        for agent in rewards:
            assert rewards[agent] == pytest.approx(expected_rewards[agent], abs=1e-5)
        steps += 1
    assert steps == 40 and view.agents == []


def test_sized_frames_are_mpe2s() -> None:
    sizes = {"num_good": 2, "num_obstacles": 1}
    view = to_pettingzoo("predator-prey", render_mode="rgb_array", dynamic_rescaling=False, **sizes)
    reference = mpe2_env("predator-prey", render_mode="rgb_array", continuous_actions=False,
                         dynamic_rescaling=False, parameters=sizes)
    view.reset(seed=5)
    reference.reset(seed=5)
    for _ in range(3):
        assert np.any(view.render() != reference.render(), axis=-1).mean() <= 1e-4  # as test_frames_are_mpe2s
        actions = {agent: 2 for agent in view.agents}
        view.step(actions)
        reference.step(actions)


def test_unknown_keywords_are_one_line_errors() -> None:
    with pytest.raises(TypeError, match=r"make\(\) got an unexpected keyword argument 'N'; it accepts .*"
                                        r"max_cycles, continuous_actions, and predator-prey's num_good, "
                                        r"num_adversaries, num_obstacles$"):
        make("predator-prey", N=3)
    with pytest.raises(TypeError, match=r"'render_mode'; it accepts num_envs, .*, and physical-deception's N$"):
        make("physical-deception", render_mode="human")
    with pytest.raises(TypeError, match=r"to_pettingzoo\(\) .* 'local_ratio'; it accepts profile, seed, device, "
                                        r"render_mode, max_cycles, continuous_actions, dynamic_rescaling$"):
        to_pettingzoo("keep-away", local_ratio=0.5)
    with pytest.raises(ValueError, match="num_good must be a positive integer"):
        make("predator-prey", num_good=0)
    with pytest.raises(ValueError, match=r"local_ratio must be a number in \[0, 1\]"):
        make("cooperative-navigation", local_ratio=1.5)
    with pytest.raises(TypeError, match=r"'local_ratio'; it accepts .*, and predator-prey's num_good"):
        make("predator-prey", local_ratio=0.5)
    with pytest.raises(ValueError, match="dynamic_rescaling must be True or False"):
        to_pettingzoo("keep-away", dynamic_rescaling="yes")


def test_sized_configurations(tmp_path: Path) -> None:
    spec = spec_with("physical-deception", {"N": 3})
    assert (spec.agents, spec.num_landmarks, spec.sizes) == (("adversary_0", "agent_0", "agent_1", "agent_2"), 3,
                                                             (("N", 3),))
    assert spec_with("physical-deception", {"N": 2}) is get("physical-deception")
    configs = generate("physical-deception", 4, sizes={"N": 3})
    assert configs[1:3].sizes == (("N", 3),)
    # the shipped set's hash is not that of the same arrays at other sizes
    default = load("physical-deception")[:4]
    assert configs.sha256 != generate("physical-deception", 4).sha256 == default.sha256
    with pytest.raises(ValueError, match="sizes"):
        make("physical-deception", 4).reset(configs)
    with pytest.raises(ConfigSetError, match="default sizes"):
        configs.save(tmp_path / "sized.npz")


def test_scenarios_whose_agents_act_with_different_widths_train() -> None:
    from agents.training import TrainConfig

    assert TrainConfig("simple_world_comm").scenario == "world-communication"
    assert TrainConfig("simple_speaker_listener").scenario == "cooperative-communication"
    assert TrainConfig("simple_spread").scenario == "cooperative-navigation"  # a cooperative scenario trains
