"""The PettingZoo view under real client libraries, next to mpe2's own envs: TorchRL's `PettingZooWrapper`
(specs, the global state that centralised critics read, seeded episodes) and SuperSuit's vectorisation (every
copy draws its own worlds). The libraries are the `test` extra of pyproject.toml."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

from arena.configs.reference import mpe2_env
from arena.envs import to_pettingzoo
from arena.scenarios import ENGINE_NAMES

pettingzoo_wrapper = pytest.importorskip("torchrl.envs.libs.pettingzoo").PettingZooWrapper
supersuit = pytest.importorskip("supersuit")


def torchrl_env(env):
    with warnings.catch_warnings():  # TorchRL names the PettingZoo version it was tested with
        warnings.simplefilter("ignore", UserWarning)
        return pettingzoo_wrapper(env, return_state=True)


@pytest.mark.parametrize("name", ENGINE_NAMES)
def test_torchrl_specs_and_state_are_mpe2s(name: str) -> None:
    from torchrl.envs.utils import check_env_specs

    ours = torchrl_env(to_pettingzoo(name, seed=0))  # both at mpe2's defaults: discrete actions
    theirs = torchrl_env(mpe2_env(name, continuous_actions=False))
    check_env_specs(ours)
    assert ours.group_map == theirs.group_map
    for spec in ("full_observation_spec", "full_action_spec", "full_reward_spec", "full_done_spec"):
        assert getattr(ours, spec) == getattr(theirs, spec), spec
    assert ours.reset()["state"].shape == theirs.reset()["state"].shape


def test_torchrl_seeded_episode_is_mpe2s() -> None:
    """The same seed and the same actions through TorchRL: every state, reward and done flag as mpe2's."""
    ours = torchrl_env(to_pettingzoo("predator-prey", continuous_actions=True))
    theirs = torchrl_env(mpe2_env("predator-prey"))
    for env in (ours, theirs):
        env.set_seed(7)
    a, b = ours.reset(), theirs.reset()
    torch.manual_seed(0)
    for _ in range(25):
        actions = ours.full_action_spec.rand()
        for group in ours.group_map:
            a[group, "action"] = b[group, "action"] = actions[group, "action"]
        a, b = ours.step(a)["next"], theirs.step(b)["next"]
        # float64 physics on both sides handed out as float32 (tests/test_pettingzoo.py): a float32 ulp apart at
        # most, equal here; 1e-5 and 1e-4 are loose, and far below what one step's physics changes
        torch.testing.assert_close(a["state"], b["state"], rtol=0, atol=1e-5)
        for group in ours.group_map:
            torch.testing.assert_close(a[group, "reward"], b[group, "reward"], rtol=0, atol=1e-4)
        assert a["done"].item() == b["done"].item()
    assert a["done"].item()  # truncated after max_cycles, as mpe2


def test_torchrl_serial_copies_draw_their_own_worlds() -> None:
    from torchrl.envs import SerialEnv

    copies = SerialEnv(3, lambda: torchrl_env(to_pettingzoo("keep-away")))
    states = copies.reset()["state"]
    assert len({tuple(row.tolist()) for row in states}) == 3


def distinct_worlds(make_env, copies: int = 4) -> int:
    vectorised = supersuit.concat_vec_envs_v1(supersuit.pettingzoo_env_to_vec_env_v1(make_env()), copies,
                                              num_cpus=0, base_class="gymnasium")
    obs, _ = vectorised.reset()
    agents = len(make_env().possible_agents)
    vectorised.close()
    return len({obs[i * agents:(i + 1) * agents].tobytes() for i in range(copies)})


def test_supersuit_copies_draw_their_own_worlds_like_mpe2() -> None:
    """SuperSuit copies an env by pickling it; each copy must draw its own worlds, as mpe2's copies do."""
    padded = lambda env: supersuit.pad_observations_v0(env)  # noqa: E731
    assert distinct_worlds(lambda: padded(to_pettingzoo("predator-prey"))) == 4
    assert distinct_worlds(lambda: padded(mpe2_env("predator-prey"))) == 4
    obs = supersuit.pad_observations_v0(to_pettingzoo("predator-prey", seed=3)).reset(seed=3)[0]
    assert all(np.asarray(o).shape == (16,) for o in obs.values())  # padded to the largest observation
