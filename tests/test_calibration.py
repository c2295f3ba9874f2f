"""Calibration of every kind of interval and verdict the report prints, by simulation at 3, 5 and 10 runs per
algorithm (the sample sizes users have).

Data come from crossed random-effects models at the level the statistics see them: per (normal run, adversary
run, configuration block) means, 50 blocks as the report cuts 2500 configurations. A run r gives a normal team
with effect a_r and an adversary with effect b_r (correlated, rho), every pair has an interaction ab_rs, each
block an effect c, each run x block an interaction per role, and each pair x block noise. Co-trained pairs are
left out as the report leaves them out. Settings:

- one per scenario of the shipped record, with the run-level components estimated (method of moments) from
  its committed per-pair means, `results/reference/crossplay/matrix.csv`; that file has no per-configuration
  numbers, so the block-level components are set relative to the pair interaction (c and the pair noise
  equal to it, each run x block interaction half of it);
- a harsher one: heavy-tailed run effects (t with 3 degrees of freedom), one algorithm's runs three times as
  spread as the other's, strongly tied roles and a large interaction.

Under the null (no algorithm effect) every difference is zero, every cell mean is the grand mean (0) and
P(X > Y) is 0.5. A comparison decides ("holds" or "fails") at most 5% of the time, and 95% intervals cover the
truth at least 95% of the time at 3 runs and 93-97% at 5 and 10, each within Monte-Carlo error (three standard
errors of the simulated rate; at 300 simulations that is 3.8 points for one interval, so the upper bound is
also checked on the coverage pooled over the five Figure-2 differences, 1.7 points).
"""

from __future__ import annotations

import gc
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from results.claims import Comparison, finding_verdict
from results.statistics import (
    CONFIDENCE,
    Cell,
    RunDesign,
    normalised_scores,
    probability_of_improvement,
    run_differences,
    run_means,
)
from results.stress import NO_INTERVAL, UNDECIDED, area_weights, combined, drop_weights, holm_verdicts

SIMULATIONS = 300
BLOCKS = 50
RECORD = Path(__file__).resolve().parent.parent / "results" / "reference" / "crossplay" / "matrix.csv"
MC = 3 * np.sqrt(0.05 * 0.95 / SIMULATIONS)  # three Monte-Carlo standard errors of a 5% rate


def record_components() -> dict[str, dict[str, float]]:
    """Per scenario of the record: the normal-run, adversary-run and pair-interaction standard deviations and
    the correlation of a run's two effects, from its per-pair means after each algorithm pair's mean is
    removed (two-way method of moments over cross-run pairs)."""
    matrix = pd.read_csv(RECORD)
    matrix = matrix[(matrix.normal_algo != "random") & (matrix.adversary_algo != "random")
                    & (matrix.normal_checkpoint != matrix.adversary_checkpoint)]
    found = {}
    for env, frame in matrix.groupby("env"):
        residual = frame.normal_reward - frame.groupby(["normal_algo", "adversary_algo"]).normal_reward.transform(
            "mean")
        table = frame.assign(r=residual).pivot(index="normal_checkpoint", columns="adversary_checkpoint",
                                               values="r").to_numpy()
        rows, columns = np.nanmean(table, 1), np.nanmean(table, 0)
        interaction = float(np.nanvar(table - rows[:, None] - columns[None, :]))
        k = table.shape[1] - 1
        found[str(env)] = {"sa": np.sqrt(max(np.var(rows, ddof=1) - interaction / k, 1e-12)),
                           "sb": np.sqrt(max(np.var(columns, ddof=1) - interaction / k, 1e-12)),
                           "sab": np.sqrt(interaction), "rho": float(np.corrcoef(rows, columns)[0, 1])}
    return found


HARSH = {"sa": 1.0, "sb": 1.0, "sab": 1.5, "rho": 0.8, "heavy": True, "spread": 3.0}


def settings() -> dict[str, dict[str, float]]:
    return {**{f"record-{env}": c for env, c in record_components().items()}, "harsh": HARSH}


