"""Interval estimates for crossed designs: seeds x seeds x configurations.

A cross-play number is a mean over every (normal seed, adversary seed, configuration) combination, and all three
are random draws: training seeds from their distribution, configurations from mpe2's reset distribution. Its
confidence interval therefore comes from a bootstrap that resamples every factor independently (the
"pigeonhole" bootstrap for crossed random effects, Owen 2007), done by `scipy.stats.bootstrap` with one sample of
indices per factor: each resample draws normal seeds, adversary seeds and configurations with replacement and
recomputes the mean over the combinations drawn. Intervals are percentile intervals (as rliable reports), from
`RESAMPLES` resamples with the fixed seed `SEED`, so reports are deterministic. A factor observed at a single
level (one seed) cannot be resampled; the interval then covers the other factors only, and the tables say how
many seeds stand behind each number. Where some combinations are missing (NaN, e.g. a run that stopped early),
means are over the combinations present, and a resample that drew none is left out of the interval.

The same estimator gives rliable's probability of improvement: P(X > Y) is the mean, over pairs of an X seed and
a Y seed and over shared adversaries and configurations, of 1[x > y] + 0.5 * 1[x = y].
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import stats

RESAMPLES = 2000
CONFIDENCE = 0.95
SEED = 0
BATCH = 100  # resamples per vectorised call: bounds memory at BATCH x (largest slice) floats


@dataclass(frozen=True)
class Estimate:
    value: float
    low: float
    high: float


def _counts(indices: np.ndarray, size: int) -> np.ndarray:
    """(batch, n) resampled indices -> (batch, size) how often each level was drawn."""
    batch = indices.shape[0]
    flat = (indices + size * np.arange(batch)[:, None]).ravel()
    return np.bincount(flat, minlength=batch * size).reshape(batch, size).astype(np.float64)


def _weighted_mean(values: np.ndarray, present: np.ndarray, weights: list[np.ndarray]) -> np.ndarray:
    """Per resample b: sum(values * prod_k w_k) / sum(present * prod_k w_k). The last axis (the largest, the
    configurations, by convention) is contracted first, as one matrix product."""

    def contract(array: np.ndarray) -> np.ndarray:
        out = np.moveaxis(np.tensordot(array, weights[-1], axes=([-1], [1])), -1, 0)  # (b, n_1 .. n_k-1)
        for axis_weights in reversed(weights[:-1]):
            out = np.einsum("b...k,bk->b...", out, axis_weights)
        return out

    with np.errstate(invalid="ignore", divide="ignore"):
        return contract(values) / contract(present)


def crossed_mean(values: np.ndarray) -> Estimate:
    """The mean of `values`, one axis per random factor (NaN marks a combination not observed), with a
    CONFIDENCE interval from the crossed bootstrap of the module docstring."""
    values = np.asarray(values, dtype=np.float64)
    present = ~np.isnan(values)
    if not present.any():
        raise ValueError("no observations to estimate from")
    filled = np.where(present, values, 0.0)
    point = float(filled.sum() / present.sum())
    resampled = [axis for axis, size in enumerate(values.shape) if size > 1]
    if not resampled:
        return Estimate(point, point, point)
    # singleton factors are fixed: fold them away so the statistic sees only the resampled axes
    kept = tuple(slice(None) if axis in resampled else 0 for axis in range(values.ndim))
    filled, present = filled[kept], present[kept].astype(np.float64)
    sizes = filled.shape

    def statistic(*indices: np.ndarray, axis: int = -1) -> np.ndarray:
        weights = [_counts(np.asarray(index, dtype=np.int64), size) for index, size in zip(indices, sizes,
                                                                                          strict=True)]
        return _weighted_mean(filled, present, weights)

    with warnings.catch_warnings():  # resamples that drew only missing combinations are undefined (NaN)
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)
        result = stats.bootstrap(tuple(np.arange(size) for size in sizes), statistic, n_resamples=RESAMPLES,
                                 batch=BATCH, vectorized=True, method="percentile", confidence_level=CONFIDENCE,
                                 rng=np.random.default_rng(SEED))
    # the percentile interval of the defined resamples (all of them when nothing is missing)
    tail = (1 - CONFIDENCE) / 2 * 100
    low, high = np.nanpercentile(result.bootstrap_distribution, [tail, 100 - tail])
    return Estimate(point, float(low), float(high))


def crossed_difference(x: np.ndarray, y: np.ndarray, own_axes: int = 1) -> Estimate:
    """mean(x) - mean(y) with a CONFIDENCE interval from the crossed bootstrap, for two designs that share some
    factors. The first `own_axes` axes of x and of y are factors of their own (the seeds of two algorithms, say),
    resampled independently for each; the remaining axes are shared (the same adversaries, the same
    configurations: `x.shape[own_axes:] == y.shape[own_axes:]`) and every resample draws their levels once,
    for both. NaN marks a combination not observed; a factor seen at one level is not resampled, and with no
    factor left to resample the bounds are NaN."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if x.shape[own_axes:] != y.shape[own_axes:]:
        raise ValueError(f"the shared factors differ in size: {x.shape[own_axes:]} and {y.shape[own_axes:]}")
    present = [~np.isnan(v) for v in (x, y)]
    if not all(p.any() for p in present):
        raise ValueError("no observations to estimate from")
    filled = [np.where(p, v, 0.0) for p, v in zip(present, (x, y), strict=True)]
    point = float(filled[0].sum() / present[0].sum() - filled[1].sum() / present[1].sum())
    # the factors: x's own, y's own, then the shared ones; each resampled if it has more than one level
    factors = [(0, a) for a in range(own_axes)] + [(1, a) for a in range(own_axes)] + \
        [(2, a) for a in range(own_axes, x.ndim)]
    sizes = [(x if side != 1 else y).shape[axis] for side, axis in factors]
    resampled = [k for k, size in enumerate(sizes) if size > 1]
    if not resampled:  # a single observation per side: no interval, and nothing it could decide
        return Estimate(point, float("nan"), float("nan"))

    def statistic(*indices: np.ndarray, axis: int = -1) -> np.ndarray:
        batch = np.asarray(indices[0]).shape[0]
        weights = [np.ones((batch, size)) for size in sizes]
        for k, index in zip(resampled, indices, strict=True):
            weights[k] = _counts(np.asarray(index, dtype=np.int64), sizes[k])
        shared = weights[2 * own_axes:]
        means = [_weighted_mean(filled[side], present[side].astype(np.float64),
                                weights[side * own_axes:(side + 1) * own_axes] + shared) for side in (0, 1)]
        return means[0] - means[1]

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)
        result = stats.bootstrap(tuple(np.arange(sizes[k]) for k in resampled), statistic, n_resamples=RESAMPLES,
                                 batch=BATCH, vectorized=True, method="percentile", confidence_level=CONFIDENCE,
                                 rng=np.random.default_rng(SEED))
    tail = (1 - CONFIDENCE) / 2 * 100
    low, high = np.nanpercentile(result.bootstrap_distribution, [tail, 100 - tail])
    return Estimate(point, float(low), float(high))


