"""The cross-play evaluation written the obvious way: one configuration at a time on mpe2's own PettingZoo env.

`reference_evaluate` computes what `tournaments.evaluation.evaluate` computes (same configurations, same
per-configuration Gumbel noise, same returns) with none of its batching: it imposes configuration i on mpe2's
ParallelEnv, asks each team for its logits on a batch of one, adds that configuration's noise row, steps with a
dict of actions (a discrete agent's the one-hot of its noisy argmax, the Box action of mpe2's discrete action)
and sums the rewards. It is the baseline of the differential test
(tests/test_reference_evaluation.py) and of the speed benchmark (benchmarks/crossplay_speed.py), so it is kept
simple rather than fast. Importing it does not load mpe2; calling it does.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import torch
from pettingzoo.utils.env_logger import EnvLogger

from agents.sampling import softmax
from agents.teams import Team
from arena.configs import SET_SIZE, load
from arena.envs import MAX_CYCLES
from arena.errors import SettingsError
from arena.scenarios import get
from tournaments.evaluation import EpisodeReturns, uniforms


@contextmanager
def _float64_actions_allowed() -> Iterator[None]:
    """Silence mpe2's warning about float64 actions while inside.

    A float64 action fails Box(float32).contains, so PettingZoo's ClipOutOfBoundsWrapper warns (formatting the
    array, which is slow) and clips, which leaves actions in [0, 1] unchanged. Casting to float32 instead would
    round the actions and spoil the float64 comparison.
    """
    original = EnvLogger.warn_action_out_of_bound
    EnvLogger.warn_action_out_of_bound = staticmethod(lambda *args, **kwargs: None)
    try:
        yield
    finally:
        EnvLogger.warn_action_out_of_bound = original


def reference_evaluate(scenario: str, normal_team: Team, adversary_team: Team, count: int, noise_seed: int = 0,
                       deterministic: bool = False, dtype: str = "float64") -> EpisodeReturns:
    """`normal_team` against `adversary_team` on the first `count` fixed configurations, one mpe2 env step at a
    time; the result is laid out as `evaluate`'s.

    `dtype` is the dtype the teams were built in. Under float64 the teams see the float64 observations mpe2's
    scenario computes, and get float64 actions back into mpe2; under float32 they see the float32 observations
    mpe2's env returns, as a float32 policy would be run on mpe2. mpe2's physics and rewards are float64 either
    way.
    """
    from arena.configs.reference import impose, mpe2_env  # loads mpe2

    if not 1 <= count <= SET_SIZE:
        raise SettingsError(f"the number of configurations must be between 1 and {SET_SIZE}, got {count!r}")
    if dtype not in ("float32", "float64"):
        raise SettingsError(f"dtype must be float32 or float64, got {dtype!r}")
    spec = get(scenario)
    torch_dtype, numpy_dtype = getattr(torch, dtype), getattr(np, dtype)
    configs = load(spec.name)
    env = mpe2_env(spec.name)
    world, rules = env.unwrapped.world, env.unwrapped.scenario
    agents = list(spec.agents)
    normal_returns, adversary_returns = np.zeros(count), np.zeros(count)

    def observations(returned: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
        if dtype == "float64":  # what mpe2 computes before casting it to float32
            returned = {agent: rules.observation(world.agents[k], world) for k, agent in enumerate(agents)}
        return {agent: torch.as_tensor(returned[agent], dtype=torch_dtype)[None] for agent in agents}

    with _float64_actions_allowed(), torch.no_grad():
        for c in range(count):
            obs = observations(impose(env, configs, c))
            gumbel = -torch.log(-torch.log(uniforms(spec.name, noise_seed)[c]))  # (steps, N, A)
            returns = dict.fromkeys(agents, 0.0)
            for t in range(MAX_CYCLES):
                actions = {}
                for team in (normal_team, adversary_team):
                    for agent, logits in zip(team.agents, team.logits(obs)[:, 0], strict=True):
                        if team.outputs_actions:  # networks that act directly: their outputs are the actions
                            actions[agent] = logits.numpy().astype(numpy_dtype)
                            continue
                        if not deterministic:
                            logits = logits + gumbel[t, agents.index(agent)].to(torch_dtype)
                        width = spec.act_dims[agents.index(agent)]  # its own Box: the padded layout's first entries
                        if agent in team.discrete_agents:  # mpe2's discrete action k moves as its one-hot Box action
                            actions[agent] = np.eye(width, dtype=numpy_dtype)[int(logits.argmax())]
                            continue
                        actions[agent] = softmax(logits)[:width].numpy().astype(numpy_dtype)
                returned, rewards, *_ = env.step(actions)
                for agent in agents:
                    returns[agent] += float(rewards[agent])
                obs = observations(returned)
            normal_returns[c] = np.mean([returns[agent] for agent in spec.normal_team])
            adversary_returns[c] = np.mean([returns[agent] for agent in spec.adversary_team])
    env.close()
    return EpisodeReturns(configs.index[:count].copy(), normal_returns, adversary_returns)
