"""The report's tables, computed from tidy results, and written as CSV, Markdown and LaTeX.

Every estimate carries a 95% interval and the counts behind it: normal and adversary runs (checkpoints), and
episodes. Intervals come from the run jackknife of `results.statistics` (training runs deleted within their
algorithm, a run's normal and adversary teams together; configuration blocks; t with Satterthwaite's degrees of
freedom). Cross-play cells hold cross-run pairs unless the report is asked for `pairs` "all" (`results.runs`);
`self_play` sets each algorithm's co-trained pairs beside its cross-run pairs. Disruption intervals delete
victims, their disruptor seeds with them.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from arena.files import write_csv, write_text
from results.labels import BASELINES, algorithm_label, algorithm_order, scenario_label, scenario_order
from results.loading import SEAT, ReportError
from results.runs import ScenarioRuns, victim_cells
from results.statistics import (
    CONFIDENCE,
    Cell,
    Estimate,
    improvement_indicator,
    no_interval,
    probability_of_improvement,
    run_difference,
    run_mean,
)
from results.statistics import normalised_scores as normalised


def _ordered(frame: pd.DataFrame, algorithm_columns: list[str]) -> pd.DataFrame:
    """Rows in the paper's scenario order, then algorithm order, whatever order the data came in."""
    keys = {"env": {name: i for i, name in enumerate(scenario_order(frame["env"].unique()))}}
    for column in algorithm_columns:
        keys[column] = {name: i for i, name in enumerate(algorithm_order(frame[column].unique()))}
    order = sorted(range(len(frame)), key=lambda i: tuple(keys[c][frame[c].iloc[i]] for c in keys))
    return frame.iloc[order].reset_index(drop=True)


def factor_array(rows: pd.DataFrame, axes: list[str], value: str) -> np.ndarray:
    """A tidy frame -> an array with one axis per factor in `axes` (NaN where a combination is missing)."""
    series = rows.set_index(axes)[value]
    if series.index.has_duplicates:
        raise ReportError(f"duplicate results for the same {', '.join(axes)}")
    levels = [sorted(rows[axis].unique()) for axis in axes]
    full = series.reindex(pd.MultiIndex.from_product(levels, names=axes))
    return full.to_numpy(dtype=np.float64).reshape([len(level) for level in levels])


def _columns(prefix: str, estimate: Estimate) -> dict[str, float]:
    low, high = estimate.interval(CONFIDENCE)
    return {prefix: estimate.value, f"{prefix}_low": low, f"{prefix}_high": high}


def _estimate(games: ScenarioRuns, cell: Cell) -> Estimate:
    return games.mean(cell) if games.has_pairs(cell) else no_interval(float("nan"))


def crossplay_matrix(scenarios: Mapping[str, ScenarioRuns]) -> pd.DataFrame:
    """Per scenario and (normal algorithm, adversary algorithm): the mean normal-team return over every pair
    of a normal and an adversary run (the scenario's `pairs`: cross-run by default) and configuration, its CI,
    and the counts behind it."""
    rows = []
    for env, games in scenarios.items():
        for normal, adversary in itertools.product(sorted(games.algorithms("normal")),
                                                   sorted(games.algorithms("adversary"))):
            cell = games.cell(normal, adversary)
            present = ~np.isnan(games.cell(normal, adversary, pairs="all").values)
            if not present.any():
                continue
            present = ~np.isnan(cell.values)
            rows.append({"env": env, "normal_algo": normal, "adversary_algo": adversary,
                         **_columns("normal_reward", _estimate(games, cell)),
                         "normal_seeds": int(present.any((1, 2)).sum()),
                         "adversary_seeds": int(present.any((0, 2)).sum()), "pairs": int(present.any(2).sum()),
                         "configs": int(present.any((0, 1)).sum()), "episodes": int(present.sum())})
    return _ordered(pd.DataFrame(rows), ["normal_algo", "adversary_algo"])


def self_play(scenarios: Mapping[str, ScenarioRuns]) -> pd.DataFrame:
    """Per scenario and trained algorithm: its co-trained pairs (a run's normal team against its own adversary)
    beside its cross-run pairs (runs of the same algorithm, different runs), and their difference."""
    rows = []
    for env, games in scenarios.items():
        both = (games.algorithms("normal") & games.algorithms("adversary")) - set(BASELINES)
        for algo in algorithm_order(both):
            together, apart = games.cell(algo, algo, pairs="co-trained"), games.cell(algo, algo, pairs="cross-run")
            if not games.has_pairs(together) or not games.has_pairs(apart):
                continue
            rows.append({"env": env, "algo": algo, **_columns("co_trained", games.mean(together)),
                         **_columns("cross_run", games.mean(apart)),
                         **_columns("difference", run_difference(together, apart, games.design)),
                         "runs": len(together.runs[0])})
    columns = ["env", "algo", "co_trained", "co_trained_low", "co_trained_high", "cross_run", "cross_run_low",
               "cross_run_high", "difference", "difference_low", "difference_high", "runs"]
    return _ordered(pd.DataFrame(rows, columns=columns), ["algo"]) if rows else pd.DataFrame(columns=columns)


