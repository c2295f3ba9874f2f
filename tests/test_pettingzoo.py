"""The single-world PettingZoo view passes PettingZoo's own API test and behaves like mpe2's env."""

from __future__ import annotations

import multiprocessing
import pickle
import re
import types
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from pettingzoo.test import max_cycles_test, parallel_api_test, parallel_seed_test, state_test
from pettingzoo.utils.conversions import parallel_to_aec

from arena.configs import load
from arena.configs.reference import impose, mpe2_env, read_world
from arena.envs import to_pettingzoo
from arena.envs.pettingzoo_view import PettingZooView
from arena.scenarios import ENGINE_NAMES


@pytest.mark.parametrize("name", ENGINE_NAMES)
def test_parallel_api(name: str) -> None:
    parallel_api_test(to_pettingzoo(name, seed=0), num_cycles=100)


@pytest.mark.parametrize("continuous", [False, True])
@pytest.mark.parametrize("name", ENGINE_NAMES)
def test_pettingzoos_seed_max_cycles_and_state_tests(name: str, continuous: bool) -> None:
    """PettingZoo's own tests, in both action modes (each samples its own actions): the AEC ones on the view
    through PettingZoo's parallel_to_aec, as mpe2's `env()` is its parallel env converted. state_test reports
    most of what it finds as warnings, so warnings fail here."""
    def parallel_env(**kwargs: Any) -> PettingZooView:
        return to_pettingzoo(name, continuous_actions=continuous, **kwargs)

    def env(**kwargs: Any) -> Any:
        return parallel_to_aec(parallel_env(**kwargs))

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_seed_test(parallel_env)  # two unseeded views, reset(seed=42): the same episode to the bit
        max_cycles_test(types.SimpleNamespace(parallel_env=parallel_env, env=env))
        state_test(env(), parallel_env(), num_cycles=30)  # past the 25 steps of an episode


@pytest.mark.parametrize("name", ENGINE_NAMES)
def test_view_follows_mpe2(name: str) -> None:
    view, reference = to_pettingzoo(name, continuous_actions=True), mpe2_env(name)
    configs = load(name)
    rng = np.random.default_rng(0)
    obs, _ = view.reset(options={"configs": configs[42]})
    expected = impose(reference, configs, 42)
    # both sides are float64 physics (within 1e-9 of each other on any CPU, tests/test_exactness.py) handed out
    # as float32, whose rounding may then differ by one float32 ulp: under atol 1e-6 + rtol 1e-7 |x| for |x| < 64.
    # Rewards are float64 numbers, equal to about 1e-11 (ibid.), so abs=1e-5 holds on any CPU with room to spare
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


SEEDS = range(0, 3000, 15)  # 200 seeds per scenario, spread over and beyond the fixed sets' 0..2499


@pytest.mark.parametrize("name", ENGINE_NAMES)
def test_state_follows_mpe2(name: str) -> None:
    """state() and state_space as mpe2's SimpleEnv defines them, over whole episodes under the same actions."""
    view, reference = to_pettingzoo(name, continuous_actions=True), mpe2_env(name)
    assert view.metadata == reference.unwrapped.metadata  # its name too, by which PettingZoo's tests know mpe2's envs
    space, expected_space = view.state_space, reference.state_space
    assert (space.shape, space.dtype) == (expected_space.shape, expected_space.dtype)
    np.testing.assert_array_equal(space.low, expected_space.low)
    np.testing.assert_array_equal(space.high, expected_space.high)
    rng = np.random.default_rng(1)
    for seed in (0, 7, 2024):
        view.reset(seed=seed)
        reference.reset(seed=seed)
        np.testing.assert_array_equal(view.state(), reference.state())  # a reset's: exact (see below)
        while reference.agents:
            actions = {agent: rng.uniform(0, 1, view.action_space(agent).shape).astype(np.float32)
                       for agent in view.agents}
            view.step(actions)
            reference.step(actions)
            state = view.state()
            assert state.dtype == np.float32 and state.shape == expected_space.shape
            np.testing.assert_allclose(state, reference.state(), atol=1e-6)  # one float32 ulp (test above)


