"""A PettingZoo ParallelEnv over a one-world BatchedEnv, so the engine stands in wherever mpe2's env is used.

Observations are float32 numpy arrays and rewards Python floats, as mpe2 returns them; agents leave
`env.agents` when the episode is truncated after `max_cycles` steps. Worlds are drawn as mpe2's
`SimpleEnv.reset` draws them (`mpe2._mpe_utils.simple_env`, the scenarios' `reset_world`), with the view's own
numpy generator, so `reset(seed=s)` is mpe2's world for seed `s` and the batched env's torch generator, which
training draws from, is never touched. Frames are mpe2's own (`arena.envs.frames`); mpe2 and pygame load only when
a view renders.
"""

from __future__ import annotations

import functools
import os
from typing import Any

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from pettingzoo import ParallelEnv

from arena.configs import ConfigSet
from arena.envs import BatchedEnv
from arena.envs.frames import camera_range
from arena.scenarios import WorldState


def _generator(seed: int | None) -> np.random.Generator:
    # what gymnasium.utils.seeding.np_random builds, which mpe2's SimpleEnv._seed uses: PCG64 over a SeedSequence,
    # whose entropy comes from the OS when the seed is None
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed)))


RENDER_MODES = ("human", "rgb_array")  # and 10 fps: mpe2's SimpleEnv.metadata


