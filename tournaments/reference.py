"""The cross-play evaluation written the obvious way: one configuration at a time on mpe2's own PettingZoo env.

`reference_evaluate` computes what `tournaments.evaluation.evaluate` computes (same configurations, same
per-configuration Gumbel noise, same returns) with none of its batching: it imposes configuration i on mpe2's
ParallelEnv, asks each team for its logits on a batch of one, adds that configuration's noise row, steps with a
dict of actions (a discrete agent's noisy argmax k as the Box action of mpe2's discrete action k: the one-hot of
move k % 5 and of message k // 5 for an agent that moves and speaks) and sums the rewards. It is the baseline of
the differential test (tests/test_reference_evaluation.py) and of the speed benchmark
(benchmarks/crossplay_speed.py), so it is kept simple rather than fast. Importing it does not load mpe2; calling
it does.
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
from arena.physics import MOVES
from arena.scenarios import ScenarioSpec, get
from tournaments.evaluation import EpisodeReturns, noise_uniforms


def discrete_box(spec: ScenarioSpec, agent: str, action: int, dtype: type[np.floating]) -> np.ndarray:
    """The Box action whose effect is that of mpe2's discrete `action` of `agent`, as its _set_action reads both:
    a one-hot movement (action % 5, where the agent moves) followed by a one-hot message (what is left)."""
    i = spec.agents.index(agent)
    box = np.zeros(spec.act_dims[i], dtype=dtype)
    moves = spec.bodies.movable[i]
    if moves:
        box[action % MOVES] = 1.0
        action //= MOVES
    if spec.speaks[i]:
        box[MOVES * moves + action] = 1.0
    return box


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
    width = spec.logit_width([agent for team in (normal_team, adversary_team) for agent in team.discrete_agents])
    normal_returns, adversary_returns = np.zeros(count), np.zeros(count)

    def observations(returned: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
        if dtype == "float64":  # what mpe2 computes before casting it to float32
            returned = {agent: rules.observation(world.agents[k], world) for k, agent in enumerate(agents)}
        return {agent: torch.as_tensor(returned[agent], dtype=torch_dtype)[None] for agent in agents}

    with _float64_actions_allowed(), torch.no_grad():
        for c in range(count):
            obs = observations(impose(env, configs, c))
            gumbel = -torch.log(-torch.log(noise_uniforms(spec.name, noise_seed, width)[c]))  # (steps, N, W)
            returns = dict.fromkeys(agents, 0.0)
            for t in range(MAX_CYCLES):
                actions = {}
                for team in (normal_team, adversary_team):
                    for agent, logits in zip(team.agents, team.logits(obs)[:, 0], strict=True):
                        if team.outputs_actions:  # networks that act directly: their outputs are the actions
                            actions[agent] = logits.numpy().astype(numpy_dtype)
                            continue
                        if not deterministic:
                            logits = logits + gumbel[t, agents.index(agent), : len(logits)].to(torch_dtype)
                        if agent in team.discrete_agents:  # mpe2's discrete action k, as the Box action it makes
                            actions[agent] = discrete_box(spec, agent, int(logits.argmax()), numpy_dtype)
                            continue
                        own = spec.act_dims[agents.index(agent)]  # its own Box: the padded layout's first entries
                        actions[agent] = softmax(logits)[:own].numpy().astype(numpy_dtype)
                returned, rewards, *_ = env.step(actions)
                for agent in agents:
                    returns[agent] += float(rewards[agent])
                obs = observations(returned)
            normal_returns[c] = np.mean([returns[agent] for agent in spec.normal_team])
            adversary_returns[c] = np.mean([returns[agent] for agent in spec.adversary_team])
    env.close()
    return EpisodeReturns(configs.index[:count].copy(), normal_returns, adversary_returns)
