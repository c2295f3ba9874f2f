"""The single-world PettingZoo view passes PettingZoo's own API test and behaves like mpe2's env."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from arena.configs import load
from arena.configs.reference import impose, mpe2_env
from arena.envs import to_pettingzoo
from arena.scenarios import NAMES


@pytest.mark.parametrize("name", NAMES)
def test_parallel_api(name: str) -> None:
    parallel_api_test(to_pettingzoo(name, seed=0), num_cycles=100)


@pytest.mark.parametrize("name", NAMES)
def test_view_follows_mpe2(name: str) -> None:
    view, reference = to_pettingzoo(name), mpe2_env(name)
    configs = load(name)
    rng = np.random.default_rng(0)
    obs, _ = view.reset(options={"configs": configs[42]})
    expected = impose(reference, configs, 42)
    for _ in range(25):
        for agent in view.possible_agents:
            assert obs[agent].dtype == np.float32
            np.testing.assert_allclose(obs[agent], expected[agent], atol=1e-6)
        actions = {agent: rng.uniform(0, 1, view.action_space(agent).shape).astype(np.float32)
                   for agent in view.agents}
        obs, rewards, terminations, truncations, _ = view.step(actions)
        expected, expected_rewards, _, expected_truncations, _ = reference.step(actions)
        assert truncations == expected_truncations and not any(terminations.values())
        for agent in rewards:
            assert rewards[agent] == pytest.approx(expected_rewards[agent], abs=1e-5)
    assert view.agents == [] and reference.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        view.step({})


def test_seeded_resets_repeat() -> None:
    first, _ = to_pettingzoo("predator-prey").reset(seed=3)
    again, _ = to_pettingzoo("predator-prey").reset(seed=3)
    for agent in first:
        np.testing.assert_array_equal(first[agent], again[agent])
