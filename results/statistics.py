"""Intervals and tests for designs whose independent units are training runs, calibrated at 3-10 runs.

A cross-play number is a mean over (normal team, adversary team, configuration) combinations. The independent
units are the training runs: each run gave one normal team and one adversary team, and an algorithm's runs are
draws from one distribution. Configurations are a second, crossed random factor (draws from mpe2's reset
distribution, shared by every cell). Disruption numbers are means over victims (runs) and disruptor seeds
nested in them.

The method: a stratified delete-one-run jackknife for the variance, a grouped jackknife over configuration
blocks added to it, and a t reference distribution with Satterthwaite's degrees of freedom.

- Runs. Within each stratum (an algorithm's runs) every run is deleted in turn, *both of its teams at once*, and
  the statistic is recomputed; the stratum's variance is (n - 1) / n * sum_i (theta_(-i) - mean)^2. For a
  difference of per-run means of two algorithms this is exactly Welch's variance, and the degrees of freedom
  below are exactly Welch's, so a comparison that varies one side only is Welch's t-test on per-run aggregates;
  for a mean over pairs of runs (a cell of cross-play) it is the jackknife of a two-sample U-statistic, which
  errs on the side of too wide (the Efron-Stein inequality).
- Configurations. The configurations are cut into `CONFIG_BLOCKS` contiguous blocks; deleting each block in
  turn gives the configurations' variance the same way (with n = blocks). Summing the two parts is the variance
  of a crossed design that leaves the run x configuration interaction in both (conservative, and negligible at
  2500 configurations). Disruptor seeds are nested in victims: they are never deleted on their own, a victim's
  deletion takes its seeds with it.
- Reference distribution. t with df = V^2 / sum_k V_k^2 / (n_k - 1) over the parts k (Satterthwaite).
  A percentile bootstrap over 3 runs has the spread of the runs' empirical distribution, about (n - 1) / n of
  the sampling variance, with normal rather than t quantiles; at 3 runs that decided 11-19% of null
  comparisons instead of 5%. `tests/test_calibration.py` simulates crossed random-effects nulls at 3, 5 and
  10 runs per algorithm and checks this method's false-decision rates and coverage.

Runs of a stratum of one (the random team, or a checkpoint a comparison is about) are fixed by design and
never deleted. An estimate that depends on an algorithm seen through one run has no interval (NaN bounds and
standard error): nothing measures its spread. A statistic a jackknife deletion leaves undefined (a cell with
no pairs left) has no interval either.

Probability of improvement (rliable's definition): P(X > Y) is the mean, over pairs of an X run's team and a Y
run's team and over shared partners and configurations, of 1[x > y] + 0.5 * 1[x = y]; its interval comes from
the same jackknife.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy import special, stats

CONFIDENCE = 0.95
EQUIVALENCE_CONFIDENCE = 0.90  # two one-sided tests at 5% each: the difference's 90% interval
CONFIG_BLOCKS = 50
LOGIT_BOUND = 1e-6  # probabilities of exactly 0 or 1 have no logit: they are taken as this close to it


@dataclass(frozen=True)
class Estimate:
    """A point estimate with its CONFIDENCE interval and what the interval is made of: the standard error,
    Satterthwaite's degrees of freedom, and the variance parts (runs per stratum, then configurations), each as
    (levels it was estimated from, variance of the estimate). `low`, `high` and `se` are NaN when there is no
    interval."""

    value: float
    low: float
    high: float
    se: float = float("nan")
    df: float = float("nan")
    parts: tuple[tuple[int, float], ...] = ()  # per stratum of runs: (runs, variance)
    configs: tuple[int, float] = (0, 0.0)  # (configuration blocks, variance)
    logit: bool = False  # se, parts and the t interval are on the logit scale (a probability), bounds mapped back

    @property
    def has_interval(self) -> bool:
        return bool(np.isfinite(self.se))

    def interval(self, confidence: float = CONFIDENCE) -> tuple[float, float]:
        if not self.has_interval:
            return float("nan"), float("nan")
        if self.se == 0:
            return self.value, self.value
        half = stats.t.ppf((1 + confidence) / 2, self.df) * self.se
        if self.logit:
            centre = special.logit(np.clip(self.value, LOGIT_BOUND, 1 - LOGIT_BOUND))
            return float(special.expit(centre - half)), float(special.expit(centre + half))
        return self.value - half, self.value + half

    def p_above(self, reference: float = 0.0) -> float:
        """One-sided p-value of H0: true value <= reference (small when the estimate is clearly above)."""
        if not self.has_interval:
            return float("nan")
        if self.se == 0:
            return 0.0 if self.value > reference else 1.0
        return float(stats.t.sf((self.value - reference) / self.se, self.df))

    def p_below(self, reference: float = 0.0) -> float:
        """One-sided p-value of H0: true value >= reference."""
        if not self.has_interval:
            return float("nan")
        if self.se == 0:
            return 0.0 if self.value < reference else 1.0
        return float(stats.t.cdf((self.value - reference) / self.se, self.df))

    def p_two_sided(self, reference: float = 0.0) -> float:
        """Two-sided p-value of H0: true value == reference (NaN without an interval)."""
        if not self.has_interval:
            return float("nan")
        return min(1.0, 2 * min(self.p_above(reference), self.p_below(reference)))

    @property
    def var_configs(self) -> float:
        return self.configs[1]


def no_interval(value: float) -> Estimate:
    return Estimate(value, float("nan"), float("nan"))


def from_parts(value: float, parts: Sequence[tuple[int, float]], configs: tuple[int, float],
               confidence: float = CONFIDENCE) -> Estimate:
    """An Estimate from its variance parts: (levels, variance) per stratum and for the configurations."""
    pieces = [(n, v) for n, v in (*parts, configs) if n > 1]
    variance = sum(v for _, v in pieces)
    if not np.isfinite(variance):
        return no_interval(value)
    if variance == 0:
        return Estimate(value, value, value, 0.0, float("inf"), tuple(parts), configs)
    df = variance**2 / sum(v**2 / (n - 1) for n, v in pieces if v > 0)
    found = Estimate(value, float("nan"), float("nan"), float(np.sqrt(variance)), float(df), tuple(parts), configs)
    low, high = found.interval(confidence)
    return replace(found, low=low, high=high)


@dataclass(frozen=True)
class Cell:
    """Results with one axis per team role and the configurations (or disruptor seeds) last, NaN where not
    observed, and the training run behind each level of each team axis (indices into a `RunDesign`). Axes
    before the team axes, if any, are independent replicates (simulated datasets): every statistic is computed
    for each of them."""

    values: np.ndarray
    runs: tuple[np.ndarray, ...]

    def __post_init__(self) -> None:
        lead = self.values.ndim - 1 - len(self.runs)
        if lead < 0:
            raise ValueError(f"a cell of {self.values.ndim} axes has runs for at most {self.values.ndim - 1}")
        for axis, runs in enumerate(self.runs, start=lead):
            if len(runs) != self.values.shape[axis]:
                raise ValueError(f"axis {axis} has {self.values.shape[axis]} levels and {len(runs)} runs")


@dataclass(frozen=True)
class RunDesign:
    """The random factors: runs in strata (an algorithm's runs; a stratum given as `fixed` is not resampled,
    like the random team) and the last axis of every cell, `configs` levels, crossed (configurations: deleted
    in blocks) or nested in the runs (disruptor seeds: never deleted on their own)."""

    strata: np.ndarray  # (runs,) the stratum of each run
    configs: int
    fixed: frozenset[int] = frozenset()  # runs not resampled
    crossed: bool = True

    def fixing(self, runs: Sequence[int] | np.ndarray) -> RunDesign:
        return RunDesign(self.strata, self.configs, self.fixed | {int(r) for r in runs}, self.crossed)

    @property
    def starts(self) -> np.ndarray:
        """Where each configuration block starts: CONFIG_BLOCKS contiguous blocks when the last axis is
        crossed, one block (never deleted) when it is nested or has one level."""
        if not self.crossed or self.configs < 2:
            return np.zeros(1, dtype=np.int64)
        return np.array([b[0] for b in np.array_split(np.arange(self.configs), min(CONFIG_BLOCKS, self.configs))])

    def groups(self) -> list[np.ndarray]:
        """The runs of each stratum that is not fixed."""
        free = np.array([r not in self.fixed for r in range(len(self.strata))], dtype=bool)
        return [np.flatnonzero((self.strata == s) & free) for s in np.unique(self.strata[free])]

    def replicate_weights(self) -> tuple[np.ndarray, np.ndarray, list[tuple[str, int, int]]]:
        """Run weights (b, runs) and block weights (b, blocks) of the full data (row 0) and of every jackknife
        deletion, with what each row after the first deletes: ("run", stratum, run) or ("block", 0, block)."""
        rows: list[tuple[str, int, int]] = []
        for k, members in enumerate(g for g in self.groups() if len(g) > 1):
            rows += [("run", k, int(r)) for r in members]
        blocks = len(self.starts)
        if blocks > 1:
            rows += [("block", 0, g) for g in range(blocks)]
        runs, weights = np.ones((1 + len(rows), len(self.strata))), np.ones((1 + len(rows), blocks))
        for b, (kind, _, index) in enumerate(rows, start=1):
            (runs if kind == "run" else weights)[b, index] = 0.0
        return runs, weights, rows

    def block_sums(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A cell's values summed within each configuration block, and the number of observations summed."""
        if values.shape[-1] != self.configs:
            raise ValueError(f"the cell covers {values.shape[-1]} configurations, the design {self.configs}")
        present = ~np.isnan(values)
        return (np.add.reduceat(np.where(present, values, 0.0), self.starts, axis=-1),
                np.add.reduceat(present.astype(np.float64), self.starts, axis=-1))

    def cell_mean(self, cell: Cell, runs: np.ndarray, blocks: np.ndarray) -> np.ndarray:
        """Per row of weights: the weighted mean of a cell, a combination weighted by the product of its teams'
        run weights and its configuration block's weight."""

        def contract(array: np.ndarray) -> np.ndarray:
            out = np.moveaxis(np.tensordot(array, blocks, axes=([-1], [1])), -1, 0)  # (b, n_1 .. n_k)
            for axis_runs in reversed(cell.runs):
                out = np.einsum("b...k,bk->b...", out, runs[:, axis_runs])
            return out

        sums, counts = self.block_sums(cell.values)
        with np.errstate(invalid="ignore", divide="ignore"):
            return (contract(sums) / contract(counts)).reshape(len(runs), -1)

    def estimate(self, statistic: Callable[[np.ndarray, np.ndarray], np.ndarray],
                 confidence: float = CONFIDENCE) -> list[Estimate]:
        """`statistic(run weights (b, runs), block weights (b, blocks))` -> (b, k) estimates, each with its
        jackknife interval (module docstring)."""
        runs, blocks, rows = self.replicate_weights()
        # an unreplicated stratum the statistic depends on leaves it without an interval: test each by deletion
        lone = [int(g[0]) for g in self.groups() if len(g) == 1]
        extra = np.ones((len(lone), len(self.strata)))
        extra[np.arange(len(lone)), lone] = 0.0
        theta = np.asarray(statistic(np.vstack([runs, extra]), np.vstack([blocks, np.ones((len(lone),
                                                                                             blocks.shape[1]))])))
        full, replicates, lone_theta = theta[0], theta[1:len(runs)], theta[len(runs):]
        depends_on_lone = np.zeros(full.shape, dtype=bool)
        for row in lone_theta:
            depends_on_lone |= ~np.isclose(row, full, rtol=1e-12, atol=1e-12, equal_nan=False)
        kinds = np.array([kind == "run" for kind, _, _ in rows], dtype=bool)
        strata_of = np.array([k for _, k, _ in rows])
        estimates = []
        for j, value in enumerate(full):
            if np.isnan(value) or depends_on_lone[j]:
                estimates.append(no_interval(float(value)))
                continue
            parts = []
            for k in np.unique(strata_of[kinds]) if kinds.any() else []:
                jack = replicates[kinds & (strata_of == k), j]
                parts.append((len(jack), _jackknife_variance(jack)))
            block = replicates[~kinds, j]
            configs_part = (len(block), _jackknife_variance(block)) if len(block) else (0, 0.0)
            estimates.append(from_parts(float(value), parts, configs_part, confidence))
        return estimates


