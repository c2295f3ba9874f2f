"""The report's tables, computed from tidy results, and written as CSV, Markdown and LaTeX.

Every estimate carries a 95% interval and the counts behind it: normal and adversary seeds (checkpoints), and
episodes. Cross-play intervals come from the run bootstrap (`results.runs`, `statistics.RunDesign`: training runs
resampled within their algorithm, a run's normal and adversary teams as one draw, and configurations);
disruption and probability-of-improvement intervals from `statistics.crossed_mean`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from arena.files import write_csv, write_text
from results.labels import BASELINES, algorithm_label, algorithm_order, scenario_label, scenario_order
from results.runs import ScenarioRuns
from results.statistics import Estimate, crossed_mean, improvement_indicator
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
        raise ValueError(f"duplicate results for the same {', '.join(axes)}")
    levels = [sorted(rows[axis].unique()) for axis in axes]
    full = series.reindex(pd.MultiIndex.from_product(levels, names=axes))
    return full.to_numpy(dtype=np.float64).reshape([len(level) for level in levels])


def _columns(prefix: str, estimate: Estimate) -> dict[str, float]:
    return {prefix: estimate.value, f"{prefix}_low": estimate.low, f"{prefix}_high": estimate.high}


def crossplay_matrix(episodes: pd.DataFrame) -> pd.DataFrame:
    """Per scenario and (normal algorithm, adversary algorithm): the mean normal-team return over every normal
    seed x adversary seed x configuration, its CI, and the counts behind it."""
    rows = []
    for env, games in episodes.groupby("env"):
        runs = ScenarioRuns(games)
        for (normal, adversary), played in games.groupby(["normal_algo", "adversary_algo"]):
            cell = runs.cell_of(played)
            cube = cell.values[:, :, np.isin(runs.configs, played.config.unique())]
            rows.append({"env": env, "normal_algo": normal, "adversary_algo": adversary,
                         **_columns("normal_reward", runs.mean(cell)),
                         "normal_seeds": cube.shape[0], "adversary_seeds": cube.shape[1], "configs": cube.shape[2],
                         "episodes": int(np.isfinite(cube).sum())})
    return _ordered(pd.DataFrame(rows), ["normal_algo", "adversary_algo"])


def normalised_scores(episodes: pd.DataFrame) -> pd.DataFrame:
    """Figure 2's 0-1 scores: per scenario, (x - min) / (max - min) over the algorithm-level cells' mean normal
    rewards x, so each scenario spans exactly 0..1. Intervals come from `statistics.normalised_scores`, which
    recomputes the min and max in every resample: they stay in [0, 1] and widen when cells are hard to tell
    apart. Baseline teams (`random`) are left out: the scores compare trained teams, as the paper's figure does."""
    frames = []
    trained = ~episodes.normal_algo.isin(BASELINES) & ~episodes.adversary_algo.isin(BASELINES)
    for env, games in episodes[trained].groupby("env"):
        normal_algos = algorithm_order(games["normal_algo"].unique())
        adversary_algos = algorithm_order(games["adversary_algo"].unique())
        normal = games.drop_duplicates("normal_sha256").set_index("normal_sha256")["normal_algo"].sort_index()
        adversary = games.drop_duplicates("adversary_sha256").set_index("adversary_sha256")["adversary_algo"]
        adversary = adversary.sort_index()
        runs = ScenarioRuns(games)
        score, low, high = normalised(runs.cell_of(games), normal.map(normal_algos.index).to_numpy(),
                                      adversary.map(adversary_algos.index).to_numpy(), runs.design)
        means = games.groupby(["normal_algo", "adversary_algo"])["normal_reward"].mean()
        rows = [{"env": env, "normal_algo": a, "adversary_algo": b, "score": score[i, j], "score_low": low[i, j],
                 "score_high": high[i, j], "normal_reward": means.get((a, b), np.nan)}
                for i, a in enumerate(normal_algos) for j, b in enumerate(adversary_algos) if (a, b) in means]
        frame = pd.DataFrame(rows)
        frame["raw_min"], frame["raw_max"] = frame["normal_reward"].min(), frame["normal_reward"].max()
        frames.append(frame)
    return _ordered(pd.concat(frames, ignore_index=True), ["normal_algo", "adversary_algo"])