def simulate(rng: np.random.Generator, n: int, sa: float, sb: float, sab: float, rho: float,
             heavy: bool = False, spread: float = 1.0, effect: np.ndarray | None = None,
             simulations: int = SIMULATIONS) -> np.ndarray:
    """(simulations, 2n, 2n, BLOCKS) block means; runs 0..n-1 are algorithm A, n..2n-1 algorithm B.
    `effect` (2, 2) adds a fixed mean per (normal algorithm, adversary algorithm)."""
    runs = 2 * n

    def draw(size: tuple[int, ...]) -> np.ndarray:
        if heavy:  # t with 3 degrees of freedom, scaled to unit variance
            return rng.standard_t(3, size=size) / np.sqrt(3.0)
        return rng.normal(size=size)

    scale = np.where(np.arange(runs) < n, 1.0, spread)
    z1, z2 = draw((simulations, runs)), draw((simulations, runs))
    a = sa * scale * z1
    b = sb * scale * (rho * z1 + np.sqrt(1 - rho**2) * z2)
    config = sab * rng.normal(size=(simulations, 1, 1, BLOCKS))
    normal_block = 0.5 * sab * rng.normal(size=(simulations, runs, 1, BLOCKS))
    adversary_block = 0.5 * sab * rng.normal(size=(simulations, 1, runs, BLOCKS))
    y = (a[:, :, None, None] + b[:, None, :, None] + sab * draw((simulations, runs, runs))[..., None]
         + config + normal_block + adversary_block + sab * rng.normal(size=(simulations, runs, runs, BLOCKS)))
    if effect is not None:
        algo = (np.arange(runs) >= n).astype(int)
        y += effect[algo][:, algo][None, :, :, None]
    y[:, np.arange(runs), np.arange(runs)] = np.nan  # co-trained pairs are left out
    return y


def cell(y: np.ndarray, normal: np.ndarray, adversary: np.ndarray) -> Cell:
    return Cell(y[:, normal][:, :, adversary], (normal, adversary))


def rates(estimates: list, truth: float) -> tuple[float, float]:
    """(how often the 95% interval excludes zero, how often it covers the truth)."""
    bounds = np.array([e.interval(CONFIDENCE) for e in estimates])
    decided = np.mean((bounds[:, 0] > 0) | (bounds[:, 1] < 0))
    return float(decided), float(np.mean((bounds[:, 0] <= truth) & (truth <= bounds[:, 1])))


def check_coverage(coverage: float, n: int, what: str) -> None:
    assert coverage >= 0.95 - MC if n == 3 else 0.93 - MC <= coverage <= 0.97 + MC, f"{what}: coverage {coverage}"


@pytest.mark.parametrize("n", [3, 5, 10])
@pytest.mark.parametrize("name", list(settings()))
def test_crossplay_intervals_and_verdicts_hold_their_level(name: str, n: int) -> None:
    rng = np.random.default_rng([n, len(name), sum(map(ord, name))])
    components = settings()[name]
    y = simulate(rng, n, **components)
    design = RunDesign(np.repeat([0, 1], n), BLOCKS)
    a, b = np.arange(n), np.arange(n, 2 * n)  # a: MADDPG's runs, b: M3DDPG's
    cells = {(g, h): cell(y, x, z) for g, x in (("MA", a), ("M3", b)) for h, z in (("MA", a), ("M3", b))}
    figure2 = [(("M3", "MA"), ("MA", "MA")), (("M3", "MA"), ("M3", "M3")), (("M3", "MA"), ("MA", "M3")),
               (("MA", "MA"), ("MA", "M3")), (("M3", "M3"), ("MA", "M3"))]
    differences = {f"{first} - {second}": run_differences(cells[first], cells[second], design)
                   for first, second in figure2}
    coverages = []
    for what, estimates in differences.items():
        decided, coverage = rates(estimates, 0.0)
        assert decided <= 0.05 + MC, f"{name}, {n} runs, {what}: decided {decided}"
        check_coverage(coverage, n, f"{name}, {n} runs, {what}")
        coverages.append(coverage)
    if n > 3:  # pooled over the five differences the Monte-Carlo error is small enough to see an upper bound
        pooled = 3 * np.sqrt(0.05 * 0.95 / (len(coverages) * SIMULATIONS))
        assert 0.93 - pooled <= np.mean(coverages) <= 0.97 + pooled, f"{name}, {n} runs: {np.mean(coverages)}"
    for key in (("MA", "MA"), ("M3", "MA")):
        check_coverage(rates(run_means(cells[key], design), 0.0)[1], n, f"{name}, {n} runs, cell {key}")
    # a finding (three comparisons) holds or fails at most 5% of the time
    for finding in (list(differences)[:3], [list(differences)[i] for i in (3, 4, 2)]):
        verdicts = [finding_verdict([Comparison("", "", "", differences[w][s]).verdict for w in finding],
                                    [differences[w][s].p_below() for w in finding]) for s in range(SIMULATIONS)]
        assert np.mean(np.isin(verdicts, ["holds", "fails"])) <= 0.05 + MC, f"{name}, {n} runs, {finding}"