def _jackknife_variance(replicates: np.ndarray) -> float:
    """(n - 1) / n * sum (theta_i - mean)^2; NaN when a deletion left the statistic undefined."""
    n = len(replicates)
    if np.isnan(replicates).any():
        return float("nan")
    return float((n - 1) / n * np.sum((replicates - replicates.mean()) ** 2))


def run_means(cell: Cell, design: RunDesign, confidence: float = CONFIDENCE) -> list[Estimate]:
    """The mean of a cell, one per replicate of a cell with replicate axes, with its jackknife interval."""
    return design.estimate(lambda runs, blocks: design.cell_mean(cell, runs, blocks), confidence)


def run_differences(x: Cell, y: Cell, design: RunDesign, confidence: float = CONFIDENCE) -> list[Estimate]:
    """mean(x) - mean(y), one per replicate, with its jackknife interval (see `run_difference`)."""
    return design.estimate(lambda runs, blocks: design.cell_mean(x, runs, blocks) - design.cell_mean(y, runs, blocks),
                           confidence)


def run_mean(cell: Cell, design: RunDesign, confidence: float = CONFIDENCE) -> Estimate:
    """The mean of a cell with its jackknife interval; ValueError if nothing in it was observed."""
    if not (~np.isnan(cell.values)).any():
        raise ValueError("no observations to estimate from")
    return run_means(cell, design, confidence)[0]


