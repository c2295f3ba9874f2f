"""The empirical two-role game of one scenario as the ratings read it, at the level of teams (each checkpoint's
normal team and adversary team) or of algorithms (each algorithm's runs taken together).

From one scenario's cross-play (`results.runs.ScenarioRuns`, one per side's own return) this keeps, per block
of configurations, what every rating needs, so that a game whose runs and configuration blocks are weighted (a
jackknife deletion, a bootstrap draw) is a few contractions away:

- payoffs: each side's mean own return per (normal entity, adversary entity): the normal team's return for
  the normal side and the adversary team's own reward for the adversary side (the scenarios are not zero-sum,
  so neither is derived from the other);
- comparisons: per role, how often entity e's team scored above (or level with) entity f's against the same
  opponent on the same configuration: the per-cell comparisons that `results.tables.head_to_head` averages;
- matches: per role, one match per (opponent team, configuration block), the role's entities ranked by their
  mean return over the block.

An algorithm's results are the weighted mean over its runs, over the pairs the report's cells hold (`pairs`:
cross-run by default, so a run's normal team never meets its own adversary); the team-level game holds every
pair, co-trained ones included (its diagonal), because a game needs every cell.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from results.labels import algorithm_order
from results.runs import ScenarioRuns

LEVELS = ("team", "algorithm")
ROLES = ("normal", "adversary")


@dataclass(frozen=True)
class Game:
    """One weighting of the game. Per role: the entities' names and algorithms, the role's own payoff as
    (normal entities, adversary entities), the comparisons (wins and draws, entity x entity) and the matches
    (per match, each entity's score, NaN where it does not play)."""

    names: dict[str, list[str]]
    algos: dict[str, list[str]]
    payoffs: dict[str, np.ndarray]
    wins: dict[str, np.ndarray]
    draws: dict[str, np.ndarray]
    matches: dict[str, list[np.ndarray]]

    def size(self, role: str) -> int:
        return len(self.names[role])


class GameData:
    """One scenario's results kept per configuration block, from which `game` builds any weighting."""

    def __init__(self, normal: ScenarioRuns, adversary: ScenarioRuns, blocks: int) -> None:
        """`normal` and `adversary`: the same episodes, holding the normal team's return and the adversary's
        own; `blocks`: how many contiguous blocks the configurations are cut into (each at least one)."""
        if normal.runs != adversary.runs:
            raise ValueError("the normal and adversary results are of different runs")
        self.design, self.pairs = normal.design, normal.pairs
        configs = normal.values.shape[-1]
        self.starts = np.array([b[0] for b in np.array_split(np.arange(configs), min(blocks, configs))])
        runs = len(normal.runs)
        baseline = np.isin(np.arange(runs), normal.baselines)
        same = np.eye(runs, dtype=bool) & ~baseline[:, None]  # a run's own two teams (co-trained)
        self.allowed = {"cross-run": ~same, "co-trained": same | baseline[:, None] | baseline[None, :],
                        "all": np.ones((runs, runs), dtype=bool)}[self.pairs].astype(np.float64)
        # per role, values as (own run, opponent run, configuration)
        own = {"normal": normal.values, "adversary": adversary.values.transpose(1, 0, 2)}
        labels = {"normal": normal.normal, "adversary": normal.adversary}
        self.teams, self.algo, self.label = {}, {}, {}
        self.sums, self.counts, self.wins, self.draws = {}, {}, {}, {}
        played = ~np.isnan(normal.values)  # every match has a normal return, whether the adversary's is known or not
        played_in = {"normal": played.any((1, 2)), "adversary": played.any((0, 2))}
        for role in ROLES:
            values = own[role]
            present = ~np.isnan(values)
            self.teams[role] = np.flatnonzero(played_in[role])  # the runs that play this role
            self.algo[role], self.label[role] = labels[role]["algo"], labels[role]["checkpoint"]
            self.sums[role] = np.add.reduceat(np.where(present, values, 0.0), self.starts, axis=-1)
            self.counts[role] = np.add.reduceat(present.astype(np.float64), self.starts, axis=-1)
            wins, draws = np.zeros((runs, runs, runs, len(self.starts))), np.zeros((runs, runs, runs,
                                                                                   len(self.starts)))
            for x in self.teams[role]:  # x against every x', facing the same opponent on the same configuration
                both = present[x][None] & present
                wins[x] = np.add.reduceat((values[x][None] > values) & both, self.starts, axis=-1)
                draws[x] = np.add.reduceat((values[x][None] == values) & both, self.starts, axis=-1)
            self.wins[role], self.draws[role] = wins, draws

    @property
    def blocks(self) -> int:
        return len(self.starts)

    def entities(self, level: str, role: str) -> tuple[list[str], list[str], np.ndarray]:
        """The role's entities at `level`: names, algorithms, and membership (entities, runs)."""
        teams, algo = self.teams[role], self.algo[role]
        runs = len(algo)
        if level == "team":
            membership = np.zeros((len(teams), runs))
            membership[np.arange(len(teams)), teams] = 1.0
            return [str(self.label[role][t]) for t in teams], [str(algo[t]) for t in teams], membership
        names = algorithm_order(algo[teams])
        membership = np.array([[1.0 if t in teams and algo[t] == name else 0.0 for t in range(runs)]
                               for name in names]).reshape(len(names), runs)
        return names, names, membership

    def game(self, level: str, runs: np.ndarray | None = None, blocks: np.ndarray | None = None) -> Game:
        """The game at `level` ("team" or "algorithm") with run weights `runs` (runs,) and configuration-block
        weights `blocks` (blocks,), integers (deletions are 0, bootstrap draws counts); default all 1."""
        w = np.ones(len(self.design.strata)) if runs is None else np.asarray(runs, dtype=np.float64)
        u = np.ones(self.blocks) if blocks is None else np.asarray(blocks, dtype=np.float64)
        allowed = np.ones_like(self.allowed) if level == "team" else self.allowed
        entities = {role: self.entities(level, role) for role in ROLES}
        names, algos, payoffs, wins, draws, matches = {}, {}, {}, {}, {}, {}
        for role, other in (("normal", "adversary"), ("adversary", "normal")):
            names[role], algos[role], own = entities[role]
            opponents = entities[other][2]
            pair = allowed * w[:, None] * w[None, :]  # (own run, opponent run)
            totals, counts = self.sums[role] @ u, self.counts[role] @ u
            with np.errstate(invalid="ignore", divide="ignore"):
                payoff = (own @ (pair * totals) @ opponents.T) / (own @ (pair * counts) @ opponents.T)
            payoffs[role] = payoff if role == "normal" else payoff.T  # always (normal, adversary)
            # comparisons against opponents both teams may meet, weighted by the opponent's and both teams' weights
            faced = allowed * w[None, :]
            weigh = np.einsum("xo,yo->xyo", faced, allowed)
            won = np.einsum("xyok,k,xyo->xy", self.wins[role], u, weigh)
            level_ = np.einsum("xyok,k,xyo->xy", self.draws[role], u, weigh)
            scale = own * w[None, :]
            wins[role] = np.rint(scale @ won @ scale.T) * (1 - np.eye(len(own)))
            draws[role] = np.rint(scale @ level_ @ scale.T) * (1 - np.eye(len(own)))
            # matches: one per (opponent run, block), repeated as often as both are weighted
            with np.errstate(invalid="ignore", divide="ignore"):
                scores = (np.einsum("ex,xo,xok->oke", scale, allowed, self.sums[role])
                          / np.einsum("ex,xo,xok->oke", scale, allowed, self.counts[role]))
            repeats = np.rint(w[:, None] * u[None, :]).astype(np.int64)
            matches[role] = [scores[o, k] for o in self.teams[other] for k in range(self.blocks)
                             for _ in range(repeats[o, k])]
        return Game(names, algos, payoffs, wins, draws, matches)