@pytest.mark.parametrize("n", [3, 5, 10])
def test_probability_of_improvement_covers_one_half(n: int) -> None:
    rng = np.random.default_rng([n, 7])
    y = simulate(rng, n, **record_components()["predator-prey"])
    design = RunDesign(np.repeat([0, 1], n), BLOCKS)
    a, b, everyone = np.arange(n), np.arange(n, 2 * n), np.arange(2 * n)
    x, z = y[:, b][:, :, everyone], y[:, a][:, :, everyone]
    indicator = np.where(np.isnan(x[:, :, None]) | np.isnan(z[:, None]), np.nan,
                         (x[:, :, None] > z[:, None]) + 0.5 * (x[:, :, None] == z[:, None]))
    estimates = [probability_of_improvement(Cell(indicator[s], (b, a, everyone)), design)
                 for s in range(SIMULATIONS)]
    check_coverage(rates(estimates, 0.5)[1], n, f"P(X > Y), {n} runs")


@pytest.mark.parametrize("n", [3, 5, 10])
def test_disruption_intervals_hold_their_level(n: int) -> None:
    """Victims (runs) with three disruptor seeds nested in each: the Figure-3 difference and each algorithm's
    mean, the victim spread as large as the seeds' and one algorithm's victims twice as spread."""
    rng = np.random.default_rng([n, 11])
    victims = np.concatenate([rng.normal(size=(SIMULATIONS, n)), 2 * rng.normal(size=(SIMULATIONS, n))], 1)
    final = victims[:, :, None] + rng.normal(size=(SIMULATIONS, 2 * n, 3))
    design = RunDesign(np.repeat([0, 1], n), 3, crossed=False)
    a, b = np.arange(n), np.arange(n, 2 * n)
    minimax, maddpg = Cell(final[:, b], (b,)), Cell(final[:, a], (a,))
    decided, coverage = rates(run_differences(minimax, maddpg, design), 0.0)
    assert decided <= 0.05 + MC
    check_coverage(coverage, n, f"Figure 3 difference, {n} runs")
    check_coverage(rates(run_means(minimax, design), 0.0)[1], n, f"disruption mean, {n} runs")


@pytest.mark.parametrize("n", [3, 5, 10])
def test_equivalence_is_rarely_claimed_for_a_difference_of_one_margin(n: int) -> None:
    """When the true difference is exactly the margin, 'equivalent' is a false decision: at most 5%."""
    rng = np.random.default_rng([n, 13])
    components = record_components()["keep-away"]
    margin = 0.5 * components["sa"]
    effect = np.array([[0.0, 0.0], [margin, 0.0]])  # M3DDPG's normal teams better by one margin
    y = simulate(rng, n, **components, effect=effect)
    design = RunDesign(np.repeat([0, 1], n), BLOCKS)
    a, b = np.arange(n), np.arange(n, 2 * n)
    estimates = run_differences(cell(y, b, a), cell(y, a, a), design)
    verdicts = [Comparison("", "", "", e, margin).verdict for e in estimates]
    assert np.mean(np.array(verdicts) == "equivalent") <= 0.05 + MC


@pytest.mark.parametrize("n", [5, 10])
def test_normalised_scores_cover_the_true_scores(n: int) -> None:
    """Four cells apart by about two standard errors each: the middle cells' scores are covered (the extremes
    are 0 and 1 by construction)."""
    rng = np.random.default_rng([n, 17])
    components = record_components()["predator-prey"]
    effect = np.array([[1.0, 0.0], [3.0, 2.0]]) * components["sa"]
    y = simulate(rng, n, **components, effect=effect)
    design = RunDesign(np.repeat([0, 1], n), BLOCKS)
    groups = np.repeat([0, 1], n)
    truth = (effect - effect.min()) / (effect.max() - effect.min())
    hits = []
    for s in range(0, SIMULATIONS, 3):  # every third simulation: scores are one jackknife per dataset
        _, low, high = normalised_scores(Cell(y[s], (np.arange(2 * n), np.arange(2 * n))), groups, groups, design)
        hits.append([low[i, j] <= truth[i, j] <= high[i, j] for i, j in ((0, 0), (1, 1))])
    assert np.mean(hits) >= 0.93 - 3 * np.sqrt(0.05 * 0.95 / len(hits))


STRENGTHS = [0.0, 0.05, 0.1, 0.2, 0.4]  # a suite's strengths (the observation noises'), unevenly spaced