def run_difference(x: Cell, y: Cell, design: RunDesign, confidence: float = CONFIDENCE) -> Estimate:
    """mean(x) - mean(y), whatever runs and configurations the cells share (an adversary, a normal team, or one
    run's two teams in different roles) deleted together, so shared effects cancel or add as they do in the
    difference; ValueError if either cell has no observation."""
    for cell in (x, y):
        if cell.values.shape[-1] != design.configs:
            raise ValueError(f"the cells cover {x.values.shape[-1]} and {y.values.shape[-1]} configurations, the "
                             f"design {design.configs}")
        if not (~np.isnan(cell.values)).any():
            raise ValueError("no observations to estimate from")
    return run_differences(x, y, design, confidence)[0]


def probability_of_improvement(cell: Cell, design: RunDesign, confidence: float = CONFIDENCE) -> Estimate:
    """The mean of an `improvement_indicator` cell: P(X > Y), with its jackknife interval on the logit scale
    and mapped back, so it stays in (0, 1) and keeps its level where P is far from one half (a t interval on
    the probability itself covered 0.5 only 91% of the time at 3 runs; `tests/test_calibration.py`)."""
    if not (~np.isnan(cell.values)).any():
        raise ValueError("no observations to estimate from")

    def statistic(runs: np.ndarray, blocks: np.ndarray) -> np.ndarray:
        return special.logit(np.clip(design.cell_mean(cell, runs, blocks), LOGIT_BOUND, 1 - LOGIT_BOUND))

    found = design.estimate(statistic, confidence)[0]
    value = float(design.cell_mean(cell, np.ones((1, len(design.strata))), np.ones((1, len(design.starts))))[0, 0])
    estimate = replace(found, value=value, logit=True)
    return replace(estimate, low=estimate.interval(confidence)[0], high=estimate.interval(confidence)[1])