@dataclass(frozen=True)
class Cell:
    """Normal-team returns (normal teams, adversary teams, configurations), NaN where not observed, with the
    training run that produced each normal team and each adversary team (indices into a `RunDesign`)."""
    values: np.ndarray
    normal_runs: np.ndarray
    adversary_runs: np.ndarray


@dataclass(frozen=True)
class RunDesign:
    """The random factors of a cross-play whose teams come from training runs that each gave both a normal and an
    adversary team: the runs, in strata (an algorithm's runs are draws from one distribution; a stratum of one run,
    like the random team, is fixed), and the configurations. A resample draws runs with replacement within each
    stratum and configurations with replacement; a run's count weights every team it produced, in both roles, so
    a run's normal team and its adversary are drawn together, never as separate draws."""
    strata: np.ndarray  # (runs,) the stratum of each run
    configs: int

    @property
    def resampled(self) -> list[np.ndarray]:
        members = [np.flatnonzero(self.strata == s) for s in np.unique(self.strata)]
        return [m for m in members if len(m) > 1]

    def data(self) -> tuple[np.ndarray, ...]:
        """One index sample per resampled factor, as `scipy.stats.bootstrap` takes them."""
        return tuple(np.arange(len(m)) for m in self.resampled) + \
            ((np.arange(self.configs),) if self.configs > 1 else ())

    def weights(self, indices: tuple[np.ndarray, ...]) -> tuple[np.ndarray, np.ndarray]:
        """Resampled indices -> per resample, the count of each run (b, runs) and of each configuration (b, C)."""
        batch = np.asarray(indices[0]).shape[0]
        runs, configs = np.ones((batch, len(self.strata))), np.ones((batch, self.configs))
        for members, index in zip(self.resampled, indices, strict=False):
            runs[:, members] = _counts(np.asarray(index, dtype=np.int64), len(members))
        if self.configs > 1:
            configs = _counts(np.asarray(indices[-1], dtype=np.int64), self.configs)
        return runs, configs

    def cell_mean(self, cell: Cell, runs: np.ndarray, configs: np.ndarray) -> np.ndarray:
        """Per resample: the weighted mean of a cell, a combination weighted by its normal team's run count x its
        adversary's run count x its configuration's count."""
        present = ~np.isnan(cell.values)
        totals, counts = (np.moveaxis(np.tensordot(a, configs, axes=([2], [1])), -1, 0)
                          for a in (np.where(present, cell.values, 0.0), present.astype(np.float64)))
        w, v = runs[:, cell.normal_runs], runs[:, cell.adversary_runs]
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.einsum("bn,bnm,bm->b", w, totals, v) / np.einsum("bn,bnm,bm->b", w, counts, v)

    def interval(self, statistic: Callable[[np.ndarray, np.ndarray], np.ndarray], point: float) -> Estimate:
        """`statistic(run counts, configuration counts)` -> (b,), bootstrapped; NaN bounds when nothing varies."""
        data = self.data()
        if not data:
            return Estimate(point, float("nan"), float("nan"))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", stats.DegenerateDataWarning)
            result = stats.bootstrap(data, lambda *indices, axis=-1: statistic(*self.weights(indices)),
                                     n_resamples=RESAMPLES, batch=BATCH, vectorized=True, method="percentile",
                                     confidence_level=CONFIDENCE, rng=np.random.default_rng(SEED))
        tail = (1 - CONFIDENCE) / 2 * 100
        low, high = np.nanpercentile(result.bootstrap_distribution, [tail, 100 - tail])
        return Estimate(point, float(low), float(high))