def head_to_head(episodes: pd.DataFrame) -> pd.DataFrame:
    """Per scenario and ordered pair of normal algorithms (X before Y in algorithm order): the probability that
    X's normal team scores above Y's against the same adversary on the same configuration (ties count half),
    over every X seed x Y seed x adversary checkpoint x configuration, with its CI."""
    rows = []
    for env, games in episodes.groupby("env"):
        algos = algorithm_order(games["normal_algo"].unique())
        cubes = {algo: factor_array(games[games.normal_algo == algo], ["normal_sha256", "adversary_sha256",
                                                                        "config"], "normal_reward") for algo in algos}
        for i, x in enumerate(algos):
            for y in algos[i + 1:]:
                estimate = crossed_mean(improvement_indicator(cubes[x], cubes[y]))
                rows.append({"env": env, "algo_x": x, "algo_y": y, **_columns("probability", estimate),
                             "x_seeds": cubes[x].shape[0], "y_seeds": cubes[y].shape[0],
                             "adversaries": cubes[x].shape[1], "configs": cubes[x].shape[2]})
    columns = ["env", "algo_x", "algo_y", "probability", "probability_low", "probability_high", "x_seeds",
               "y_seeds", "adversaries", "configs"]
    return _ordered(pd.DataFrame(rows, columns=columns), ["algo_x", "algo_y"]) if rows else pd.DataFrame(
        columns=columns)


def disruption_robustness(final: pd.DataFrame) -> pd.DataFrame:
    """Per scenario and victim algorithm: the frozen normal team's reward before disruptor training (episode 0),
    at the end, and the gap, each with a CI over victim seeds x disruptor seeds."""
    rows = []
    for (env, victim), runs in final.groupby(["env", "victim_algo"]):
        entry: dict[str, object] = {"env": env, "victim_algo": victim}
        for column, name in (("initial_normal_reward", "initial"), ("final_normal_reward", "final"),
                             ("gap", "gap")):
            entry.update(_columns(name, crossed_mean(factor_array(runs, ["victim_sha256", "disruptor_seed"], column))))
        entry.update({"victim_seeds": runs["victim_sha256"].nunique(),
                      "disruptor_seeds": runs["disruptor_seed"].nunique(), "runs": len(runs),
                      "episodes": int(runs["episodes"].max())})
        rows.append(entry)
    return _ordered(pd.DataFrame(rows), ["victim_algo"])


def curve_bands(curves: pd.DataFrame) -> pd.DataFrame:
    """Figure 3's lines: per scenario, victim algorithm and episode, the mean normal reward over runs with a CI
    over victim seeds x disruptor seeds (runs that stopped early drop out of later points)."""
    rows = []
    for (env, victim, episode), points in curves.groupby(["env", "victim_algo", "episode"]):
        estimate = crossed_mean(factor_array(points, ["victim_sha256", "disruptor_seed"], "normal_reward"))
        rows.append({"env": env, "victim_algo": victim, "episode": episode, "mean": estimate.value,
                     "low": estimate.low, "high": estimate.high, "runs": len(points)})
    return pd.DataFrame(rows)


# ---- writing -----------------------------------------------------------------------------------------------


def _interval(frame: pd.DataFrame, prefix: str, digits: int) -> pd.Series:
    return frame.apply(lambda row: f"{row[prefix]:.{digits}f} [{row[prefix + '_low']:.{digits}f}, "
                                   f"{row[prefix + '_high']:.{digits}f}]", axis=1)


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