def improvement_indicator(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """x (Sx, ...) and y (Sy, ...) scores on the same tasks -> (Sx, Sy, ...) of 1[x > y] + 0.5 * 1[x = y]
    (NaN where either is missing): a cell whose mean is the probability of improvement."""
    x, y = np.asarray(x, dtype=np.float64)[:, None], np.asarray(y, dtype=np.float64)[None, :]
    indicator = (x > y) + 0.5 * (x == y)
    return np.where(np.isnan(x) | np.isnan(y), np.nan, indicator)


def normalised_scores(cell: Cell, normal_groups: np.ndarray, adversary_groups: np.ndarray, design: RunDesign,
                      confidence: float = CONFIDENCE) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Figure 2's min-max scores of cell means, with intervals that include the uncertainty of the min and max.

    `cell` holds every normal team against every adversary team (NaN for pairs left out); `normal_groups` and
    `adversary_groups` give each team's algorithm as an integer. Cell (g, h) is the mean over the normal teams
    of group g, the adversary teams of group h and the configurations; its score is (mean - min) / (max - min)
    over all cells. Every jackknife deletion recomputes every cell and the min and max; intervals are clipped to
    [0, 1], the scores' range. Returns (score, low, high), each (groups of normal, groups of adversary)."""
    normal_groups, adversary_groups = np.asarray(normal_groups), np.asarray(adversary_groups)
    shape = (normal_groups.max() + 1, adversary_groups.max() + 1)
    normal_of = np.eye(shape[0])[normal_groups]  # (N, G) membership
    adversary_of = np.eye(shape[1])[adversary_groups]  # (M, H)
    sums, present = design.block_sums(cell.values)
    normal_runs, adversary_runs = cell.runs

    def scores(runs: np.ndarray, blocks: np.ndarray) -> np.ndarray:
        w, v = runs[:, normal_runs], runs[:, adversary_runs]
        totals = np.moveaxis(np.tensordot(sums, blocks, axes=([2], [1])), -1, 0)  # (b, N, M)
        counts = np.moveaxis(np.tensordot(present, blocks, axes=([2], [1])), -1, 0)
        numerator = np.einsum("bn,bnm,bm,ng,mh->bgh", w, totals, v, normal_of, adversary_of, optimize=True)
        denominator = np.einsum("bn,bnm,bm,ng,mh->bgh", w, counts, v, normal_of, adversary_of, optimize=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            means = (numerator / denominator).reshape(len(w), -1)
            low = np.min(np.where(np.isnan(means), np.inf, means), 1, keepdims=True)
            high = np.max(np.where(np.isnan(means), -np.inf, means), 1, keepdims=True)
            return (means - low) / np.where(high > low, high - low, np.nan)

    estimates = design.estimate(scores, confidence)
    point = np.array([e.value for e in estimates])
    low = np.clip([e.low for e in estimates], 0.0, 1.0)
    high = np.clip([e.high for e in estimates], 0.0, 1.0)
    return point.reshape(shape), low.reshape(shape), high.reshape(shape)
