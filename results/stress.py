"""Robustness curves from `arena stress` runs: the perturbed team's return against the threat's strength, per
algorithm, with the report's calibrated intervals (`results.statistics`), the area under each curve, and
comparisons between algorithms.

Each strength of a threat is a cross-play of its own (normal runs x adversary runs x configurations, the
threat's variants averaged per combination, e.g. a fault of each agent in turn), on one population, so every
strength is a cell of the same `RunDesign` and any combination of strengths is one statistic under one
jackknife: deleting a run deletes it at every strength at once. With `--side adversary` the adversary team is
the perturbed one and plays the "normal" role here.

- Curve point: the mean return of an algorithm's perturbed teams over cross-run pairs with every trained team
  of the other side, and the configurations, at one strength.
- Area: the trapezoid area under the curve divided by the strength range, i.e. the mean return over the
  strengths evaluated (in return units, comparable with the strength-0 point).
- Drop: the return at strength 0 minus the area; the degradation an algorithm suffers over the range.
- Comparisons: for each pair of algorithms, the difference of areas and of drops (a negative drop difference
  means the first algorithm degrades more slowly).
- Verdicts on the drops: over every (scenario, threat) comparison of the same pair of algorithms and side (a
  family), Holm's procedure on the drop differences' two-sided p-values at 5% family-wise; a rejected comparison
  says the first algorithm degrades more slowly (a negative difference) or more quickly (positive), the others
  are undecided at the sample size. `tests/test_calibration.py` shows the intervals and the family's error rate.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator

import numpy as np
import pandas as pd
from statsmodels.stats.multitest import multipletests

from results.labels import BASELINES, algorithm_order
from results.loading import ReportError
from results.runs import ScenarioRuns
from results.statistics import Cell, Estimate, RunDesign

KEYS = ["env", "threat", "side"]
SIDES = ("normal", "adversary")
FAMILY_ERROR = 0.05  # Holm's family-wise level over a family of drop comparisons
FAMILY = ["first_algo", "second_algo", "side"]
SLOWER, QUICKER, UNDECIDED, NO_INTERVAL = ("degrades more slowly", "degrades more quickly", "undecided",
                                           "no interval")


def perturbed_view(frame: pd.DataFrame, side: str) -> pd.DataFrame:
    """The episodes with the perturbed team in the normal role, the threat's variants averaged per normal
    checkpoint, adversary checkpoint and configuration."""
    if side == "adversary":
        swap = {f"{a}_{c}": f"{b}_{c}" for a, b in itertools.permutations(SIDES) for c in
                ("checkpoint", "algo", "sha256", "reward")}
        frame = frame.rename(columns=swap)
    labels = ["normal_checkpoint", "normal_algo", "normal_sha256", "adversary_checkpoint", "adversary_algo",
              "adversary_sha256", "config"]
    return (frame.assign(**{label: strings(frame[label]) for label in labels[:-1]})
            .groupby(labels, sort=False, observed=True)[["normal_reward", "adversary_reward"]].mean().reset_index())


def strings(column: pd.Series) -> pd.Series:
    """A label column as strings. A categorical's categories are converted once and taken by code; pandas'
    astype(str) converts row by row (19 of perturbed_view's 28 s on 2 million rows, profiled)."""
    if not isinstance(column.dtype, pd.CategoricalDtype) or column.isna().any():
        return column.astype(str)
    names = column.cat.categories.astype(str).to_numpy(dtype=object)
    return pd.Series(names[column.cat.codes.to_numpy()], index=column.index, name=column.name)


def by_strength(episodes: pd.DataFrame) -> Iterator[tuple[tuple[str, str, str], list[float], list[ScenarioRuns]]]:
    """Per (scenario, threat, side): its strengths and one ScenarioRuns per strength, on one run index."""
    for key, group in episodes.groupby(KEYS, sort=False, observed=True):
        env, threat, side = (str(k) for k in key)
        strengths = sorted(float(s) for s in group["strength"].unique())
        runs = [ScenarioRuns(perturbed_view(group[group["strength"] == s], side)) for s in strengths]
        if any(r.runs != runs[0].runs or not np.array_equal(r.configs, runs[0].configs) for r in runs):
            raise ReportError(f"{env} {threat}: the strengths were evaluated on different teams or configurations")
        yield (env, threat, side), strengths, runs


def algorithms(runs: ScenarioRuns) -> list[str]:
    return algorithm_order([a for a in runs.algorithms("normal") if a not in BASELINES])


def area_weights(strengths: list[float]) -> np.ndarray:
    """Trapezoid weights on the strengths whose sum over a curve is its area divided by the strength range."""
    x = np.asarray(strengths)
    if len(x) == 1:
        return np.ones(1)
    widths = np.diff(x)
    weights = np.zeros(len(x))
    weights[:-1] += widths / 2
    weights[1:] += widths / 2
    return weights / (x[-1] - x[0])


def drop_weights(strengths: list[float]) -> np.ndarray:
    """Weights whose sum over a curve is its strength-0 point minus its area."""
    weights = -area_weights(strengths)
    weights[0] += 1.0
    return weights


def curve_cells(runs: list[ScenarioRuns], algorithm: str) -> list[Cell]:
    """The algorithm's perturbed teams against every trained team of the other side, at each strength."""
    return [r.cell(normal=algorithm, adversary=None) for r in runs]


def combined(design: RunDesign, cells: list[Cell], weights: np.ndarray) -> list[Estimate]:
    """sum_k weights_k * mean(cells_k), one per replicate of the cells (one for a report's data), with its
    jackknife interval (every run deleted at every strength)."""
    return design.estimate(lambda r, b: sum(w * design.cell_mean(c, r, b) for w, c in
                                            zip(weights, cells, strict=True)))


def row(estimate: Estimate, name: str) -> dict[str, float]:
    return {name: estimate.value, f"{name}_low": estimate.low, f"{name}_high": estimate.high}


def holm_verdicts(differences: np.ndarray, p_values: np.ndarray,
                  level: float = FAMILY_ERROR) -> tuple[np.ndarray, np.ndarray]:
    """(Holm-adjusted p-values, verdicts) of one family of drop differences; a comparison without an interval
    (NaN p) is left out of the family and says so."""
    differences, p_values = np.asarray(differences, float), np.asarray(p_values, float)
    adjusted = np.full(len(p_values), np.nan)
    verdict = np.full(len(p_values), NO_INTERVAL, dtype=object)
    valid = np.isfinite(p_values)
    if valid.any():
        rejected, adjusted[valid], _, _ = multipletests(p_values[valid], alpha=level, method="holm")
        verdict[valid] = np.where(rejected, np.where(differences[valid] < 0, SLOWER, QUICKER), UNDECIDED)
    return adjusted, verdict


def robustness_curves(episodes: pd.DataFrame) -> pd.DataFrame:
    """Per scenario, threat, side, algorithm and strength: the mean return of the perturbed teams with its
    interval, and how many teams, opponents and configurations it rests on."""
    rows = []
    for (env, threat, side), strengths, runs in by_strength(episodes):
        for algorithm in algorithms(runs[0]):
            for strength, scenario_runs, cell in zip(strengths, runs, curve_cells(runs, algorithm), strict=True):
                if not scenario_runs.has_pairs(cell):
                    continue
                rows.append({"env": env, "threat": threat, "side": side, "algo": algorithm, "strength": strength,
                             **row(scenario_runs.mean(cell), "mean"), "teams": len(cell.runs[0]),
                             "opponents": len(cell.runs[1]), "configs": len(scenario_runs.configs)})
    return pd.DataFrame(rows)


def areas(episodes: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(per scenario, threat, side and algorithm: the area and the drop with intervals; per pair of algorithms:
    the differences of their areas and of their drops, with intervals)."""
    table, comparisons = [], []
    for (env, threat, side), strengths, runs in by_strength(episodes):
        design, weights, drops = runs[0].design, area_weights(strengths), drop_weights(strengths)
        cells = {a: curve_cells(runs, a) for a in algorithms(runs[0])
                 if all(r.has_pairs(c) for r, c in zip(runs, curve_cells(runs, a), strict=True))}
        ids = {"env": env, "threat": threat, "side": side}
        for algorithm, own in cells.items():
            table.append({**ids, "algo": algorithm, "strengths": len(strengths),
                          **row(combined(design, own, weights)[0], "area"),
                          **row(combined(design, own, drops)[0], "drop")})
        for first, second in itertools.combinations(cells, 2):
            both = cells[first] + cells[second]
            drop = combined(design, both, np.concatenate([drops, -drops]))[0]
            comparisons.append({**ids, "first_algo": first, "second_algo": second,
                                **row(combined(design, both, np.concatenate([weights, -weights]))[0],
                                      "area_difference"),
                                **row(drop, "drop_difference"), "drop_difference_p": drop.p_two_sided()})
    return pd.DataFrame(table), with_verdicts(pd.DataFrame(comparisons))


def with_verdicts(comparisons: pd.DataFrame) -> pd.DataFrame:
    """The comparisons with their drops' Holm-adjusted p-values and verdicts, family by family."""
    if comparisons.empty:
        return comparisons
    comparisons = comparisons.copy()
    comparisons["drop_holm_p"], comparisons["drop_verdict"] = np.nan, UNDECIDED
    for _, family in comparisons.groupby(FAMILY, sort=False):
        adjusted, verdict = holm_verdicts(family["drop_difference"].to_numpy(),
                                          family["drop_difference_p"].to_numpy())
        comparisons.loc[family.index, "drop_holm_p"] = adjusted
        comparisons.loc[family.index, "drop_verdict"] = verdict
    return comparisons
