"""The crossed bootstrap: exact resampled means, coverage of a known mean, missing cells, probability of
improvement, normalised scores."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from results.statistics import (
    CONFIDENCE,
    RESAMPLES,
    SEED,
    Cell,
    RunDesign,
    _counts,
    _weighted_mean,
    crossed_difference,
    crossed_mean,
    improvement_indicator,
    normalised_scores,
    run_difference,
)


def crossed_sample(rng, shape, mean=1.0, effects=1.0):
    """mean + one random effect per level of each factor + noise per combination."""
    values = np.full(shape, mean) + rng.normal(size=shape)
    for axis, size in enumerate(shape):
        values += effects * rng.normal(size=[size if a == axis else 1 for a in range(len(shape))])
    return values


def test_each_resample_is_the_mean_over_the_combinations_it_drew() -> None:
    rng = np.random.default_rng(0)
    values = rng.normal(size=(3, 4, 50))
    indices = [rng.integers(0, n, size=(6, n)) for n in values.shape]
    weights = [_counts(i, n) for i, n in zip(indices, values.shape, strict=True)]
    got = _weighted_mean(values, np.ones_like(values), weights)
    expected = [values[np.ix_(indices[0][b], indices[1][b], indices[2][b])].mean() for b in range(6)]
    np.testing.assert_allclose(got, expected, rtol=1e-12)


def test_one_factor_is_scipys_own_bootstrap_of_the_mean() -> None:
    x = np.random.default_rng(1).normal(size=300)
    ours = crossed_mean(x[None, None, :])  # singleton seed axes are fixed, not resampled
    theirs = stats.bootstrap((x,), np.mean, n_resamples=RESAMPLES, method="percentile",
                             confidence_level=CONFIDENCE, rng=np.random.default_rng(SEED)).confidence_interval
    assert ours.value == pytest.approx(x.mean())
    assert (ours.low, ours.high) == pytest.approx((theirs.low, theirs.high), rel=1e-9)
    assert crossed_mean(np.full((1, 1, 1), 2.5)).low == 2.5


def test_the_interval_covers_a_known_mean_and_ignoring_seeds_would_not() -> None:
    rng = np.random.default_rng(2)
    replicates, crossed_hits, configs_only_hits = 80, 0, 0
    for _ in range(replicates):
        values = crossed_sample(rng, (10, 10, 30))
        crossed = crossed_mean(values)
        crossed_hits += crossed.low <= 1.0 <= crossed.high
        naive = crossed_mean(values.mean((0, 1))[None, None, :])  # configurations only: the seeds treated as fixed
        configs_only_hits += naive.low <= 1.0 <= naive.high
    # 95% nominal; the percentile bootstrap runs a little narrow with 10 levels per factor
    assert 0.85 <= crossed_hits / replicates <= 1.0
    assert configs_only_hits / replicates < 0.6


def test_missing_combinations_are_left_out_not_counted_as_zero() -> None:
    values = np.array([[[1.0, 3.0], [np.nan, 5.0]], [[2.0, np.nan], [4.0, 6.0]]])
    estimate = crossed_mean(values)
    assert estimate.value == pytest.approx(np.nanmean(values))
    assert estimate.low <= estimate.value <= estimate.high
    with pytest.raises(ValueError, match="no observations"):
        crossed_mean(np.full((2, 2), np.nan))


def test_probability_of_improvement() -> None:
    x = np.array([[1.0, 2.0, 3.0], [1.0, 5.0, 0.0]])
    y = np.array([[1.0, 1.0, 4.0]])
    indicator = improvement_indicator(x, y)
    assert indicator.shape == (2, 1, 3)
    np.testing.assert_array_equal(indicator[:, 0], [[0.5, 1.0, 0.0], [0.5, 1.0, 0.0]])
    rng = np.random.default_rng(3)
    same = crossed_mean(improvement_indicator(rng.normal(size=(5, 4, 200)), rng.normal(size=(5, 4, 200))))
    assert same.low < 0.5 < same.high
    better = crossed_mean(improvement_indicator(rng.normal(size=(5, 4, 200)) + 1, rng.normal(size=(5, 4, 200))))
    assert better.low > 0.7 and better.value == pytest.approx(stats.norm.cdf(1 / np.sqrt(2)), abs=0.05)


def test_normalised_scores_resample_the_extremes_too() -> None:
    rng = np.random.default_rng(4)
    groups = np.array([0, 0, 0, 1, 1, 1])
    effect = np.array([0.0, 0.0, 0.0, 1.0, 1.0, 1.0])
    values = effect[:, None, None] - 0.5 * effect[None, :, None] + 0.01 * rng.normal(size=(6, 6, 50))
    runs = RunDesign(groups, configs=50)  # each checkpoint is one run, in both roles
    score, low, high = normalised_scores(Cell(values, np.arange(6), np.arange(6)), groups, groups, runs)
    # cells: normal group 1 vs adversary group 0 is best (1.0), group 0 vs group 1 worst (-0.5)
    means = np.array([[values[groups == g][:, groups == h].mean() for h in (0, 1)] for g in (0, 1)])
    np.testing.assert_allclose(score, (means - means.min()) / (means.max() - means.min()))
    assert score[1, 0] == 1.0 and score[0, 1] == 0.0
    assert np.all(low <= score + 1e-12) and np.all(score <= high + 1e-12)
    assert np.all(high - low < 0.05)  # tiny noise: tight intervals
    same = normalised_scores(Cell(rng.normal(size=(6, 6, 50)), np.arange(6), np.arange(6)), groups, groups, runs)
    assert np.all(same[1] >= 0) and np.all(same[2] <= 1) and np.all(same[2] - same[1] > 0.5)


def test_a_difference_shares_the_shared_factors() -> None:
    """x and y over the same adversaries and configurations, each with its own seeds: the shared effects cancel
    in the difference, so its interval covers the true gap and is far narrower than the one that would treat
    the shared factors as separate draws for x and y (own_axes=3), which still covers it."""
    rng = np.random.default_rng(4)
    shared = rng.normal(size=(1, 6, 1)) * 3 + rng.normal(size=(1, 1, 200)) * 3  # adversary and config effects
    hits, widths = 0, []
    for _ in range(40):
        x = 0.5 + shared + rng.normal(size=(5, 1, 1)) * 0.3 + rng.normal(size=(5, 6, 200))
        y = shared + rng.normal(size=(4, 1, 1)) * 0.3 + rng.normal(size=(4, 6, 200))
        paired = crossed_difference(x, y)
        assert paired.value == pytest.approx(x.mean() - y.mean())
        hits += paired.low <= 0.5 <= paired.high
        widths.append(paired.high - paired.low)
    separate = crossed_difference(x, y, own_axes=3)
    assert separate.low <= 0.5 <= separate.high
    assert hits / 40 >= 0.85 and np.mean(widths) < 0.3 * (separate.high - separate.low)


def test_a_difference_leaves_out_missing_combinations() -> None:
    x, y = np.array([[1.0, np.nan], [3.0, 5.0]]), np.array([[0.0, 2.0]])
    estimate = crossed_difference(x, y)
    assert estimate.value == pytest.approx(3.0 - 1.0)
    with pytest.raises(ValueError, match="shared factors differ"):
        crossed_difference(x, np.zeros((2, 3)))
    single = crossed_difference(np.array([[1.0]]), np.array([[0.25]]))  # nothing to resample: no interval
    assert single.value == 0.75 and np.isnan(single.low) and np.isnan(single.high)


def test_a_run_resample_weights_both_teams_of_a_run_by_its_one_count() -> None:
    """Runs 0-2 (one algorithm) play each other, runs 3-4 (another) are adversaries too: a resample that draws
    runs [0, 0, 2] and [4, 4] and some configurations is the plain mean over every pair of drawn teams."""
    rng = np.random.default_rng(5)
    design = RunDesign(np.array([0, 0, 0, 1, 1]), configs=7)
    cell = Cell(rng.normal(size=(3, 5, 7)), np.arange(3), np.arange(5))
    drawn = (np.array([[0, 0, 2]]), np.array([[1, 1]]), np.array([[6, 6, 0, 1, 2, 3, 3]]))
    runs, configs = design.weights(drawn)
    normal, adversary = [0, 0, 2], [0, 0, 2, 4, 4]
    expected = cell.values[np.ix_(normal, adversary, drawn[2][0])].mean()
    assert design.cell_mean(cell, runs, configs)[0] == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize(("tie", "ratio"), [(1.0, (1.2, 1.6)), (-1.0, (0.0, 0.1))])
def test_a_runs_two_teams_are_one_draw(tie: float, ratio: tuple[float, float]) -> None:
    """Each run's effect e_r raises its normal team's return and, with sign `tie`, its adversary's strength.
    In (B normal vs A adversary) minus (A normal vs B adversary), A's runs enter through both roles: their effects
    add when tie = 1 (the interval must be about sqrt(2) times wider than if the roles were separate draws) and
    cancel when tie = -1 (it must be far narrower)."""
    rng = np.random.default_rng(6)
    runs, configs = 8, 40
    effect = rng.normal(size=2 * runs) * 2.0  # runs 0-7: algorithm A, 8-15: algorithm B
    a, b = np.arange(runs), np.arange(runs, 2 * runs)

    def cell(normal: np.ndarray, adversary: np.ndarray) -> np.ndarray:
        return (effect[normal][:, None, None] - tie * effect[adversary][None, :, None]
                + 0.1 * rng.normal(size=(len(normal), len(adversary), configs)))

    x, y = cell(b, a), cell(a, b)
    paired = run_difference(Cell(x, b, a), Cell(y, a, b), RunDesign(np.repeat([0, 1], runs), configs))
    # the same numbers, with every adversary team taken as a run of its own
    separate = run_difference(Cell(x, b, a + 2 * runs), Cell(y, a, b + 2 * runs),
                              RunDesign(np.repeat([0, 1, 0, 1], runs), configs))
    assert paired.value == pytest.approx(x.mean() - y.mean()) and separate.value == pytest.approx(paired.value)
    width = (paired.high - paired.low) / (separate.high - separate.low)
    assert ratio[0] < width < ratio[1]


def test_a_run_difference_needs_observations_and_matching_configurations() -> None:
    design = RunDesign(np.array([0, 1]), configs=3)
    with pytest.raises(ValueError, match="configurations"):
        run_difference(Cell(np.zeros((1, 1, 2)), np.array([0]), np.array([1])),
                       Cell(np.zeros((1, 1, 3)), np.array([1]), np.array([0])), design)
    with pytest.raises(ValueError, match="no observations"):
        run_difference(Cell(np.full((1, 1, 3), np.nan), np.array([0]), np.array([1])),
                       Cell(np.zeros((1, 1, 3)), np.array([1]), np.array([0])), design)
    fixed = run_difference(Cell(np.ones((1, 1, 1)), np.array([0]), np.array([1])),
                           Cell(np.zeros((1, 1, 1)), np.array([1]), np.array([0])), RunDesign(np.array([0, 1]), 1))
    assert fixed.value == 1.0 and np.isnan(fixed.low) and np.isnan(fixed.high)