@pytest.mark.parametrize("name", ENGINE_NAMES)
def test_seeded_reset_is_mpe2s_world(name: str) -> None:
    """reset(seed=s) draws mpe2's world for s, and unseeded resets after it continue mpe2's stream."""
    view, reference = to_pettingzoo(name, continuous_actions=True), mpe2_env(name)
    for seed in SEEDS:  # bit for bit: a reset's observations are positions, their differences and constants (no
        # velocity yet), which IEEE arithmetic rounds the same on every CPU
        obs, _ = view.reset(seed=seed)
        expected, _ = reference.reset(seed=seed)
        for agent in view.possible_agents:
            np.testing.assert_array_equal(obs[agent], expected[agent], err_msg=f"seed {seed}, {agent}")
        # the whole world too: covert communication observes no positions
        world, state = read_world(reference, name), view.env.state
        assert state is not None
        np.testing.assert_array_equal(state.agent_pos[..., 0].numpy(), world["agent_pos"])
        np.testing.assert_array_equal(state.landmark_pos[..., 0].numpy(), world["landmark_pos"])
        assert (int(state.goal[0]), int(state.key[0])) == (world["goal"], world["key"])
    view.reset(seed=11)
    reference.reset(seed=11)
    for _ in range(5):
        obs, _ = view.reset()
        expected, _ = reference.reset()
        for agent in view.possible_agents:
            np.testing.assert_array_equal(obs[agent], expected[agent])


@pytest.mark.parametrize("name", ENGINE_NAMES)
def test_seeded_episode_follows_mpe2(name: str) -> None:
    view, reference = to_pettingzoo(name, continuous_actions=True), mpe2_env(name)
    rng = np.random.default_rng(2)
    obs, _ = view.reset(seed=123)
    expected, _ = reference.reset(seed=123)
    while reference.agents:  # tolerances as in test_view_follows_mpe2
        for agent in view.possible_agents:
            np.testing.assert_allclose(obs[agent], expected[agent], atol=1e-6)
        actions = {agent: rng.uniform(0, 1, view.action_space(agent).shape).astype(np.float32)
                   for agent in view.agents}
        obs, rewards, _, truncations, _ = view.step(actions)
        expected, expected_rewards, _, expected_truncations, _ = reference.step(actions)
        assert truncations == expected_truncations
        for agent in rewards:
            assert rewards[agent] == pytest.approx(expected_rewards[agent], abs=1e-5)


def _world(obs: dict[str, np.ndarray]) -> bytes:
    return b"".join(value.tobytes() for value in obs.values())


def test_pickled_copies_draw_their_own_worlds() -> None:
    """SuperSuit copies envs by pickling: unseeded copies must not share a stream, seeded ones must repeat."""
    env = to_pettingzoo("predator-prey")
    env.reset()
    copies = [pickle.loads(pickle.dumps(env)) for _ in range(4)]
    assert len({_world(copy.reset()[0]) for copy in copies}) == 4
    assert len({_world(copy.reset()[0]) for copy in copies}) == 4  # and their later draws too
    assert len({_world(copy.reset(seed=5)[0]) for copy in copies}) == 1
    seeded = to_pettingzoo("predator-prey")
    seeded.reset(seed=9)
    copies = [pickle.loads(pickle.dumps(seeded)) for _ in range(4)]
    assert len({_world(copy.reset()[0]) for copy in copies}) == 1  # seeded alike by the user: the same stream


def _child_world(env: PettingZooView, queue: Any) -> None:
    queue.put(_world(env.reset()[0]))


