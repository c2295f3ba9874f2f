"""The training runs behind one scenario's cross-play: which run gave each team, and the bootstrap design.

A checkpoint (one weights file, one sha256) is one training run, which gave both a normal team and an adversary
team; its stratum is the algorithm (or algorithms) its teams were trained with. Cells of the cross-play are built
over a common list of configurations, so that any two of them can be compared under one `RunDesign` resample.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from results.labels import BASELINES
from results.statistics import Cell, Estimate, RunDesign, run_difference, run_mean

AXES = ["normal_sha256", "adversary_sha256", "config"]


class ScenarioRuns:
    def __init__(self, games: pd.DataFrame) -> None:
        """`games`: one scenario's tidy cross-play episodes."""
        self.games = games
        algos: dict[str, set[str]] = {}
        for side in ("normal", "adversary"):
            for sha, algo in zip(games[f"{side}_sha256"], games[f"{side}_algo"], strict=True):
                algos.setdefault(sha, set()).add(algo)
        self.runs = {sha: i for i, sha in enumerate(sorted(algos))}
        strata = {name: k for k, name in enumerate(sorted({"+".join(sorted(a)) for a in algos.values()}))}
        self.configs = sorted(games.config.unique())
        self.design = RunDesign(np.array([strata["+".join(sorted(algos[sha]))] for sha in self.runs]),
                                len(self.configs))

    def cell(self, normal: str | None = None, adversary: str | None = None, column: str = "algo") -> Cell:
        """Normal returns of `normal` vs `adversary` teams: an algorithm, or a checkpoint when `column` is
        "checkpoint"; None takes every trained team (all but the baselines)."""
        games = self.games
        keep = pd.Series(True, index=games.index)
        for side, wanted in (("normal", normal), ("adversary", adversary)):
            keep &= games[f"{side}_{column}"] == wanted if wanted is not None else \
                ~games[f"{side}_algo"].isin(BASELINES)
        return self.cell_of(games[keep])

    def cell_of(self, rows: pd.DataFrame) -> Cell:
        """Any subset of the scenario's episodes as a cell, over all of the scenario's configurations."""
        levels = [sorted(rows.normal_sha256.unique()), sorted(rows.adversary_sha256.unique()), self.configs]
        series = rows.set_index(AXES)["normal_reward"]
        if series.index.has_duplicates:
            raise ValueError("duplicate results for the same normal team, adversary and configuration")
        values = series.reindex(pd.MultiIndex.from_product(levels, names=AXES)).to_numpy(dtype=np.float64)
        return Cell(values.reshape([len(level) for level in levels]),
                    np.array([self.runs[sha] for sha in levels[0]]), np.array([self.runs[sha] for sha in levels[1]]))

    def difference(self, x: Cell, y: Cell) -> Estimate:
        return run_difference(x, y, self.design)

    def mean(self, cell: Cell) -> Estimate:
        return run_mean(cell, self.design)
