"""Aggregates across scenarios on normalised scores, by rliable's definitions (Agarwal et al. 2021, "Deep RL at
the edge of the statistical precipice"), the convention marl-eval reports in.

Scores: per scenario, each trained normal run's mean return against the scenario's trained adversaries (the
report's pairs, cross-run by default; configurations averaged), on Figure 2's scale: (x - min) / (max - min),
min and max the scenario's lowest and highest algorithm-level cell means of trained teams
(`results.tables.normalised_scores`), so a run may score outside 0..1. The scenarios are the tasks.

Metrics, per algorithm, over its runs' scores on every task: the interquartile mean (the mean of the middle 50%
of all its scores), the mean and the median of the per-task mean scores, the optimality gap (1 minus the mean
of the scores capped at 1), the probability of improvement P(X > Y) (per task, the share of (X run, Y run) pairs
where X scores higher, ties half, which is Mann-Whitney U over the pairs; averaged over tasks), and the
performance profile (the share of scores above tau). Intervals: rliable's stratified bootstrap (runs drawn
with replacement within each task, `BOOTSTRAP` draws, percentile 95%).

rliable itself is not a dependency: rliable 1.2.0 requires arch < 8, and arch 7.x fails to import beside pandas
3 (which this project's `pandas>=2.1` resolves to); its metrics are the few numpy lines below, tested on the
examples rliable publishes with its own tests.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats

from results.labels import BASELINES, algorithm_order, scenario_order
from results.runs import ScenarioRuns
from results.statistics import CONFIDENCE
from results.tables import normalised_scores

BOOTSTRAP = 2000
TAUS = np.linspace(0.0, 1.0, 21)  # performance-profile thresholds (runs may score beyond them)

Scores = list[np.ndarray]  # one algorithm's scores: per task, its runs' scores (runs last; any leading axes are
# bootstrap draws, computed at once)


def iqm(scores: Scores) -> np.ndarray:
    """Interquartile mean of every run's score on every task (rliable's `aggregate_iqm`)."""
    return stats.trim_mean(np.concatenate(scores, axis=-1), proportiontocut=0.25, axis=-1)


def mean(scores: Scores) -> np.ndarray:
    """Mean over tasks of the mean score over runs."""
    return np.mean([task.mean(axis=-1) for task in scores], axis=0)


def median(scores: Scores) -> np.ndarray:
    """Median over tasks of the mean score over runs."""
    return np.median([task.mean(axis=-1) for task in scores], axis=0)


def optimality_gap(scores: Scores, gamma: float = 1.0) -> np.ndarray:
    """How far the scores fall short of `gamma`: gamma minus the mean of min(score, gamma)."""
    return gamma - np.minimum(np.concatenate(scores, axis=-1), gamma).mean(axis=-1)


def probability_of_improvement(x: Scores, y: Scores) -> np.ndarray:
    """P(X > Y): per task, the share of (X run, Y run) pairs where X scores higher (ties half); mean over tasks."""
    return np.mean([((a[..., :, None] > b[..., None, :]) + 0.5 * (a[..., :, None] == b[..., None, :])).mean((-1, -2))
                    for a, b in zip(x, y, strict=True)], axis=0)


def profile(scores: Scores, taus: np.ndarray = TAUS) -> np.ndarray:
    """The share of all scores above each tau (taus last)."""
    pooled = np.concatenate(scores, axis=-1)
    return (pooled[..., None, :] > np.asarray(taus)[:, None]).mean(axis=-1)


METRICS: dict[str, Callable[[Scores], np.ndarray]] = {"iqm": iqm, "mean": mean, "median": median,
                                                      "optimality_gap": optimality_gap}


def _draws(scores: Scores, rng: np.random.Generator) -> Scores:
    """BOOTSTRAP stratified bootstrap draws at once: each task's runs drawn with replacement, (draws, runs)."""
    return [task[rng.integers(0, len(task), (BOOTSTRAP, len(task)))] for task in scores]


def _interval(draws: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    tail = (1 - CONFIDENCE) / 2 * 100
    return np.percentile(draws, tail, axis=0), np.percentile(draws, 100 - tail, axis=0)


def run_scores(scenarios: Mapping[str, ScenarioRuns]) -> pd.DataFrame:
    """Every trained normal run's normalised score per scenario (module docstring): env, algo, checkpoint, score."""
    bounds = normalised_scores(scenarios).groupby("env")[["raw_min", "raw_max"]].first()
    rows = []
    for env, games in scenarios.items():
        if env not in bounds.index:
            continue
        low, high = bounds.loc[env]
        adversaries = games.teams("adversary", None)
        for run in games.teams("normal", None):
            values = games.cell_of(np.array([run]), adversaries).values
            if np.isnan(values).all():
                continue
            rows.append({"env": env, "algo": games.normal["algo"][run], "checkpoint": games.normal["checkpoint"][run],
                         "score": (float(np.nanmean(values)) - low) / (high - low)})
    return pd.DataFrame(rows, columns=["env", "algo", "checkpoint", "score"])


@dataclass
class Aggregates:
    scores: pd.DataFrame  # run_scores
    metrics: pd.DataFrame  # algo, metric, value, value_low, value_high, runs, tasks
    improvement: pd.DataFrame  # algo_x, algo_y, probability, probability_low, probability_high
    profiles: pd.DataFrame  # algo, tau, fraction, low, high


def aggregates(scenarios: Mapping[str, ScenarioRuns], seed: int = 0) -> Aggregates:
    """The metrics of every trained algorithm over the scenarios where it has normal runs (those where every
    trained algorithm has, so that all are compared on the same tasks)."""
    scores = run_scores(scenarios)
    algos = [a for a in algorithm_order(scores["algo"].unique()) if a not in BASELINES]
    tasks = [env for env in scenario_order(scores["env"].unique())
             if set(algos) <= set(scores.loc[scores["env"] == env, "algo"])]
    by_algo = {a: [scores.loc[(scores["env"] == env) & (scores["algo"] == a), "score"].to_numpy() for env in tasks]
               for a in algos}
    rng = np.random.default_rng(seed)
    draws = {a: _draws(by_algo[a], rng) for a in algos} if tasks else {}
    metrics, improvement, profiles = [], [], []
    for a in algos if tasks else []:
        for name, metric in METRICS.items():
            low, high = _interval(metric(draws[a]))
            metrics.append({"algo": a, "metric": name, "value": float(metric(by_algo[a])), "value_low": float(low),
                            "value_high": float(high), "runs": int(sum(len(t) for t in by_algo[a])),
                            "tasks": len(tasks)})
        low, high = _interval(profile(draws[a]))
        profiles += [{"algo": a, "tau": tau, "fraction": f, "low": lo, "high": hi}
                     for tau, f, lo, hi in zip(TAUS, profile(by_algo[a]), low, high, strict=True)]
    for i, x in enumerate(algos if tasks else []):
        for y in algos[i + 1:]:
            low, high = _interval(probability_of_improvement(draws[x], draws[y]))
            improvement.append({"algo_x": x, "algo_y": y,
                                "probability": float(probability_of_improvement(by_algo[x], by_algo[y])),
                                "probability_low": float(low), "probability_high": float(high),
                                "tasks": len(tasks)})
    return Aggregates(scores,
                      pd.DataFrame(metrics, columns=["algo", "metric", "value", "value_low", "value_high", "runs",
                                                     "tasks"]),
                      pd.DataFrame(improvement, columns=["algo_x", "algo_y", "probability", "probability_low",
                                                         "probability_high", "tasks"]),
                      pd.DataFrame(profiles, columns=["algo", "tau", "fraction", "low", "high"]))