def simulate_curves(rng: np.random.Generator, n: int, sa: float, sb: float, sab: float, rho: float,
                    heavy: bool = False, spread: float = 1.0, simulations: int = SIMULATIONS) -> np.ndarray:
    """(simulations, 2n, 2n, BLOCKS, strengths): a stress run's block means under the drop's null. Strength 0 is
    the cross-play of `simulate`, M3DDPG's normal teams (runs n..2n-1) better by sa at every strength; above it a
    team degrades along its strength (a common slope of -2 sa, a run's own slope of spread sa and, in the harsh
    setting, its algorithm's spread, and a slope per pair of runs of spread sab), plus noise per pair, block and
    strength (half sab, common random numbers keep it small). Both algorithms' drops are the same in truth."""
    effect = np.array([[0.0, 0.0], [sa, sa]])
    y = simulate(rng, n, sa, sb, sab, rho, heavy, spread, effect, simulations)
    runs = 2 * n
    scale = np.where(np.arange(runs) < n, 1.0, spread)
    x = np.asarray(STRENGTHS) / STRENGTHS[-1]
    slope = (-2 * sa + sa * scale * rng.normal(size=(simulations, runs)))[:, :, None]
    slope = slope + sab * rng.normal(size=(simulations, runs, runs))
    noise = 0.5 * sab * rng.normal(size=(simulations, runs, runs, BLOCKS, len(x)))
    noise[..., 0] = 0.0
    return y[..., None] + slope[:, :, :, None, None] * x + noise


def stress_differences(y: np.ndarray, n: int, weights: np.ndarray) -> list:
    """M3DDPG's weighted curve minus MADDPG's (`results.stress.drop_weights` or `area_weights`), one estimate per
    simulation, as the report computes it: each algorithm's normal teams against every adversary."""
    design = RunDesign(np.repeat([0, 1], n), BLOCKS)
    everyone = np.arange(2 * n)
    curves = [cell(y[..., k], runs, everyone) for runs in (np.arange(n, 2 * n), np.arange(n))
              for k in range(len(STRENGTHS))]
    return combined(design, curves, np.concatenate([weights, -weights]))


def collapsed_differences(y: np.ndarray, n: int, weights: np.ndarray) -> list:
    """The same statistic with each curve collapsed to one cell first (every strength observes the same pairs,
    so the weighted sum of cell means is the mean of the weighted cell): two cells to contract, not ten."""
    design = RunDesign(np.repeat([0, 1], n), BLOCKS)
    curve, everyone = np.tensordot(y, weights, axes=([-1], [0])), np.arange(2 * n)
    return run_differences(cell(curve, np.arange(n, 2 * n), everyone), cell(curve, np.arange(n), everyone), design)


@pytest.mark.parametrize(("name", "n"), [("record-predator-prey", 3), ("record-predator-prey", 5), ("harsh", 3),
                                       ("harsh", 10)])
def test_stress_drop_and_area_differences_hold_their_level(name: str, n: int) -> None:
    """The drop difference of two algorithms that degrade alike decides at most 5% of the time and its interval
    covers zero; the area difference covers the true strength-0 gap (sa), which it carries at every strength."""
    components = settings()[name]
    rng = np.random.default_rng([n, 19, len(name)])
    y = simulate_curves(rng, n, **components)
    drops, areas = (stress_differences(y, n, w(STRENGTHS)) for w in (drop_weights, area_weights))
    decided, coverage = rates(drops, 0.0)
    assert decided <= 0.05 + MC, f"{name}, {n} runs: drop difference decided {decided}"
    check_coverage(coverage, n, f"{name}, {n} runs, drop difference")
    check_coverage(rates(areas, components["sa"])[1], n, f"{name}, {n} runs, area difference")
    if n == 3:  # the family test below computes the drops the cheap way: the same numbers
        cheap = collapsed_differences(y, n, drop_weights(STRENGTHS))
        np.testing.assert_allclose([(e.value, e.se, e.df) for e in cheap], [(e.value, e.se, e.df) for e in drops],
                                   rtol=1e-9)


def test_holm_over_a_family_of_stress_comparisons_holds_its_level(monkeypatch) -> None:
    """A family as large as the record's (42 scenario-threat comparisons of two algorithms), every one null, at
    3 runs (the fewest degrees of freedom): Holm's procedure rejects any at most 5% of the time. Its smallest
    threshold is 0.05 / 42, so this checks the p-values' far tail, which a 5% coverage check does not reach."""
    # statsmodels' Holm runs a full garbage collection per call, half a second in a test process: not needed here
    monkeypatch.setattr(gc, "collect", lambda *args: 0)
    family, families, n = 42, 200, 3
    rng = np.random.default_rng(23)
    components = settings()["record-predator-prey"]
    drops = drop_weights(STRENGTHS)
    p = np.array([[e.p_two_sided() for e in collapsed_differences(simulate_curves(rng, n, **components,
                                                                                 simulations=families), n, drops)]
                  for _ in range(family)]).T  # (families, family)
    rejected = [np.isin(holm_verdicts(np.zeros(family), row)[1], [UNDECIDED, NO_INTERVAL], invert=True).any()
                for row in p]
    assert np.mean(rejected) <= 0.05 + 3 * np.sqrt(0.05 * 0.95 / families), np.mean(rejected)
