"""The run jackknife: exact against the textbook tests it generalises (Welch, one-sample t), a run's two teams
as one unit, missing combinations, estimates without an interval, the probability of improvement and the
normalised scores. Calibration by simulation is in test_calibration.py."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from results.statistics import (
    CONFIDENCE,
    Cell,
    RunDesign,
    improvement_indicator,
    normalised_scores,
    probability_of_improvement,
    run_difference,
    run_mean,
)


def test_a_difference_of_per_run_means_is_welchs_t_test() -> None:
    """Victims of two algorithms (4 and 3 runs, 2 seeds nested in each): the interval is Welch's on the
    per-victim means, to rounding."""
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(4, 2)) + 1.0, 3.0 * rng.normal(size=(3, 2))
    design = RunDesign(np.array([0, 0, 0, 0, 1, 1, 1]), 2, crossed=False)
    ours = run_difference(Cell(x, (np.arange(4),)), Cell(y, (np.arange(4, 7),)), design)
    welch = stats.ttest_ind(x.mean(1), y.mean(1), equal_var=False)
    low, high = welch.confidence_interval(CONFIDENCE)
    assert ours.value == pytest.approx(x.mean() - y.mean(), rel=1e-12)
    assert ours.interval() == pytest.approx((low, high), rel=1e-9)
    assert ours.df == pytest.approx(welch.df, rel=1e-9)
    assert ours.p_below() + ours.p_above() == pytest.approx(1.0)
    assert 2 * min(ours.p_below(), ours.p_above()) == pytest.approx(welch.pvalue, rel=1e-9)
    assert ours.p_two_sided() == pytest.approx(welch.pvalue, rel=1e-9)


def test_configurations_alone_give_the_one_sample_t_interval() -> None:
    """A cell of fixed teams over 50 configurations (50 blocks of one): a one-sample t interval."""
    values = np.random.default_rng(1).normal(size=50) + 2.0
    design = RunDesign(np.array([0, 1]), 50, fixed=frozenset({0, 1}))
    ours = run_mean(Cell(values[None, None, :], (np.array([0]), np.array([1]))), design)
    theirs = stats.ttest_1samp(values, 0.0).confidence_interval(CONFIDENCE)
    assert ours.interval() == pytest.approx((theirs.low, theirs.high), rel=1e-9)


def test_blocks_of_configurations_are_deleted_together() -> None:
    """2500 configurations in 50 blocks: the configurations' variance part is the grouped jackknife over the
    block means."""
    values = np.random.default_rng(2).normal(size=2500)
    design = RunDesign(np.array([0, 1]), 2500, fixed=frozenset({0, 1}))
    ours = run_mean(Cell(values[None, None, :], (np.array([0]), np.array([1]))), design)
    blocks = values.reshape(50, 50).mean(1)
    assert ours.configs[0] == 50 and ours.var_configs == pytest.approx(blocks.var(ddof=1) / 50, rel=1e-9)


@pytest.mark.parametrize(("tie", "ratio"), [(1.0, (1.2, 1.6)), (-1.0, (0.0, 0.1))])
def test_a_runs_two_teams_are_one_unit(tie: float, ratio: tuple[float, float]) -> None:
    """Each run's effect e_r raises its normal team's return and, with sign `tie`, its adversary's strength.
    In (B normal vs A adversary) minus (A normal vs B adversary), A's runs enter through both roles: their effects
    add when tie = 1 (the interval must be about sqrt(2) times wider than if the roles were separate units) and
    cancel when tie = -1 (it must be far narrower)."""
    rng = np.random.default_rng(6)
    runs, configs = 8, 40
    effect = rng.normal(size=2 * runs) * 2.0  # runs 0-7: algorithm A, 8-15: algorithm B
    a, b = np.arange(runs), np.arange(runs, 2 * runs)

    def cell(normal: np.ndarray, adversary: np.ndarray) -> np.ndarray:
        return (effect[normal][:, None, None] - tie * effect[adversary][None, :, None]
                + 0.1 * rng.normal(size=(len(normal), len(adversary), configs)))

    x, y = cell(b, a), cell(a, b)
    paired = run_difference(Cell(x, (b, a)), Cell(y, (a, b)), RunDesign(np.repeat([0, 1], runs), configs))
    # the same numbers, with every adversary team taken as a run of its own
    separate = run_difference(Cell(x, (b, a + 2 * runs)), Cell(y, (a, b + 2 * runs)),
                              RunDesign(np.repeat([0, 1, 0, 1], runs), configs))
    assert paired.value == pytest.approx(x.mean() - y.mean()) and separate.value == pytest.approx(paired.value)
    width = paired.se / separate.se
    assert ratio[0] < width < ratio[1]


def test_missing_combinations_are_left_out_not_counted_as_zero() -> None:
    values = np.array([[[1.0, 3.0], [np.nan, 5.0]], [[2.0, np.nan], [4.0, 6.0]], [[0.0, 1.0], [2.0, 2.0]]])
    design = RunDesign(np.array([0, 0, 0, 1, 1]), 2)
    estimate = run_mean(Cell(values, (np.arange(3), np.array([3, 4]))), design)
    assert estimate.value == pytest.approx(np.nanmean(values))
    assert estimate.low <= estimate.value <= estimate.high
    with pytest.raises(ValueError, match="no observations"):
        run_mean(Cell(np.full((1, 1, 2), np.nan), (np.array([0]), np.array([3]))), design)
    with pytest.raises(ValueError, match="configurations"):
        run_mean(Cell(np.zeros((1, 1, 3)), (np.array([0]), np.array([3]))), design)


def test_an_algorithm_seen_through_one_run_gives_no_interval() -> None:
    """One run of algorithm B: nothing measures B's spread, so a comparison that rests on it has no interval,
    while one that holds B's run fixed by design (a named checkpoint, the random team) has one."""
    rng = np.random.default_rng(3)
    design = RunDesign(np.array([0, 0, 0, 1]), 10)
    a, b = np.arange(3), np.array([3])
    x, y = Cell(rng.normal(size=(1, 3, 10)), (b, a)), Cell(rng.normal(size=(3, 3, 10)), (a, a))
    lone = run_difference(x, y, design)
    assert np.isfinite(lone.value) and not lone.has_interval and np.isnan(lone.low) and np.isnan(lone.p_above())
    assert np.isnan(lone.p_two_sided())  # no interval: left out of a Holm family, not counted as p = 1
    named = run_difference(x, y, design.fixing([3]))
    assert named.has_interval and named.low < named.value < named.high


