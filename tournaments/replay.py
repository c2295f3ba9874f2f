"""Replays: one match of a cross-play, recorded step by step exactly as the cross-play played it.

A match is a normal team against an adversary team on configuration `config` of the fixed set. It is played
by `evaluation.evaluate` itself, on the configuration's whole aligned block and with the same per-configuration
noise, so the recorded trajectory and returns are the ones in the cross-play's `episodes.csv`, to the last bit;
the replay only watches world `config` of the block. In a cooperative scenario a cross-play cell is the mean over
its partner seatings (`tournaments.seating`): a match is one of them, the partner's agent in `seat` beside the
team's others, and its return is that seating's (the cell's own on the diagonal, where every seating is the team).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from arena.configs import SET_SIZE
from arena.envs import BatchedEnv
from arena.errors import SettingsError
from arena.scenarios import NAMES, WorldState, get
from tournaments.evaluation import EvaluationSettings, evaluate
from tournaments.population import Member, PopulationError, for_scenario, load_population
from tournaments.seating import cooperative, partner_seating, partner_side, seated_teams


@dataclass(frozen=True)
class Match:
    scenario: str
    config: int
    normal: Member
    adversary: Member
    states: list[WorldState]  # world `config` (a batch of one) at the reset and after each step
    normal_return: np.ndarray  # (steps + 1,) the normal team's return so far, 0 at the reset
    adversary_return: np.ndarray  # NaN throughout in a cooperative scenario
    seat: str | None = None  # the partner's seat in a cooperative scenario


def team(path: str | Path, scenario: str | None = None) -> Member:
    """The one checkpoint at `path` (a checkpoint directory, or `random` with a scenario) as a replay's team."""
    members = load_population([path], [scenario] if scenario else NAMES)
    if scenario is not None:
        members = for_scenario(members, scenario)
    if len(members) != 1:
        raise PopulationError(f"{path}: a replay takes one checkpoint per side, found {len(members)}"
                              f"{' for ' + scenario if scenario else ''}; name a checkpoint directory")
    return members[0]


def record(normal: Member, adversary: Member, config: int, settings: EvaluationSettings,
           seat: str | None = None) -> Match:
    """Play the match on configuration `config` as the cross-play with `settings` plays it, and keep its steps;
    in a cooperative scenario `adversary` is the partner, in `seat` (`tournaments.seating.partner_seating`)."""
    if normal.scenario != adversary.scenario:
        raise PopulationError(f"the teams are from different scenarios: {normal.label} ({normal.scenario}) and "
                              f"{adversary.label} ({adversary.scenario})")
    spec = get(normal.scenario)
    if not 0 <= config < SET_SIZE:
        raise SettingsError(f"configuration {config} is not in the fixed set (0-{SET_SIZE - 1})")
    seating = partner_seating(spec, seat)
    normal_rows = [spec.agents.index(agent) for agent in spec.normal_team]
    adversary_rows = [spec.agents.index(agent) for agent in spec.adversary_team]
    states: list[WorldState] = []
    returns: list[Tensor] = []

    def watch(lo: int, env: BatchedEnv, rewards: Tensor | None) -> None:
        if not lo <= config < lo + env.num_envs:
            return
        assert env.state is not None
        one = config - lo
        states.append(WorldState(*(field[..., one:one + 1].clone() for field in env.state)))
        if rewards is not None:  # summed in the evaluation's own dtype and order, so the totals are its returns
            returns.append(returns[-1] + rewards[:, one])
        else:
            returns.append(torch.zeros(spec.num_agents, dtype=dtype, device=settings.device))

    dtype = getattr(torch, settings.dtype)
    teams = seated_teams(spec, seating, normal.team("normal", dtype, settings.device),
                         adversary.team(partner_side(spec), dtype, settings.device))
    evaluate(spec.name, *teams, replace(settings, count=config + 1), watch=watch)
    so_far = torch.stack(returns)  # (steps + 1, N)
    return Match(spec.name, config, normal, adversary, states,
                 so_far[:, normal_rows].mean(1).double().cpu().numpy(),
                 so_far[:, adversary_rows].mean(1).double().cpu().numpy(),
                 seating.second[0] if cooperative(spec) else None)