def run_mean(cell: Cell, design: RunDesign) -> Estimate:
    """The mean of a cell, with a CONFIDENCE interval from the run bootstrap of `RunDesign` (a cell of one
    algorithm against itself draws each run once for both of its roles)."""
    ones = np.ones((1, len(design.strata))), np.ones((1, design.configs))
    point = float(design.cell_mean(cell, *ones)[0])
    if np.isnan(point):
        raise ValueError("no observations to estimate from")
    return design.interval(lambda runs, configs: design.cell_mean(cell, runs, configs), point)


def run_difference(x: Cell, y: Cell, design: RunDesign) -> Estimate:
    """mean(x) - mean(y), with a CONFIDENCE interval from the run bootstrap of `RunDesign`: whatever runs and
    configurations the two cells share (an adversary, a normal team, or one run's two teams in different roles)
    are drawn once for both, so the shared effects cancel or add exactly as they do in the difference."""
    if x.values.shape[2] != design.configs or y.values.shape[2] != design.configs:
        raise ValueError(f"the cells cover {x.values.shape[2]} and {y.values.shape[2]} configurations, the design "
                         f"{design.configs}")
    ones = np.ones((1, len(design.strata))), np.ones((1, design.configs))
    point = float(design.cell_mean(x, *ones)[0] - design.cell_mean(y, *ones)[0])
    if np.isnan(point):
        raise ValueError("no observations to estimate from")
    return design.interval(lambda runs, configs: design.cell_mean(x, runs, configs) -
                           design.cell_mean(y, runs, configs), point)