def normalised_scores(scenarios: Mapping[str, ScenarioRuns]) -> pd.DataFrame:
    """Figure 2's 0-1 scores: per scenario, (x - min) / (max - min) over the algorithm-level cells' mean normal
    rewards x, so each scenario spans exactly 0..1. Intervals come from `statistics.normalised_scores`, which
    recomputes the min and max in every jackknife deletion and clips to [0, 1]. Baseline teams (`random`) are
    left out: the scores compare trained teams, as the paper's figure does."""
    frames = []
    for env, games in scenarios.items():
        normal_algos = algorithm_order(games.algorithms("normal") - set(BASELINES))
        adversary_algos = algorithm_order(games.algorithms("adversary") - set(BASELINES))
        if not normal_algos or not adversary_algos:
            continue
        normal_runs, adversary_runs = games.teams("normal", None), games.teams("adversary", None)
        cell = games.cell_of(normal_runs, adversary_runs)
        normal_groups = np.array([normal_algos.index(a) for a in games.normal["algo"][normal_runs]])
        adversary_groups = np.array([adversary_algos.index(a) for a in games.adversary["algo"][adversary_runs]])
        score, low, high = normalised(cell, normal_groups, adversary_groups, games.design)
        rows = []
        for i, a in enumerate(normal_algos):
            for j, b in enumerate(adversary_algos):
                block = cell.values[normal_groups == i][:, adversary_groups == j]
                if np.isnan(block).all():
                    continue
                rows.append({"env": env, "normal_algo": a, "adversary_algo": b, "score": score[i, j],
                             "score_low": low[i, j], "score_high": high[i, j],
                             "normal_reward": float(np.nanmean(block))})
        if not rows:
            continue
        scored = pd.DataFrame(rows)
        scored["raw_min"], scored["raw_max"] = scored["normal_reward"].min(), scored["normal_reward"].max()
        frames.append(scored)
    if not frames:
        return pd.DataFrame(columns=["env", "normal_algo", "adversary_algo", "score", "score_low", "score_high",
                                     "normal_reward", "raw_min", "raw_max"])
    return _ordered(pd.concat(frames, ignore_index=True), ["normal_algo", "adversary_algo"])


def head_to_head(scenarios: Mapping[str, ScenarioRuns]) -> pd.DataFrame:
    """Per scenario and ordered pair of normal algorithms (X before Y in algorithm order): the probability that
    X's normal team scores above Y's against the same adversary on the same configuration (ties count half),
    over every X run x Y run x adversary x configuration (an adversary co-trained with either normal team left
    out), with its CI."""
    rows = []
    for env, games in scenarios.items():
        algos = algorithm_order(games.algorithms("normal"))
        adversaries = games.teams("adversary", None)
        cells = {algo: games.cell_of(games.teams("normal", algo), adversaries) for algo in algos}
        for i, x in enumerate(algos):
            for y in algos[i + 1:]:
                cell = Cell(improvement_indicator(cells[x].values, cells[y].values),
                            (cells[x].runs[0], cells[y].runs[0], adversaries))
                estimate = probability_of_improvement(cell, games.design) if games.has_pairs(cell) else \
                    no_interval(float("nan"))
                rows.append({"env": env, "algo_x": x, "algo_y": y, **_columns("probability", estimate),
                             "x_seeds": len(cell.runs[0]), "y_seeds": len(cell.runs[1]),
                             "adversaries": len(adversaries), "configs": cell.values.shape[-1]})
    columns = ["env", "algo_x", "algo_y", "probability", "probability_low", "probability_high", "x_seeds",
               "y_seeds", "adversaries", "configs"]
    return _ordered(pd.DataFrame(rows, columns=columns), ["algo_x", "algo_y"]) if rows else pd.DataFrame(
        columns=columns)