def test_forked_copies_draw_their_own_worlds() -> None:
    env = to_pettingzoo("keep-away")
    context = multiprocessing.get_context("fork")
    queue = context.Queue()
    children = [context.Process(target=_child_world, args=(env, queue)) for _ in range(3)]
    for child in children:
        child.start()
    worlds = {queue.get(timeout=60) for _ in children}
    for child in children:
        child.join(timeout=60)
    worlds.add(_world(env.reset()[0]))
    assert len(worlds) == 4


def test_unseeded_resets_ignore_torch_generator() -> None:
    """Unseeded views take OS entropy as mpe2 does, and never draw from (or move) the engine's torch generator."""
    torch.manual_seed(0)
    first = to_pettingzoo("physical-deception")
    torch.manual_seed(0)
    second = to_pettingzoo("physical-deception")
    assert _world(first.reset()[0]) != _world(second.reset()[0])
    before = first.env.generator.get_state()
    first.reset(seed=1)
    first.reset()
    assert torch.equal(first.env.generator.get_state(), before)


@pytest.mark.parametrize("name", ENGINE_NAMES)
def test_frames_are_mpe2s(name: str) -> None:
    """rgb_array frames of a seeded episode against mpe2's own (measured: no pixel differs)."""
    view, reference = to_pettingzoo(name, render_mode="rgb_array", continuous_actions=True), \
        mpe2_env(name, render_mode="rgb_array")
    assert view.metadata["render_modes"] == reference.metadata["render_modes"]
    assert view.metadata["render_fps"] == reference.metadata["render_fps"]
    rng = np.random.default_rng(3)
    view.reset(seed=31)
    reference.reset(seed=31)
    while True:
        frame, expected = view.render(), reference.render()
        assert frame.shape == expected.shape == (700, 700, 3) and frame.dtype == expected.dtype == np.uint8
        assert np.any(frame != expected, axis=-1).mean() <= 1e-4  # 49 pixels of 490,000
        if not reference.agents:
            break
        actions = {agent: rng.uniform(0, 1, view.action_space(agent).shape).astype(np.float32)
                   for agent in view.agents}
        view.step(actions)
        reference.step(actions)
    copy = pickle.loads(pickle.dumps(view))  # SuperSuit's copies of a rendering view render too
    assert copy.render().shape == (700, 700, 3)
    view.close()


def test_render_modes() -> None:
    with pytest.warns(UserWarning, match="render mode"):  # as mpe2: a warning and no frame
        assert to_pettingzoo("keep-away").render() is None
    with pytest.raises(ValueError, match="render_mode"):
        to_pettingzoo("keep-away", render_mode="ansi")


@pytest.mark.parametrize("name", ENGINE_NAMES)
def test_seed_i_is_configuration_i(name: str) -> None:
    view, configs = to_pettingzoo(name), load(name)
    for i in range(0, len(configs), 50):
        view.reset(seed=i)
        state = view.env.state
        assert state is not None
        np.testing.assert_array_equal(state.agent_pos[..., 0].numpy(), configs.agent_pos[i])
        np.testing.assert_array_equal(state.landmark_pos[..., 0].numpy(), configs.landmark_pos[i])
        assert (int(state.goal[0]), int(state.key[0])) == (configs.goal[i], configs.key[i])


def test_the_readme_runs_an_mpe2_discrete_loop_unchanged_on_the_view() -> None:
    """The README's block that builds mpe2's simple_tag_v3 and the view with the same call, run as it stands."""
    readme = (Path(__file__).parents[1] / "README.md").read_text()
    (block,) = [block for block in re.findall(r"```python\n(.*?)```", readme, re.S)
                if "simple_tag_v3.parallel_env(" in block]
    namespace: dict[str, Any] = {}
    exec(compile(block, "README.md", "exec"), namespace)
    theirs, ours = namespace["returns"]
    assert namespace["ours"].action_space("agent_0") == namespace["theirs"].action_space("agent_0")
    assert ours == pytest.approx(theirs, abs=1e-6)  # rewards are float64 on both sides, 1e-11 apart per step