def test_a_jackknife_deletion_that_leaves_no_pairs_gives_no_interval() -> None:
    """Two runs of one algorithm against each other, co-trained pairs left out: deleting either leaves no pair."""
    values = np.random.default_rng(4).normal(size=(2, 2, 5))
    values[[0, 1], [0, 1]] = np.nan
    estimate = run_mean(Cell(values, (np.arange(2), np.arange(2))), RunDesign(np.array([0, 0]), 5))
    assert np.isfinite(estimate.value) and not estimate.has_interval


def test_probability_of_improvement() -> None:
    x = np.array([[1.0, 2.0, 3.0], [1.0, 5.0, 0.0]])
    y = np.array([[1.0, 1.0, 4.0]])
    indicator = improvement_indicator(x, y)
    assert indicator.shape == (2, 1, 3)
    np.testing.assert_array_equal(indicator[:, 0], [[0.5, 1.0, 0.0], [0.5, 1.0, 0.0]])
    rng = np.random.default_rng(3)
    design = RunDesign(np.repeat([0, 1, 2], 5), 50)
    runs = (np.arange(5), np.arange(5, 10), np.arange(10, 15))

    def duel(shift: float):
        x = rng.normal(size=(5, 5, 50)) + shift + rng.normal(size=(5, 1, 1))
        y = rng.normal(size=(5, 5, 50)) + rng.normal(size=(5, 1, 1))
        return probability_of_improvement(Cell(improvement_indicator(x, y), runs), design)

    same = duel(0.0)
    assert same.low < 0.5 < same.high and same.low > 0 and same.high < 1
    better = duel(3.0)
    assert better.low > 0.8 and better.value == pytest.approx(stats.norm.cdf(3 / 2), abs=0.05)
    assert better.high < 1.0  # the logit scale keeps the interval inside (0, 1)


def test_normalised_scores_delete_the_extremes_too() -> None:
    rng = np.random.default_rng(4)
    groups = np.array([0, 0, 0, 1, 1, 1])
    effect = np.array([0.0, 0.0, 0.0, 1.0, 1.0, 1.0])
    values = effect[:, None, None] - 0.5 * effect[None, :, None] + 0.01 * rng.normal(size=(6, 6, 50))
    design = RunDesign(groups, configs=50)  # each checkpoint is one run, in both roles
    score, low, high = normalised_scores(Cell(values, (np.arange(6), np.arange(6))), groups, groups, design)
    means = np.array([[values[groups == g][:, groups == h].mean() for h in (0, 1)] for g in (0, 1)])
    np.testing.assert_allclose(score, (means - means.min()) / (means.max() - means.min()))
    assert score[1, 0] == 1.0 and score[0, 1] == 0.0
    assert np.all(low <= score + 1e-12) and np.all(score <= high + 1e-12)
    assert np.all(high - low < 0.05)  # tiny noise: tight intervals
    same = normalised_scores(Cell(rng.normal(size=(6, 6, 50)), (np.arange(6), np.arange(6))), groups, groups,
                             design)
    assert np.all(same[1] >= 0) and np.all(same[2] <= 1)