class PettingZooView(ParallelEnv):
    def __init__(self, env: BatchedEnv, seed: int | None = None, render_mode: str | None = None,
                 dynamic_rescaling: bool = True) -> None:
        if env.num_envs != 1:
            raise ValueError("a PettingZoo view wraps a single world (num_envs=1)")
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be None or one of {list(RENDER_MODES)}, got {render_mode!r}")
        if not isinstance(dynamic_rescaling, bool):
            raise ValueError(f"dynamic_rescaling must be True or False, got {dynamic_rescaling!r}")
        self.env = env
        self.max_cycles = env.max_cycles
        self.continuous_actions = env.continuous_actions
        self.dynamic_rescaling = dynamic_rescaling  # mpe2's: drawn sizes follow the camera's zoom
        # mpe2's metadata, its name too: PettingZoo's state_test knows mpe2's envs by it (their state spaces are
        # unbounded, as the view's)
        self.metadata = {"render_modes": list(RENDER_MODES), "is_parallelizable": True, "render_fps": 10,
                         "name": env.spec.mpe2_id}
        self.possible_agents = list(env.agents)
        self.agents: list[str] = []
        self.render_mode = render_mode
        self._renderer: Any = None
        self.state_space = spaces.Box(-np.float32(np.inf), np.float32(np.inf), (sum(env.obs_dims.values()),),
                                      dtype=np.float32)
        self._seed(seed)
        # mpe2's constructor draws a world too, so state() works before the first reset
        self._obs = self._numpy_obs(self.env.reset(self._draw()))
        self._cam_range = camera_range(self._state)

    def _seed(self, seed: int | None) -> None:
        self.np_random = _generator(seed)
        # an entropy-seeded stream is private to this process and this copy: see _own_stream
        self._user_seeded = seed is not None
        self._pid = os.getpid()

    def _own_stream(self) -> None:
        """Give a forked or unpickled copy of an unseeded view fresh OS entropy, so copies never share worlds."""
        if not self._user_seeded and self._pid != os.getpid():
            self._seed(None)

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        if not self._user_seeded:  # pickle.loads(pickle.dumps(env)) is how SuperSuit copies envs
            self._seed(None)

    def _draw(self) -> ConfigSet:
        """One world with mpe2's reset_world draws in its order: goal, key (crypto), agents, landmarks, then the last
        `landmarks_drawn_again` landmarks once more (world communication's food and forests)."""
        spec, rng = self.env.spec, self.np_random
        goal = int(rng.integers(spec.num_landmarks)) if spec.has_goal else -1
        key = int(rng.integers(spec.num_landmarks)) if spec.has_key else -1
        agent_pos = np.stack([rng.uniform(-1, 1, 2) for _ in range(spec.num_agents)])
        r = spec.landmark_range
        landmark_pos = np.stack([rng.uniform(-r, r, 2) for _ in range(spec.num_landmarks)])
        for i in range(spec.num_landmarks - spec.landmarks_drawn_again, spec.num_landmarks):
            landmark_pos[i] = rng.uniform(-r, r, 2)
        return ConfigSet(spec.name, agent_pos[None], landmark_pos[None], np.array([goal]), np.array([key]),
                         np.array([-1]), sizes=spec.sizes)

    @functools.cache  # noqa: B019 (one view per env; the API test wants the same object)
    def observation_space(self, agent: str) -> spaces.Box:
        return spaces.Box(-np.float32(np.inf), np.float32(np.inf), (self.env.obs_dims[agent],), dtype=np.float32)

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Box | spaces.Discrete:
        """mpe2's: Box(0, 1, (width,)) float32, or Discrete(n) without continuous actions."""
        if self.continuous_actions:
            return spaces.Box(0.0, 1.0, (self.env.act_dims[agent],), dtype=np.float32)
        return spaces.Discrete(self.env.action_counts[agent])

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        """mpe2's world for `seed`; without one, the next draw of the view's stream (options={"configs": c}
        starts from a ConfigSet of one configuration instead)."""
        if seed is not None:
            self._seed(seed)
        else:
            self._own_stream()
        configs = (options or {}).get("configs")
        self._obs = self._numpy_obs(self.env.reset(configs if configs is not None else self._draw()))
        self._cam_range = camera_range(self._state)  # mpe2 zooms relative to the start world's extent
        self.agents = list(self.possible_agents)
        return dict(self._obs), {agent: {} for agent in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            raise RuntimeError("the episode is over; call reset()")
        missing = [agent for agent in self.agents if agent not in actions]
        if missing:
            raise ValueError(f"no action for agent {missing[0]}")
        batched = {agent: torch.as_tensor(self._action(agent, actions[agent]), device=self.env.device)[None]
                   for agent in self.agents}
        step = self.env.step(batched)
        self._obs = self._numpy_obs(step.obs)
        rewards = {agent: float(reward[0]) for agent, reward in step.rewards.items()}
        truncated = bool(step.truncated[0])
        terminations = dict.fromkeys(self.agents, False)
        truncations = dict.fromkeys(self.agents, truncated)
        infos: dict[str, dict[str, Any]] = {agent: {} for agent in self.agents}
        if truncated:
            self.agents = []
        return dict(self._obs), rewards, terminations, truncations, infos

    def _action(self, agent: str, action: Any) -> np.ndarray:
        if self.continuous_actions:
            return np.asarray(action, dtype=np.float64)
        index = np.asarray(action)
        if index.shape != () or not np.issubdtype(index.dtype, np.integer):  # a float would truncate silently
            raise ValueError(f"action of {agent} must be an integer of Discrete({self.env.action_counts[agent]}), "
                             f"got {action!r}")
        return index.astype(np.int64)

    def state(self) -> np.ndarray:
        """mpe2's global state: every agent's float32 observation, concatenated in `possible_agents` order."""
        return np.concatenate([self._obs[agent] for agent in self.possible_agents])

    @property
    def _state(self) -> WorldState:
        assert self.env.state is not None, "the batched env is reset in the constructor"
        return self.env.state

    def _numpy_obs(self, obs: dict[str, torch.Tensor]) -> dict[str, np.ndarray]:
        return {agent: value[0].cpu().numpy().astype(np.float32) for agent, value in obs.items()}

    def render(self) -> np.ndarray | None:
        """mpe2's frame of the current world: (700, 700, 3) uint8 for "rgb_array", a window for "human"."""
        if self.render_mode is None:
            gymnasium.logger.warn("You are calling render method without specifying any render mode.")
            return None
        from arena.envs.frames import FrameDrawer

        if self._renderer is None:
            self._renderer = FrameDrawer(self.env.spec, self.render_mode, self.continuous_actions,
                                         self.dynamic_rescaling)
        return self._renderer.draw(self._state, 0, self._cam_range)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
