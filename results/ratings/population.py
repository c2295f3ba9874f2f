"""Ratings of a cross-play population, per scenario and level (teams, algorithms), with intervals and rank
stability, and each algorithm's exploitability where disruption runs are given.

- Intervals: the report's jackknife (`results.statistics.RunDesign.estimate`), the rating recomputed on the
  game with each training run deleted in turn within its algorithm (both its teams at once) and with each
  configuration block deleted, t intervals with Satterthwaite's degrees of freedom, clipped to the rating's
  range. At the algorithm level both parts apply; a team (a checkpoint) is a fixed object, so at the team
  level only the configuration blocks are deleted.
- Rank stability: a bootstrap of the same units (runs drawn with replacement within their algorithm, random
  teams kept; configuration blocks drawn with replacement; teams fixed at the team level), `resamples` draws;
  the share of draws in which each entity keeps the rank it has on the full data (1 = best in its role).
- Exploitability: the drop in the normal team's return that a disruptor (a best response trained against the
  frozen team, `arena disrupt`) inflicts: `results.tables.disruption_robustness`'s gap per victim algorithm,
  and per victim checkpoint the mean gap over its disruptor seeds.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats

from arena.settings import setting
from results.labels import BASELINES, algorithm_order, scenario_order
from results.ratings import RATINGS, Rating
from results.ratings.game import LEVELS, ROLES, GameData
from results.runs import ScenarioRuns
from results.statistics import CONFIDENCE, RunDesign
from results.tables import disruption_robustness, head_to_head
from tournaments.seating import cooperative_scenario

COLUMNS = ["env", "level", "rating", "role", "entity", "algo", "value", "value_low", "value_high", "rank",
           "rank_stability", "exploitability", "exploitability_low", "exploitability_high", "note"]


@dataclass(frozen=True)
class RatingSettings:
    """How ratings are resampled; every field is an `arena rate` flag."""

    blocks: int = setting(5, "Configuration blocks: the configurations are cut into this many contiguous "
                              "blocks, the units the jackknife deletes and the bootstrap draws (and openskill's "
                              "matches).")
    resamples: int = setting(10, "Bootstrap draws for the rank stability.")
    seed: int = setting(0, "Seed of the bootstrap draws.")

    def __post_init__(self) -> None:
        if self.blocks < 1 or self.resamples < 1:
            raise ValueError(f"--blocks and --resamples must be at least 1 (got {self.blocks}, {self.resamples})")


@dataclass
class Ratings:
    table: pd.DataFrame  # COLUMNS: one row per scenario, level, rating, role and entity
    sweep: pd.DataFrame  # alpha-Rank's sweep: env, level, alpha, role, entity, algo, mass
    agreement: pd.DataFrame  # per scenario and rating: its normal-role order against the decided head-to-heads


TIE = 1e-6  # values this close, relative to the largest, share a rank (the convex solvers stop about 1e-7 short)


def _ranks(values: np.ndarray) -> np.ndarray:
    """1 for the highest value; ties share the better rank."""
    if not np.isfinite(values).all():
        return np.full(len(values), np.nan)
    scale = max(float(np.abs(values).max()), 1e-300)
    return stats.rankdata(-np.round(values / scale / TIE), method="min")


def _bootstrap(design: RunDesign, blocks: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray] | None:
    """One draw of run weights and block weights, or None when nothing can be drawn."""
    groups = [g for g in design.groups() if len(g) > 1]
    if not groups and blocks < 2:
        return None
    runs = np.ones(len(design.strata))
    for g in groups:
        runs[g] = rng.multinomial(len(g), np.full(len(g), 1 / len(g)))
    return runs, rng.multinomial(blocks, np.full(blocks, 1 / blocks)).astype(np.float64)


def _level(env: str, level: str, data: GameData, settings: RatingSettings) -> tuple[list[dict], list[pd.DataFrame]]:
    full = data.game(level)
    rows: list[dict] = []
    defined: list[tuple[str, Rating]] = []
    for name, rating in RATINGS.items():
        reason = rating.undefined(full)
        if reason:
            rows += [{"env": env, "level": level, "rating": name, "role": role, "note": f"not defined: {reason}"}
                     for role in ROLES]
        else:
            defined.append((name, rating.calibrated(full)))
    if not defined:
        return rows, []
    sizes = [full.size(role) for role in ROLES]
    fixed = frozenset(range(len(data.design.strata))) if level == "team" else data.design.fixed
    design = RunDesign(data.design.strata, data.blocks, fixed)

    def statistic(runs: np.ndarray, blocks: np.ndarray) -> np.ndarray:
        out = []
        for w, u in zip(runs, blocks, strict=True):
            game = data.game(level, w, u)
            out.append(np.concatenate([rated[role] for _, rating in defined
                                       for rated in [rating.rate(game)] for role in ROLES]))
        return np.array(out)

    estimates = design.estimate(statistic, CONFIDENCE)
    values = np.array([e.value for e in estimates])
    rng = np.random.default_rng(settings.seed)
    draws = [d for d in (_bootstrap(design, data.blocks, rng) for _ in range(settings.resamples)) if d is not None]
    resampled = statistic(np.array([d[0] for d in draws]), np.array([d[1] for d in draws])) if draws else None
    details, offset = [], 0
    for name, rating in defined:
        for role, size in zip(ROLES, sizes, strict=True):
            part = slice(offset, offset + size)
            offset += size
            ranks = _ranks(values[part])
            kept = (np.mean([(_ranks(r[part]) == ranks) for r in resampled], axis=0) if resampled is not None
                    else np.full(size, np.nan))
            low, high = np.array([e.low for e in estimates[part]]), np.array([e.high for e in estimates[part]])
            if rating.bounds is not None:
                low, high = np.clip(low, *rating.bounds), np.clip(high, *rating.bounds)
            for i in range(size):
                rows.append({"env": env, "level": level, "rating": name, "role": role, "entity": full.names[role][i],
                             "algo": full.algos[role][i], "value": values[part][i], "value_low": low[i],
                             "value_high": high[i], "rank": ranks[i], "rank_stability": kept[i], "note": ""})
        sweep = rating.details(full) if level == "algorithm" else pd.DataFrame()  # drawn per algorithm only
        if len(sweep):
            details.append(sweep.assign(env=env, level=level, rating=name))
    return rows, details


def exploitability(table: pd.DataFrame, final: pd.DataFrame) -> pd.DataFrame:
    """`table` with the disruptors' drop beside the normal-role ratings of the victims they were trained on."""
    gaps = disruption_robustness(final).rename(columns={"victim_algo": "entity", "gap": "exploitability",
                                                        "gap_low": "exploitability_low",
                                                        "gap_high": "exploitability_high"})
    algorithm = gaps[["env", "entity", "exploitability", "exploitability_low", "exploitability_high"]].assign(
        level="algorithm", role="normal")
    team = (final.groupby(["env", "victim_checkpoint"], as_index=False)["gap"].mean()
            .rename(columns={"victim_checkpoint": "entity", "gap": "exploitability"}).assign(level="team",
                                                                                          role="normal"))
    found = pd.concat([algorithm, team], ignore_index=True).astype({"entity": str, "env": str})
    keys = ["env", "level", "role", "entity"]
    # a table of "not defined" rows only (a cooperative scenario's) has no entity, read as a float column
    merged = table.drop(columns=["exploitability", "exploitability_low", "exploitability_high"]).astype(
        {"entity": object}).merge(found, on=keys, how="left")
    return merged[COLUMNS]


