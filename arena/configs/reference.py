"""The bridge to mpe2 itself: draw configurations with its seeded reset, and impose ours on its envs.

Only reference runs (tests, `arena configs verify`, the speed benchmark) import this module, so the batched
engine never loads mpe2 or pygame.
"""

from __future__ import annotations

import importlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from arena.configs import FIELDS, MANIFEST, SET_SIZE, ConfigSet, data_dir
from arena.scenarios import NAMES, get


def mpe2_env(name: str, max_cycles: int = 25, render_mode: str | None = None, continuous_actions: bool = True,
             dynamic_rescaling: bool = True, parameters: Mapping[str, float] | None = None) -> Any:
    """mpe2's PettingZoo ParallelEnv for a scenario, by default with continuous actions as the paper uses;
    `parameters` are mpe2's scenario parameters (e.g. {"num_good": 2})."""
    module = importlib.import_module(get(name).mpe2_module)
    return module.parallel_env(continuous_actions=continuous_actions, max_cycles=max_cycles,
                               render_mode=render_mode, dynamic_rescaling=dynamic_rescaling, **(parameters or {}))


def _identity_index(items: list[Any], target: Any) -> int:
    return next(i for i, item in enumerate(items) if item is target)


# scenarios whose goals mpe2 keeps as an agent's `goal_b` (the landmark its `goal_a`, another agent, must reach):
# per configuration field the agent holding it, and what mpe2 adds to the goal's colour for the agent to reach it.
# Elsewhere every agent's `goal_a` is the goal landmark.
GOAL_B_HOLDERS: dict[str, tuple[dict[str, int], float]] = {
    "cooperative-communication": ({"goal": 0}, 0.45),  # the speaker's
    "cooperative-reference": ({"goal": 0, "key": 1}, 0.0),  # each agent's: the goal it knows
}


def read_world(env: Any, name: str) -> dict[str, np.ndarray | np.int64]:
    """The configuration fields of the world an mpe2 env holds now."""
    spec = get(name)
    world = env.unwrapped.world
    goal = key = -1
    holders, _ = GOAL_B_HOLDERS.get(spec.name, ({}, 0.0))
    if holders:
        goal, key = (_identity_index(world.landmarks, world.agents[holders[field]].goal_b) if field in holders else -1
                     for field in ("goal", "key"))
    elif spec.has_goal:
        goal = _identity_index(world.landmarks, world.agents[0].goal_a)
    if spec.has_key and not holders:  # Alice's key is the very colour array of the key landmark
        key = _identity_index([landmark.color for landmark in world.landmarks], world.agents[2].key)
    return {
        "agent_pos": np.array([agent.state.p_pos for agent in world.agents], dtype=np.float64),
        "landmark_pos": np.array([landmark.state.p_pos for landmark in world.landmarks], dtype=np.float64),
        "goal": np.int64(goal),
        "key": np.int64(key),
    }


def generate(name: str, count: int = SET_SIZE, start: int = 0, sizes: Mapping[str, int] | None = None) -> ConfigSet:
    """Configurations start..start+count-1: configuration i is what mpe2's `reset(seed=i)` draws (at `sizes`)."""
    env = mpe2_env(name, parameters=sizes)
    rows = []
    for seed in range(start, start + count):
        env.reset(seed=seed)
        rows.append(read_world(env, name))
    env.close()
    stacked = {field: np.stack([row[field] for row in rows]) for field in FIELDS if field != "index"}
    return ConfigSet(get(name).name, index=np.arange(start, start + count, dtype=np.int64),
                     sizes=tuple((sizes or {}).items()), **stacked)


