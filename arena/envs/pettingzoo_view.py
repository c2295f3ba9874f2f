"""A PettingZoo ParallelEnv over a one-world BatchedEnv, so the engine stands in wherever mpe2's env is used.

Observations are float32 numpy arrays and rewards Python floats, as mpe2 returns them; agents leave
`env.agents` when the episode is truncated after `max_cycles` steps.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from pettingzoo import ParallelEnv

from arena.envs import BatchedEnv


class PettingZooView(ParallelEnv):
    def __init__(self, env: BatchedEnv) -> None:
        if env.num_envs != 1:
            raise ValueError("a PettingZoo view wraps a single world (num_envs=1)")
        self.env = env
        self.metadata = {"render_modes": [], "is_parallelizable": True, "name": f"arena-{env.name}"}
        self.possible_agents = list(env.agents)
        self.agents: list[str] = []
        self.render_mode = None

    @functools.cache  # noqa: B019 (one view per env; the API test wants the same object)
    def observation_space(self, agent: str) -> spaces.Box:
        return spaces.Box(-np.float32(np.inf), np.float32(np.inf), (self.env.obs_dims[agent],), dtype=np.float32)

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Box:
        return spaces.Box(0.0, 1.0, (self.env.act_dims[agent],), dtype=np.float32)

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        if seed is not None:
            self.env.generator.manual_seed(seed)
        configs = (options or {}).get("configs")
        obs = self.env.reset(configs)
        self.agents = list(self.possible_agents)
        return self._numpy_obs(obs), {agent: {} for agent in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            raise RuntimeError("the episode is over; call reset()")
        missing = [agent for agent in self.agents if agent not in actions]
        if missing:
            raise ValueError(f"no action for agent {missing[0]}")
        batched = {agent: torch.as_tensor(np.asarray(actions[agent], dtype=np.float64), device=self.env.device)[None]
                   for agent in self.agents}
        step = self.env.step(batched)
        obs = self._numpy_obs(step.obs)
        rewards = {agent: float(reward[0]) for agent, reward in step.rewards.items()}
        truncated = bool(step.truncated[0])
        terminations = dict.fromkeys(self.agents, False)
        truncations = dict.fromkeys(self.agents, truncated)
        infos: dict[str, dict[str, Any]] = {agent: {} for agent in self.agents}
        if truncated:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def _numpy_obs(self, obs: dict[str, torch.Tensor]) -> dict[str, np.ndarray]:
        return {agent: value[0].cpu().numpy().astype(np.float32) for agent, value in obs.items()}

    def render(self) -> None:
        raise NotImplementedError("the batched engine does not render; use mpe2 with arena.configs.reference.impose")

    def close(self) -> None:
        pass
