"""Reference rollouts on mpe2 itself, one world at a time, for the differential tests."""

from __future__ import annotations

import numpy as np
from pettingzoo.utils.env_logger import EnvLogger

from arena.configs import ConfigSet
from arena.configs.reference import impose

# float64 actions fail Box(float32).contains, so mpe2's ClipOutOfBoundsWrapper warns (formatting the array even
# when output is suppressed, half the reference run's time) and then clips, which leaves in-box values unchanged.
EnvLogger.warn_action_out_of_bound = staticmethod(lambda *args, **kwargs: None)


# mpe2 steps world communication (its forests and food, agent by agent in Python) about 20 times slower than the
# other scenarios: its differential rollouts compare 25 configurations, not 100, to keep the suite within CI's
# budget; tests/test_exactness.py checks that they still hide, eat, catch and speak.
SLOW_REFERENCE = {"world-communication": 25}


def reference_count(name: str, default: int) -> int:
    """How many configurations a differential test rolls out on mpe2 for scenario `name`."""
    return min(default, SLOW_REFERENCE.get(name, default))


def rollout(env, configs: ConfigSet, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """Run each configuration for actions.shape[1] steps in an mpe2 ParallelEnv, never re-synchronising.

    actions: (N, T, agents, width) float64, of which each agent takes its Box's first entries, or (N, T, agents) int64
    for discrete actions. Returns the float64
    observations each agent's scenario computes ((N, T + 1) arrays per agent, as a list in agent order), the
    rewards (N, T, agents) and the float32 observations mpe2 returns, stacked like the float64 ones.
    """
    agents = env.possible_agents
    n, steps = actions.shape[:2]
    raw = [np.zeros((n, steps + 1, env.observation_space(a).shape[0])) for a in agents]
    public = [np.zeros((n, steps + 1, env.observation_space(a).shape[0]), np.float32) for a in agents]
    rewards = np.zeros((n, steps, len(agents)))
    # each agent's Box takes the first entries of the widest one's; a Discrete action is a scalar
    parts = [(slice(env.action_space(a).shape[0]),) if actions.ndim == 4 else () for a in agents]
    world = env.unwrapped.world
    scenario = env.unwrapped.scenario
    for i in range(n):
        obs = impose(env, configs, i)
        for k, agent in enumerate(agents):
            public[k][i, 0] = obs[agent]
            raw[k][i, 0] = scenario.observation(world.agents[k], world)
        for t in range(steps):
            obs, reward, *_ = env.step({agent: actions[(i, t, k, *parts[k])] for k, agent in enumerate(agents)})
            for k, agent in enumerate(agents):
                public[k][i, t + 1] = obs[agent]
                raw[k][i, t + 1] = scenario.observation(world.agents[k], world)
                rewards[i, t, k] = reward[agent]
    return raw, rewards, public


def engine_rollout(env, configs: ConfigSet, actions: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
    """The same rollout on a BatchedEnv holding len(configs) worlds: observations per agent (N, T + 1, dim)
    and rewards (N, T, agents), as numpy float64. Box actions go as a dict, each agent's first act_dims entries."""
    import torch

    obs = env.reset(configs)
    observations = [[obs[agent].double().numpy()] for agent in env.agents]
    rewards = []
    for t in range(actions.shape[1]):
        if env.continuous_actions:
            step = env.step({agent: torch.as_tensor(actions[:, t, k, :env.act_dims[agent]], dtype=env.dtype)
                             for k, agent in enumerate(env.agents)})
        else:
            step = env.step(torch.as_tensor(actions[:, t], dtype=torch.int64))
        for k, agent in enumerate(env.agents):
            observations[k].append(step.obs[agent].double().numpy())
        rewards.append(np.stack([step.rewards[agent].double().numpy() for agent in env.agents], -1))
    return [np.stack(per_agent, 1) for per_agent in observations], np.stack(rewards, 1)


KINDS = ("zeros", "ones", "corners", "uniform", "out-of-box")


def make_actions(kind: str, n: int, steps: int, agents: int, act_dim: int, seed: int = 0) -> np.ndarray:
    """(n, steps, agents, act_dim) float64 actions of one kind (act_dim: the widest agent's; the others take their
    first entries).

    zeros / ones: the two extremes of Box(0, 1) (no movement; silent vs full messages in crypto);
    corners: random vertices of the box, i.e. full thrust in random directions and random binary messages;
    uniform: uniform in the box; out-of-box: uniform in [-0.5, 1.5], which mpe2's wrapper clips;
    every: configuration i takes the actions of kind KINDS[i % 5], so one reference rollout covers them all.
    """
    rng = np.random.default_rng(seed)
    shape = (n, steps, agents, act_dim)
    if kind == "every":
        actions = np.empty(shape)
        for k, each in enumerate(KINDS):
            actions[k::len(KINDS)] = make_actions(each, len(range(k, n, len(KINDS))), steps, agents, act_dim,
                                                  seed=seed * len(KINDS) + k)
        return actions
    if kind == "zeros":
        return np.zeros(shape)
    if kind == "ones":
        return np.ones(shape)
    if kind == "corners":
        return rng.integers(0, 2, shape).astype(np.float64)
    if kind == "uniform":
        return rng.uniform(0.0, 1.0, shape)
    if kind == "out-of-box":
        return rng.uniform(-0.5, 1.5, shape)
    raise ValueError(kind)
