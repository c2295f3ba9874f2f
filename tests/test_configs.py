"""The fixed configuration sets: contents equal to mpe2's seeded resets, hashes, indexing, and bad files."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

import arena.configs as configs_module
from arena.configs import SET_SIZE, ConfigSet, ConfigSetError, load, manifest, read
from arena.configs.reference import generate, impose, mpe2_env, read_world
from arena.envs import make
from arena.scenarios import ENGINE_NAMES, get


@pytest.mark.parametrize("name", ENGINE_NAMES)
def test_shape_dtype_and_hash(name: str) -> None:
    spec = get(name)
    configs = load(name)
    assert len(configs) == SET_SIZE
    assert configs.agent_pos.shape == (SET_SIZE, spec.num_agents, 2) and configs.agent_pos.dtype == np.float64
    assert configs.landmark_pos.shape == (SET_SIZE, spec.num_landmarks, 2)
    assert configs.goal.shape == configs.key.shape == (SET_SIZE,)
    assert (configs.goal >= 0).all() if spec.has_goal else (configs.goal == -1).all()
    assert (configs.key >= 0).all() if spec.has_key else (configs.key == -1).all()
    assert configs.sha256 == manifest()[name]["sha256"]
    assert (configs.index == np.arange(SET_SIZE)).all()
    assert load(spec.mpe2_id) is configs  # aliases reach the same cached set


@pytest.mark.parametrize("name", ENGINE_NAMES)
def test_configuration_i_is_mpe2_reset_seed_i(name: str) -> None:
    shipped = load(name)
    env = mpe2_env(name)
    for seed in (0, 1, 977, SET_SIZE - 1):
        env.reset(seed=seed)
        world = read_world(env, name)
        np.testing.assert_array_equal(world["agent_pos"], shipped.agent_pos[seed])
        np.testing.assert_array_equal(world["landmark_pos"], shipped.landmark_pos[seed])
        assert world["goal"] == shipped.goal[seed] and world["key"] == shipped.key[seed]
    regenerated = generate(name, count=50, start=100)
    assert regenerated.sha256 == shipped[100:150].sha256


@pytest.mark.parametrize("name", ENGINE_NAMES)
def test_impose_reproduces_the_seeded_reset(name: str) -> None:
    """Imposing configuration i on an mpe2 env gives exactly the observations of `reset(seed=i)`."""
    shipped = load(name)
    seeded, imposed = mpe2_env(name), mpe2_env(name)
    for i in (3, 1400):
        expected, _ = seeded.reset(seed=i)
        got = impose(imposed, shipped, i)
        for agent in expected:
            np.testing.assert_array_equal(got[agent], expected[agent])
        assert read_world(imposed, name)["goal"] == shipped.goal[i]


def test_goal_and_key_cover_every_landmark() -> None:
    for name in ENGINE_NAMES:
        spec = get(name)
        configs = load(name)
        if spec.has_goal:
            assert set(np.unique(configs.goal)) == set(range(spec.num_landmarks))
        if spec.has_key:
            assert set(np.unique(configs.key)) == set(range(spec.num_landmarks))


def test_indexing_keeps_identity() -> None:
    configs = load("keep-away")
    assert len(configs[10:20]) == 10 and list(configs[10:20].index) == list(range(10, 20))
    picked = configs[np.array([5, 3, 2499])]
    assert list(picked.index) == [5, 3, 2499]
    np.testing.assert_array_equal(picked.agent_pos[1], configs.agent_pos[3])
    assert len(configs[7]) == 1 and configs[7].index[0] == 7
    assert configs[:10].sha256 != configs[10:20].sha256
    assert configs[:10].sha256 == configs[np.arange(10)].sha256
    with pytest.raises(TypeError):
        configs[np.array([True, False])]
    with pytest.raises(TypeError):
        configs[1.5]


def test_arrays_are_read_only() -> None:
    configs = load("predator-prey")
    with pytest.raises(ValueError):
        configs.agent_pos[0, 0, 0] = 5.0


def test_malformed_sets_are_refused() -> None:
    good = load("keep-away")[:4]
    fields = {"agent_pos": good.agent_pos, "landmark_pos": good.landmark_pos, "goal": good.goal, "key": good.key,
              "index": good.index}
    with pytest.raises(ConfigSetError, match="agent_pos has shape"):
        ConfigSet("keep-away", **{**fields, "agent_pos": good.agent_pos[:, :1]})
    with pytest.raises(ConfigSetError, match="goal must be in"):
        ConfigSet("keep-away", **{**fields, "goal": np.array([0, 1, 2, 0])})
    with pytest.raises(ConfigSetError, match="key must be -1"):
        ConfigSet("keep-away", **{**fields, "key": np.zeros(4, np.int64)})
    nan = good.agent_pos.copy()
    nan[0, 0, 0] = np.nan
    with pytest.raises(ConfigSetError, match="finite"):
        ConfigSet("keep-away", **{**fields, "agent_pos": nan})
    with pytest.raises(ValueError, match="unknown scenario"):
        ConfigSet("simple_line", **fields)


def test_bad_files_are_refused(tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "pickled.npz"
    np.savez(path, agent_pos=np.array([object()]), landmark_pos=np.zeros(1), goal=np.zeros(1), key=np.zeros(1),
             index=np.zeros(1))
    with pytest.raises(ConfigSetError, match="not a readable configuration file"):
        read(path, "keep-away")
    (tmp_path / "garbage.npz").write_bytes(b"not a zip file")
    with pytest.raises(ConfigSetError, match="not a readable"):
        read(tmp_path / "garbage.npz", "keep-away")
    np.savez(tmp_path / "partial.npz", agent_pos=np.zeros((1, 2, 2)))
    with pytest.raises(ConfigSetError, match="missing arrays"):
        read(tmp_path / "partial.npz", "keep-away")

    # a shipped file whose content changed is caught by its manifest hash
    data = tmp_path / "data"
    shutil.copytree(configs_module.data_dir(), data)
    tampered = load("keep-away")
    moved = tampered.agent_pos.copy()
    moved[0, 0, 0] += 1e-9
    ConfigSet("keep-away", moved, tampered.landmark_pos, tampered.goal, tampered.key, tampered.index).save(
        data / "keep-away.npz")
    monkeypatch.setattr(configs_module, "data_dir", lambda: data)
    configs_module._load.cache_clear()
    try:
        with pytest.raises(ConfigSetError, match="does not match the manifest"):
            load("keep-away")
        (data / "manifest.json").write_text("{not json")
        with pytest.raises(ConfigSetError, match="cannot read the configuration manifest"):
            load("predator-prey")
        (data / "manifest.json").write_text(json.dumps({}))
        with pytest.raises(ConfigSetError, match="no entry"):
            load("predator-prey")
    finally:
        configs_module._load.cache_clear()


def test_env_refuses_configurations_of_another_scenario() -> None:
    env = make("keep-away", 4)
    with pytest.raises(ValueError, match="belong to predator-prey"):
        env.reset(load("predator-prey")[:4])
    with pytest.raises(ValueError, match="exactly num_envs=4"):
        env.reset(load("keep-away")[:5])
    with pytest.raises(TypeError, match="ConfigSet"):
        env.reset(torch.zeros(4, 2, 2))