def agreement(table: pd.DataFrame, scenarios: Mapping[str, ScenarioRuns]) -> pd.DataFrame:
    """Per scenario and rating: the head-to-head comparisons of normal algorithms that are decided (the 95%
    interval of P(X > Y) excludes 0.5), and those the rating's algorithm-level order contradicts."""
    duel = head_to_head(scenarios)
    rows = []
    rated = table[(table.level == "algorithm") & (table.role == "normal") & table.value.notna()]
    for (env, name), ratings in rated.groupby(["env", "rating"], sort=False):
        value = dict(zip(ratings.entity, ratings.value, strict=True))
        decided, against = 0, []
        for row in duel[duel.env == env].itertuples():
            if row.algo_x in BASELINES or row.algo_y in BASELINES or row.algo_x not in value or \
                    row.algo_y not in value or not row.probability_low <= row.probability_high:
                continue
            if row.probability_low > 0.5 or row.probability_high < 0.5:
                decided += 1
                better, worse = (row.algo_x, row.algo_y) if row.probability_low > 0.5 else (row.algo_y, row.algo_x)
                if value[better] < value[worse]:
                    against.append(f"{better} > {worse}")
        rows.append({"env": env, "rating": name, "decided": decided, "contradicted": len(against),
                     "which": "; ".join(against)})
    return pd.DataFrame(rows, columns=["env", "rating", "decided", "contradicted", "which"])


def rate(episodes: pd.DataFrame, settings: RatingSettings | None = None, pairs: str = "cross-run",
         final: pd.DataFrame | None = None) -> Ratings:
    """Every registered rating of every scenario in `episodes` (tidy cross-play results), at both levels."""
    settings = settings or RatingSettings()
    rows: list[dict] = []
    sweeps: list[pd.DataFrame] = []
    scenarios = {}
    for env in scenario_order(episodes["env"].unique()):
        games = episodes[episodes["env"] == env]
        if cooperative_scenario(str(env)):  # partner cross-play: the partners are no adversaries to rate
            rows += [{"env": env, "level": level, "rating": name, "role": role,
                      "note": "not defined: no adversary returns (a cooperative scenario has one role)"}
                     for level in LEVELS for name in RATINGS for role in ROLES]
            continue
        scenarios[env] = ScenarioRuns(games, pairs)
        data = GameData(scenarios[env], ScenarioRuns(games, pairs, value="adversary_reward"), settings.blocks)
        for level in LEVELS:
            found, details = _level(env, level, data, settings)
            rows += found
            sweeps += details
    table = pd.DataFrame(rows).reindex(columns=COLUMNS)
    table["note"] = table["note"].fillna("")
    if final is not None:
        table = exploitability(table, final)
    order = {name: i for i, name in enumerate(algorithm_order(table["algo"].dropna().unique()))}
    table = table.assign(_algo=table["algo"].map(order)).sort_values(
        ["env", "level", "rating", "role", "_algo", "entity"], key=lambda c: c.map(
            {n: i for i, n in enumerate(scenario_order(table["env"].unique()))}) if c.name == "env" else c,
        kind="stable").drop(columns="_algo").reset_index(drop=True)
    sweep = pd.concat(sweeps, ignore_index=True) if sweeps else pd.DataFrame(
        columns=["env", "level", "rating", "alpha", "role", "entity", "algo", "mass"])
    return Ratings(table, sweep, agreement(table, scenarios))