def disruption_robustness(final: pd.DataFrame) -> pd.DataFrame:
    """Per scenario and victim algorithm: the frozen normal team's reward before disruptor training (episode 0),
    at the end, and the gap, each with a CI from deleting victims (their disruptor seeds with them)."""
    rows = []
    for env, runs in final.groupby("env"):
        for victim in algorithm_order(runs["victim_algo"].unique()):
            entry: dict[str, object] = {"env": env, "victim_algo": victim}
            for column, name in (("initial_normal_reward", "initial"), ("final_normal_reward", "final"),
                                 ("gap", "gap")):
                cells, design = victim_cells(runs, column)
                entry.update(_columns(name, run_mean(cells[victim], design)))
            own = runs[runs.victim_algo == victim]
            entry.update({"victim_seeds": own["victim_sha256"].nunique(),
                          "disruptor_seeds": own["disruptor_seed"].nunique(), "runs": len(own),
                          "episodes": int(own["episodes"].max())})
            rows.append(entry)
    return _ordered(pd.DataFrame(rows), ["victim_algo"])


def disruption_by_seat(final: pd.DataFrame) -> pd.DataFrame:
    """`disruption_robustness` per seat, for the scenarios whose victims had a disruptor per seat (a cooperative
    team, `tournaments.seating`): each seat's runs alone, so the weakest seat shows. Ordered by scenario, seat,
    then victim algorithm. A scenario is seated when a victim and disruptor seed have more than one run, not
    when the column has several values: a part written before the column existed reads "" beside a later
    part's name for the same whole adversary side."""
    if SEAT not in final.columns:
        return pd.DataFrame()
    runs_per_seed = final.groupby(["env", "victim_sha256", "disruptor_seed"], observed=True)[SEAT].transform("size")
    seated = final[runs_per_seed.groupby(final["env"], observed=True).transform("max") > 1]
    frames = []
    for env in scenario_order(seated["env"].unique()):
        for seat in sorted(seated.loc[seated["env"] == env, SEAT].unique()):
            frame = disruption_robustness(seated[(seated["env"] == env) & (seated[SEAT] == seat)])
            frame.insert(1, "seat", seat)
            frames.append(frame)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def curve_bands(curves: pd.DataFrame) -> pd.DataFrame:
    """Figure 3's lines: per scenario, victim algorithm and episode, the mean normal reward over runs with a CI
    from deleting victims (runs that stopped early drop out of later points)."""
    rows = []
    for (env, episode), points in curves.groupby(["env", "episode"]):
        cells, design = victim_cells(points, "normal_reward")
        for victim, cell in cells.items():
            low, high = run_mean(cell, design).interval(CONFIDENCE)
            rows.append({"env": env, "victim_algo": victim, "episode": episode,
                         "mean": float(np.nanmean(cell.values)), "low": low, "high": high,
                         "runs": int((~np.isnan(cell.values)).sum())})
    return pd.DataFrame(rows)


# ---- writing -----------------------------------------------------------------------------------------------


def _interval(frame: pd.DataFrame, prefix: str, digits: int) -> pd.Series:
    def shown(row: pd.Series) -> str:
        if np.isnan(row[prefix]):
            return "no pairs"
        if np.isnan(row[prefix + "_low"]):
            return f"{row[prefix]:.{digits}f} (no interval)"
        return f"{row[prefix]:.{digits}f} [{row[prefix + '_low']:.{digits}f}, {row[prefix + '_high']:.{digits}f}]"

    return frame.apply(shown, axis=1)


def display(table: pd.DataFrame, intervals: dict[str, str], counts: list[str], digits: int = 3) -> pd.DataFrame:
    """A table for reading: the paper's names, each estimate as 'value [low, high]', then the counts."""
    shown = pd.DataFrame()
    for column in table.columns:
        if column == "env":
            shown["Scenario"] = table["env"].map(scenario_label)
        elif column.endswith("algo") or column in ("algo_x", "algo_y"):
            shown[column.replace("_algo", "").replace("algo_", "").replace("_", " ").capitalize()] = \
                table[column].map(algorithm_label)
    for prefix, title in intervals.items():
        shown[title] = _interval(table, prefix, digits)
    for column in counts:
        shown[column.replace("_", " ")] = table[column]
    return shown


def write_table(shown: pd.DataFrame, numbers: pd.DataFrame, stem: Path, caption: str) -> list[Path]:
    """`numbers` as `<stem>.csv`, and `shown` as `<stem>.md` and `<stem>.tex` (a booktabs table)."""
    paths = [stem.with_suffix(".csv"), stem.with_suffix(".md"), stem.with_suffix(".tex")]
    write_csv(numbers, paths[0])
    write_text(paths[1], shown.to_markdown(index=False) + "\n")
    latex = (shown.style.hide(axis="index").format(escape="latex").format_index(escape="latex", axis=1)
             .to_latex(caption=caption, hrules=True, position="t", position_float="centering"))
    write_text(paths[2], latex)
    return paths