def improvement_indicator(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """x (Sx, ...) and y (Sy, ...) scores on the same tasks -> (Sx, Sy, ...) of 1[x > y] + 0.5 * 1[x = y]
    (NaN where either is missing); `crossed_mean` of it is the probability of improvement with its CI."""
    x, y = np.asarray(x, dtype=np.float64)[:, None], np.asarray(y, dtype=np.float64)[None, :]
    indicator = (x > y) + 0.5 * (x == y)
    return np.where(np.isnan(x) | np.isnan(y), np.nan, indicator)


def normalised_scores(cell: Cell, normal_groups: np.ndarray, adversary_groups: np.ndarray, design: RunDesign
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Figure 2's min-max scores of cell means, with intervals that include the uncertainty of the min and max.

    `cell` holds every normal team against every adversary team; `normal_groups` and `adversary_groups` give each
    team's algorithm as an integer. Cell (g, h) is the mean over the normal teams of group g, the adversary teams
    of group h and the configurations; its score is (mean - min) / (max - min) over all cells. Each resample of
    `design` (runs within their algorithm, one draw for both of a run's teams, and configurations) recomputes
    every cell and the min and max, so the intervals lie in [0, 1]. Returns (score, low, high), each (groups of
    normal, groups of adversary).
    """
    present = ~np.isnan(cell.values)
    filled = np.where(present, cell.values, 0.0)
    normal_groups, adversary_groups = np.asarray(normal_groups), np.asarray(adversary_groups)
    shape = (normal_groups.max() + 1, adversary_groups.max() + 1)
    normal_of = np.eye(shape[0])[normal_groups]  # (N, G) membership
    adversary_of = np.eye(shape[1])[adversary_groups]  # (M, H)

    def scores(runs: np.ndarray, configs: np.ndarray) -> np.ndarray:
        """Per resample counts of runs (b, R) and configurations (b, C) -> scores (b, G * H)."""
        w, v = runs[:, cell.normal_runs], runs[:, cell.adversary_runs]
        totals = np.moveaxis(np.tensordot(filled, configs, axes=([2], [1])), -1, 0)  # (b, N, M)
        counts = np.moveaxis(np.tensordot(present.astype(np.float64), configs, axes=([2], [1])), -1, 0)
        numerator = np.einsum("bn,bnm,bm,ng,mh->bgh", w, totals, v, normal_of, adversary_of, optimize=True)
        denominator = np.einsum("bn,bnm,bm,ng,mh->bgh", w, counts, v, normal_of, adversary_of, optimize=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            means = (numerator / denominator).reshape(len(w), -1)
            low, high = np.nanmin(means, 1, keepdims=True), np.nanmax(means, 1, keepdims=True)
            return (means - low) / np.where(high > low, high - low, np.nan)

    point = scores(np.ones((1, len(design.strata))), np.ones((1, design.configs)))[0]
    data = design.data()
    if not data:
        return point.reshape(shape), point.reshape(shape), point.reshape(shape)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN cells
        result = stats.bootstrap(data, lambda *indices, axis=-1: scores(*design.weights(indices)).T,
                                 n_resamples=RESAMPLES, batch=BATCH, vectorized=True, method="percentile",
                                 confidence_level=CONFIDENCE, rng=np.random.default_rng(SEED))
        tail = (1 - CONFIDENCE) / 2 * 100  # a scenario with one algorithm-level cell has no scores: NaN, quietly
        low, high = np.nanpercentile(result.bootstrap_distribution, [tail, 100 - tail], axis=-1)
    return point.reshape(shape), low.reshape(shape), high.reshape(shape)
