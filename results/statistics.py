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


def improvement_indicator(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """x (Sx, ...) and y (Sy, ...) scores on the same tasks -> (Sx, Sy, ...) of 1[x > y] + 0.5 * 1[x = y]
    (NaN where either is missing); `crossed_mean` of it is the probability of improvement with its CI."""
    x, y = np.asarray(x, dtype=np.float64)[:, None], np.asarray(y, dtype=np.float64)[None, :]
    indicator = (x > y) + 0.5 * (x == y)
    return np.where(np.isnan(x) | np.isnan(y), np.nan, indicator)


def normalised_scores(values: np.ndarray, normal_groups: np.ndarray, adversary_groups: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Figure 2's min-max scores of cell means, with intervals that include the uncertainty of the min and max.

    `values` (normal checkpoints, adversary checkpoints, configurations), NaN where missing; `normal_groups` and
    `adversary_groups` give each checkpoint's algorithm as an integer. Cell (g, h) is the mean over the normal
    checkpoints of group g, the adversary checkpoints of group h and the configurations; its score is
    (mean - min) / (max - min) over all cells. Each bootstrap resample draws the configurations, and the
    checkpoints within each algorithm, with replacement and recomputes every cell and the min and max, so the
    intervals lie in [0, 1]. Returns (score, low, high), each (groups of normal, groups of adversary).
    """
    values = np.asarray(values, dtype=np.float64)
    present = ~np.isnan(values)
    filled = np.where(present, values, 0.0)
    normal_groups, adversary_groups = np.asarray(normal_groups), np.asarray(adversary_groups)
    shape = (normal_groups.max() + 1, adversary_groups.max() + 1)
    normal_of = np.eye(shape[0])[normal_groups]  # (N, G) membership
    adversary_of = np.eye(shape[1])[adversary_groups]  # (M, H)
    members = [np.flatnonzero(normal_groups == g) for g in range(shape[0])]
    members += [np.flatnonzero(adversary_groups == h) for h in range(shape[1])]
    sides = [0] * shape[0] + [1] * shape[1]
    resampled = [k for k, group in enumerate(members) if len(group) > 1]
    configs_resampled = values.shape[2] > 1

    def scores(w: np.ndarray, v: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Per resample weights of normal checkpoints (b, N), adversary checkpoints (b, M), configurations
        (b, C) -> scores (b, G * H)."""
        totals = np.moveaxis(np.tensordot(filled, z, axes=([2], [1])), -1, 0)  # (b, N, M)
        counts = np.moveaxis(np.tensordot(present.astype(np.float64), z, axes=([2], [1])), -1, 0)
        numerator = np.einsum("bn,bnm,bm,ng,mh->bgh", w, totals, v, normal_of, adversary_of, optimize=True)
        denominator = np.einsum("bn,bnm,bm,ng,mh->bgh", w, counts, v, normal_of, adversary_of, optimize=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            means = (numerator / denominator).reshape(len(w), -1)
            low, high = np.nanmin(means, 1, keepdims=True), np.nanmax(means, 1, keepdims=True)
            return (means - low) / np.where(high > low, high - low, np.nan)

    point = scores(np.ones((1, values.shape[0])), np.ones((1, values.shape[1])), np.ones((1, values.shape[2])))[0]

    def statistic(*indices: np.ndarray, axis: int = -1) -> np.ndarray:
        batch = indices[0].shape[0]
        w, v = np.ones((batch, values.shape[0])), np.ones((batch, values.shape[1]))
        for k, index in zip(resampled, indices, strict=False):
            group = members[k]
            (w if sides[k] == 0 else v)[:, group] = _counts(np.asarray(index, dtype=np.int64), len(group))
        z = _counts(np.asarray(indices[-1], dtype=np.int64), values.shape[2]) if configs_resampled else \
            np.ones((batch, values.shape[2]))
        return scores(w, v, z).T

    data = tuple(np.arange(len(members[k])) for k in resampled)
    data += (np.arange(values.shape[2]),) if configs_resampled else ()
    if not data:
        return point.reshape(shape), point.reshape(shape), point.reshape(shape)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN cells
        result = stats.bootstrap(data, statistic, n_resamples=RESAMPLES, batch=BATCH, vectorized=True,
                                 method="percentile", confidence_level=CONFIDENCE, rng=np.random.default_rng(SEED))
        tail = (1 - CONFIDENCE) / 2 * 100  # a scenario with one algorithm-level cell has no scores: NaN, quietly
        low, high = np.nanpercentile(result.bootstrap_distribution, [tail, 100 - tail], axis=-1)
    return point.reshape(shape), low.reshape(shape), high.reshape(shape)
