"""The training runs behind one scenario's cross-play: which run gave each team, its results as one array, and
the jackknife design.

A checkpoint (one weights file, one sha256) is one training run, which gave both a normal team and an adversary
team; its stratum is the algorithm (or algorithms) its teams were trained with, and the baselines (`random`)
are fixed strata. The scenario's episodes become one array (normal run, adversary run, configuration), built
once, and every cell is a selection of it, so any two cells can be compared under one design.

Pairs. A run's normal team against its own adversary (a co-trained pair) played that opponent for the whole of
training; a pair from different runs did not. Cells hold cross-run pairs only (`PAIRS` "cross-run", the
default); "co-trained" selects the co-trained pairs alone, and "all" brings both back, the estimand of the
record's first report.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from arena.errors import SettingsError
from results.labels import BASELINES
from results.loading import SEAT, ReportError
from results.statistics import Cell, Estimate, RunDesign, run_mean

PAIRS = ("cross-run", "co-trained", "all")


class ScenarioRuns:
    def __init__(self, games: pd.DataFrame, pairs: str = "cross-run", value: str = "normal_reward") -> None:
        """`games`: one scenario's tidy cross-play episodes; `pairs`: which (normal run, adversary run) pairs a
        cell holds unless a call says otherwise (module docstring); `value`: the result each cell holds (the
        normal team's return, or the adversary team's own, "adversary_reward")."""
        if pairs not in PAIRS:
            raise SettingsError(f"unknown pairs {pairs!r}; choose from {', '.join(PAIRS)}")
        self.pairs = pairs
        # each role's codes, then one index over the runs of both roles (no copy of the label columns)
        found = [pd.factorize(games[f"{side}_sha256"]) for side in ("normal", "adversary")]
        shas = np.array(sorted({str(sha) for _, uniques in found for sha in uniques}))
        self.runs = {str(sha): i for i, sha in enumerate(shas)}
        normal_code, adversary_code = (np.searchsorted(shas, np.asarray(uniques).astype(str))[codes]
                                       for codes, uniques in found)
        config_code, configs = pd.factorize(games["config"], sort=True)
        self.configs = np.asarray(configs)
        self.normal: dict[str, np.ndarray] = {}  # per label column: each run's normal team's label ('' if none)
        self.adversary: dict[str, np.ndarray] = {}
        for side, code, labels in (("normal", normal_code, self.normal),
                                   ("adversary", adversary_code, self.adversary)):
            first = pd.Series(np.arange(len(code))).groupby(code).first()  # one row per run in this role
            for column in ("algo", "checkpoint"):
                label = np.full(len(shas), "", dtype=object)
                if f"{side}_{column}" in games:
                    label[first.index] = games[f"{side}_{column}"].iloc[first.to_numpy()].astype(str).to_numpy()
                labels[column] = label
        algos = [sorted({a for a in (self.normal["algo"][r], self.adversary["algo"][r]) if a})
                 for r in range(len(shas))]
        names = sorted({"+".join(a) for a in algos})
        fixed = frozenset(r for r, a in enumerate(algos) if set(a) <= set(BASELINES))
        self.baselines = np.array(sorted(fixed), dtype=np.int64)  # untrained: never a co-trained pair
        self.design = RunDesign(np.array([names.index("+".join(a)) for a in algos]), len(self.configs), fixed)
        self.values = np.full((len(shas), len(shas), len(self.configs)), np.nan)
        flat = (normal_code.astype(np.int64) * len(shas) + adversary_code) * len(self.configs) + config_code
        if len(flat) and np.bincount(flat, minlength=self.values.size).max() > 1:
            raise ReportError("duplicate results for the same normal team, adversary and configuration")
        self.values.reshape(-1)[flat] = games[value].to_numpy(dtype=np.float64)

    def algorithms(self, side: str) -> set[str]:
        """The algorithms that play `side` here."""
        return {str(a) for a in (self.normal if side == "normal" else self.adversary)["algo"] if a}

    def teams(self, side: str, wanted: str | None, column: str = "algo") -> np.ndarray:
        """The runs whose `side` team is `wanted` (an algorithm, or a checkpoint when `column` is
        "checkpoint"); None takes every trained team (all but the baselines)."""
        labels = (self.normal if side == "normal" else self.adversary)
        if wanted is None:
            algo = labels["algo"]
            return np.flatnonzero((algo != "") & ~np.isin(algo, list(BASELINES)))
        return np.flatnonzero(labels[column] == wanted)

    def cell(self, normal: str | None = None, adversary: str | None = None, column: str = "algo",
             pairs: str | None = None) -> Cell:
        """Normal returns of `normal` vs `adversary` teams (see `teams`), over the pairs `pairs` (default: this
        object's)."""
        return self.cell_of(self.teams("normal", normal, column), self.teams("adversary", adversary, column), pairs)

    def cell_of(self, normal_runs: np.ndarray, adversary_runs: np.ndarray, pairs: str | None = None) -> Cell:
        """The results of these normal runs' teams against these adversary runs' teams."""
        values = self.values[np.ix_(normal_runs, adversary_runs)]
        same = (normal_runs[:, None] == adversary_runs[None, :]) & ~np.isin(normal_runs, self.baselines)[:, None]
        pairs = pairs or self.pairs
        if pairs == "cross-run":
            values = np.where(same[:, :, None], np.nan, values)
        elif pairs == "co-trained":
            values = np.where(same[:, :, None], values, np.nan)
        return Cell(values, (normal_runs, adversary_runs))

    def mean(self, cell: Cell) -> Estimate:
        return run_mean(cell, self.design)

    def has_pairs(self, cell: Cell) -> bool:
        return bool((~np.isnan(cell.values)).any())


def by_scenario(episodes: pd.DataFrame, pairs: str = "cross-run") -> dict[str, ScenarioRuns]:
    """Every scenario's runs, built once for all the tables and claims of a report."""
    return {str(env): ScenarioRuns(frame, pairs) for env, frame in episodes.groupby("env", sort=True, observed=True)}


def victim_cells(runs: pd.DataFrame, value: str) -> tuple[dict[str, Cell], RunDesign]:
    """Disruption results as cells: per victim algorithm, (victims, disruptor seeds) of `value` (NaN where a
    run is missing; the mean over a cooperative victim's seats), and the design that deletes victims within
    their algorithm, the seeds nested in them."""
    if SEAT in runs.columns:  # a cooperative victim has a disruptor per seat: a seed's result is their mean
        if runs.duplicated(["victim_sha256", "disruptor_seed", SEAT]).any():
            raise ReportError("duplicate results for the same victim, disruptor seed and seat")
        runs = runs.groupby(["victim_sha256", "disruptor_seed"], as_index=False, observed=True).agg(
            **{value: (value, "mean"), "victim_algo": ("victim_algo", "first")})
    victims = sorted(runs["victim_sha256"].unique())
    seeds = sorted(runs["disruptor_seed"].unique())
    algo_of = runs.drop_duplicates("victim_sha256").set_index("victim_sha256")["victim_algo"]
    algos = sorted(set(algo_of))
    series = runs.set_index(["victim_sha256", "disruptor_seed"])[value]
    if series.index.has_duplicates:
        raise ReportError("duplicate results for the same victim and disruptor seed")
    full = series.reindex(pd.MultiIndex.from_product([victims, seeds])).to_numpy(dtype=np.float64)
    full = full.reshape(len(victims), len(seeds))
    cells = {}
    for algo in algos:
        own = np.flatnonzero(algo_of.reindex(victims).to_numpy() == algo)
        cells[str(algo)] = Cell(full[own], (own,))
    strata = np.array([algos.index(algo_of[v]) for v in victims])
    return cells, RunDesign(strata, len(seeds), crossed=False)