def impose(env: Any, configs: ConfigSet, i: int = 0) -> dict[str, np.ndarray]:
    """Put configuration `configs[i]` on an mpe2 ParallelEnv and return its observations (as `reset` would).

    The env is reset, then every field mpe2's `reset_world` draws is overwritten, including the colours that
    follow from the goal; velocities and messages are zeroed.
    """
    spec = get(configs.scenario)
    env.reset()
    world = env.unwrapped.world
    for agent, pos in zip(world.agents, configs.agent_pos[i], strict=True):
        agent.state.p_pos = pos.copy()
        agent.state.p_vel = np.zeros(world.dim_p)
        agent.state.c = np.zeros(world.dim_c)
    for landmark, pos in zip(world.landmarks, configs.landmark_pos[i], strict=True):
        landmark.state.p_pos = pos.copy()
        landmark.state.p_vel = np.zeros(world.dim_p)
    holders, shade = GOAL_B_HOLDERS.get(spec.name, ({}, 0.0))
    for field, holder in holders.items():  # and the colour the agent to reach it wears
        world.agents[holder].goal_b = world.landmarks[int(getattr(configs, field)[i])]
        world.agents[holder].goal_a.color = world.agents[holder].goal_b.color + shade
    if spec.has_goal and not holders:
        goal = world.landmarks[int(configs.goal[i])]
        for agent in world.agents:
            agent.goal_a = goal
        _recolour(spec.name, world, int(configs.goal[i]))
    if spec.has_key and not holders:
        world.agents[2].key = world.landmarks[int(configs.key[i])].color
    return {agent: env.unwrapped.observe(agent) for agent in env.possible_agents}


def _recolour(name: str, world: Any, goal: int) -> None:
    """The goal-dependent colours of mpe2's `reset_world`, which observations may contain."""
    if name == "keep-away":  # the good agent wears its goal's colour
        for agent in world.agents:
            if not agent.adversary:
                agent.color = np.array([0.25, 0.25, 0.25])
                agent.color[goal + 1] += 0.5
    elif name == "physical-deception":  # the goal landmark is green
        for i, landmark in enumerate(world.landmarks):
            landmark.color = np.array([0.15, 0.65, 0.15]) if i == goal else np.array([0.15, 0.15, 0.15])
    elif name == "covert-communication":  # Bob's colour is the goal's
        world.agents[1].color = world.landmarks[goal].color


def build_package_data(names: tuple[str, ...] = NAMES, count: int = SET_SIZE) -> dict[str, dict[str, object]]:
    """Regenerate the shipped sets of `names` from mpe2 and write them into the manifest beside the other sets'
    entries (maintainers only); returns the new entries."""
    import mpe2

    from arena.configs import manifest

    entries: dict[str, dict[str, object]] = {}
    for name in names:
        configs = generate(name, count)
        file = f"{name}.npz"
        configs.save(data_dir() / file)
        entries[name] = {"file": file, "count": len(configs), "sha256": configs.sha256,
                         "generator": f"mpe2 {mpe2.__version__}: {get(name).mpe2_id}.parallel_env("
                                      "continuous_actions=True).reset(seed=i)"}
    (data_dir() / MANIFEST).write_text(json.dumps({**manifest(), **entries}, indent=2) + "\n")
    return entries


@dataclass(frozen=True)
class Verification:
    """One scenario's set checked twice against its manifest hash: the shipped file, and a regeneration."""

    scenario: str
    count: int  # configurations in the shipped file (0 if it could not be read)
    expected: str  # the manifest's sha256
    shipped_ok: bool
    regenerated: str  # the regenerated set's sha256
    problem: str = ""  # why the shipped file could not be read

    @property
    def regenerated_ok(self) -> bool:
        return self.regenerated == self.expected


def verify(names: Sequence[str]) -> list[Verification]:
    """`arena configs verify`: each set's shipped file and its regeneration from mpe2 against the manifest
    (ConfigSetError if the manifest itself cannot be read)."""
    import arena.configs as configs  # looked up at call time, so a test can stand in another manifest

    entries = configs.manifest()
    checks = []
    for name in names:
        entry = entries.get(name, {})
        expected, problem = str(entry.get("sha256", "")), ""
        try:
            shipped = configs.load(name)
            shipped_ok, count = shipped.sha256 == expected, len(shipped)
        except configs.ConfigSetError as error:
            shipped_ok, count, problem = False, 0, str(error)
        regenerated = generate(name, int(entry.get("count", count) or 0))  # type: ignore[call-overload]
        checks.append(Verification(name, count, expected, shipped_ok, regenerated.sha256, problem))
    return checks
