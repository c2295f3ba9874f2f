"""The paper's findings decided from synthetic results whose answer is known: each holds, fails or stays
undecided as built, and the comparisons pair what the two sides share."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from results.claims import (
    beats_random,
    comparison_table,
    figure2,
    figure3,
    finding_verdict,
    maddpg_over_ddpg,
    verdicts,
)
from results.runs import by_scenario

ALGOS = ("maddpg", "m3ddpg", "ddpg")


def episodes(normal_skill: dict[str, float], adversary_skill: dict[str, float], seeds: int = 3, configs: int = 60,
             noise: float = 1.0, seed: int = 0, seed_effect: float = 0.2, adversary_effect: float | None = None,
             config_effect: float = 3.0, tie: float | None = None) -> pd.DataFrame:
    """Cross-play episodes: return = normal skill - adversary skill + seed effects + configuration effect +
    noise, every normal checkpoint against every adversary checkpoint. With `tie`, one run (algorithm and seed)
    gives both teams, and its adversary's strength is `tie` times its normal team's effect."""
    rng = np.random.default_rng(seed)
    config_effects = rng.normal(size=configs) * config_effect
    rows = []
    normals = [(a, s, rng.normal() * seed_effect) for a in normal_skill for s in range(seeds)]
    a_scale = seed_effect if adversary_effect is None else adversary_effect
    adversaries = [(a, s, rng.normal() * a_scale) for a in adversary_skill for s in range(seeds)]
    if tie is not None:
        adversaries = [(a, s, tie * e) for a, s, e in normals]
    for n_algo, n_seed, n_effect in normals:
        for a_algo, a_seed, a_effect in adversaries:
            returns = (normal_skill[n_algo] - adversary_skill[a_algo] + n_effect - a_effect + config_effects
                       + rng.normal(size=configs) * noise)
            rows += [{"env": "keep-away", "normal_algo": n_algo, "adversary_algo": a_algo,
                      "normal_sha256": f"{n_algo}{n_seed}", "adversary_sha256": f"{a_algo}{a_seed}", "config": c,
                      "normal_reward": r} for c, r in enumerate(returns)]
    return pd.DataFrame(rows)


def decided(comparisons) -> dict[str, str]:
    table = verdicts(comparisons)
    return dict(zip(table.finding, table.verdict, strict=True))


def test_figure2_holds_fails_or_is_undecided_as_built() -> None:
    strong = episodes({"maddpg": 0.0, "m3ddpg": 1.0}, {"maddpg": 0.0, "m3ddpg": 1.0})
    assert set(decided(figure2(by_scenario(strong))).values()) == {"holds"}
    reversed_ = episodes({"maddpg": 1.0, "m3ddpg": 0.0}, {"maddpg": 1.0, "m3ddpg": 0.0})
    assert set(decided(figure2(by_scenario(reversed_))).values()) == {"fails"}
    equal = episodes({"maddpg": 0.0, "m3ddpg": 0.0}, {"maddpg": 0.0, "m3ddpg": 0.0}, seed=1)
    assert set(decided(figure2(by_scenario(equal))).values()) == {"undecided"}


def test_figure2_pairs_what_the_cells_share() -> None:
    """Large effects of the configurations, of the adversary checkpoints or of the normal ones cancel in a
    difference between cells that share them: a 0.3 gap is resolved although each cell's own interval is several
    times wider."""
    gap = {"maddpg": 0.0, "m3ddpg": 0.3}
    cases = {  # the comparison, and a dataset whose large effects are the ones it shares
        "m3ddpg vs maddpg minus maddpg vs maddpg": {"seed_effect": 0.02, "adversary_effect": 2.0},
        "m3ddpg vs maddpg minus m3ddpg vs m3ddpg": {"seed_effect": 2.0, "adversary_effect": 0.02},
        "m3ddpg vs maddpg minus maddpg vs m3ddpg": {"seed_effect": 0.02, "adversary_effect": 0.02},
    }
    for comparison, effects in cases.items():
        data = episodes(gap, gap, seeds=4, configs=400, noise=0.5, **effects)
        table = comparison_table(figure2(by_scenario(data)))
        row = table.drop_duplicates("comparison").set_index("comparison").loc[comparison]
        assert row.verdict == "holds" and row.difference_high - row.difference_low < 0.3, comparison
        assert abs(row.difference - 0.3 * (2 if comparison.endswith("maddpg vs m3ddpg") else 1)) < 0.1


def test_a_runs_normal_team_and_adversary_are_one_draw() -> None:
    """When a run that trains a strong normal team also trains a weak adversary (tie -1: their effects cancel in
    M3DDPG vs MADDPG minus MADDPG vs M3DDPG, since the same runs enter both cells in opposite roles), the
    interval is far narrower than when a strong normal team comes with a strong adversary (tie +1: the effects
    add). Resampling a run's two teams as separate draws gives both the same width."""
    gap = {"maddpg": 0.0, "m3ddpg": 0.3}
    comparison = "m3ddpg vs maddpg minus maddpg vs m3ddpg"
    widths = {}
    for tie in (1.0, -1.0):
        data = episodes(gap, gap, seeds=6, configs=100, noise=0.2, seed_effect=2.0, config_effect=0.1, tie=tie)
        table = comparison_table(figure2(by_scenario(data)))
        row = table.drop_duplicates("comparison").set_index("comparison").loc[comparison]
        widths[tie] = row.difference_high - row.difference_low
    assert widths[1.0] > 5 * widths[-1.0]


def test_maddpg_over_ddpg_in_both_roles() -> None:
    data = episodes({"maddpg": 1.0, "ddpg": 0.0, "m3ddpg": 1.0}, {"maddpg": 1.0, "ddpg": 0.0, "m3ddpg": 1.0})
    table = comparison_table(maddpg_over_ddpg(by_scenario(data)))
    assert list(table.verdict) == ["holds", "holds"] and np.allclose(table.difference, 1.0, atol=0.4)
    weak = episodes({"maddpg": 0.0, "ddpg": 1.0}, {"maddpg": 1.0, "ddpg": 0.0})
    assert list(comparison_table(maddpg_over_ddpg(by_scenario(weak))).verdict) == ["fails", "holds"]


def test_figure3_at_the_end_and_over_the_curve() -> None:
    rng = np.random.default_rng(3)
    final, curves = [], []
    for algo, level in (("m3ddpg", -5.0), ("maddpg", -8.0)):
        for victim in range(3):
            for seed in range(3):
                end = level + rng.normal() * 0.5
                final.append({"env": "keep-away", "victim_sha256": f"{algo}{victim}", "victim_algo": algo,
                              "disruptor_seed": seed, "final_normal_reward": end})
                curves += [{"env": "keep-away", "victim_sha256": f"{algo}{victim}", "victim_algo": algo,
                            "disruptor_seed": seed, "episode": e, "normal_reward": end + 2.0 - e / 1000}
                           for e in range(0, 2001, 1000)]
    table = comparison_table(figure3(pd.DataFrame(final), pd.DataFrame(curves)))
    assert list(table.verdict) == ["holds", "holds"] and np.allclose(table.difference, 3.0, atol=0.8)


def test_every_team_beats_random_actions_or_is_named() -> None:
    """With the `random` population in the cross-play, each trained checkpoint is compared with the random team
    against the same partners, in both roles; a checkpoint no better than random is the one that fails."""
    data = episodes({"maddpg": 1.0, "m3ddpg": 1.0, "random": 0.0}, {"maddpg": 1.0, "m3ddpg": 1.0, "random": 0.0})
    data = data[~((data.normal_algo == "random") & (data.normal_sha256 != "random0"))
                & ~((data.adversary_algo == "random") & (data.adversary_sha256 != "random0"))]
    data = data.assign(normal_checkpoint=data.normal_sha256, adversary_checkpoint=data.adversary_sha256)
    table = comparison_table(beats_random(by_scenario(data)))
    assert len(table) == 2 * 6 and set(table.verdict) == {"holds"}  # six trained checkpoints, two roles
    weak = data.copy()
    as_random = weak.normal_checkpoint == "maddpg0"  # plays like the random team, up to noise
    random_rows = weak[weak.normal_checkpoint == "random0"].set_index(["adversary_checkpoint", "config"])
    keys = pd.MultiIndex.from_frame(weak.loc[as_random, ["adversary_checkpoint", "config"]])
    noise = np.random.default_rng(5).normal(size=int(as_random.sum()))
    weak.loc[as_random, "normal_reward"] = random_rows.normal_reward.reindex(keys).to_numpy() + noise
    weak.loc[weak.normal_checkpoint == "maddpg1", "normal_reward"] -= 2.0  # worse than random
    verdict = comparison_table(beats_random(by_scenario(weak))).set_index("comparison").verdict
    assert verdict["maddpg0 normal minus random normal, same adversaries"] == "undecided"
    assert verdict["maddpg1 normal minus random normal, same adversaries"] == "fails"
    assert decided(beats_random(by_scenario(weak))) == {"Sanity: every team beats random actions": "fails"}


def test_four_verdicts_and_no_interval() -> None:
    """Equal algorithms with a generous margin are equivalent; with no margin they stay undecided; one run per
    algorithm leaves every Figure-2 comparison without an interval."""
    equal = by_scenario(episodes({"maddpg": 0.0, "m3ddpg": 0.0}, {"maddpg": 0.0, "m3ddpg": 0.0}, seed=1,
                                 config_effect=0.1))
    assert set(decided(figure2(equal, {"keep-away": 2.0})).values()) == {"equivalent"}
    assert set(decided(figure2(equal, {"keep-away": 1e-3})).values()) == {"undecided"}
    lone = by_scenario(episodes({"maddpg": 0.0, "m3ddpg": 1.0}, {"maddpg": 0.0, "m3ddpg": 1.0}, seeds=1))
    assert set(comparison_table(figure2(lone)).verdict) == {"no interval"}
    assert set(decided(figure2(lone)).values()) == {"no interval"}


def test_a_finding_fails_by_holm_and_holds_only_when_every_comparison_holds() -> None:
    assert finding_verdict(["holds", "holds", "holds"], [0.9, 0.9, 0.9]) == "holds"
    assert finding_verdict(["holds", "undecided", "holds"], [0.9, 0.5, 0.9]) == "undecided"
    # one comparison below zero at p = 0.02 is a "fails" alone, but not after Holm over three (0.025 / 3)
    assert finding_verdict(["holds", "fails", "holds"], [0.9, 0.02, 0.9]) == "undecided"
    assert finding_verdict(["holds", "fails", "holds"], [0.9, 0.008, 0.9]) == "fails"
    assert finding_verdict(["equivalent", "equivalent"], [0.5, 0.5]) == "equivalent"
    assert finding_verdict(["no interval", "no interval"], [float("nan")] * 2) == "no interval"


def test_co_trained_pairs_are_left_out_unless_asked_for() -> None:
    """A run's normal team does far better against its own adversary (an offset on co-trained pairs only): the
    default cross-run cells do not see it; pairs 'all' does, and Figure 2 then finds an effect that is not
    there."""
    data = episodes({"maddpg": 0.0, "m3ddpg": 0.0}, {"maddpg": 0.0, "m3ddpg": 0.0}, seeds=4, seed=2,
                    config_effect=0.1, noise=0.2)
    data.loc[data.normal_sha256 == data.adversary_sha256, "normal_reward"] += 5.0
    cross = comparison_table(figure2(by_scenario(data)))
    mixed = comparison_table(figure2(by_scenario(data, pairs="all")))
    first = "m3ddpg vs maddpg minus maddpg vs maddpg"
    assert abs(cross.set_index("comparison").difference[first]) < 0.3
    assert mixed.set_index("comparison").difference[first] < -1.0


def test_room_flags_the_comparisons_a_scenario_leaves_no_room_for() -> None:
    """An adversary that moves the normal return by 0.2 whatever it is (keep-away's measured case: -8.68 against a
    random adversary, about -8.9 against trained ones): the comparisons that vary the adversary are flagged, those
    that vary the normal team (room 11.1 against a margin of 1.11) are not."""
    from results.claims import margins, room
    from tests.test_tables import synthetic_episodes

    ka = "keep-away"
    effects = {(ka, "m3ddpg", "maddpg"): -8.8, (ka, "m3ddpg", "m3ddpg"): -8.9, (ka, "maddpg", "maddpg"): -8.9,
               (ka, "maddpg", "m3ddpg"): -9.0, (ka, "random", "maddpg"): -20.0, (ka, "random", "m3ddpg"): -20.0,
               (ka, "m3ddpg", "random"): -8.7, (ka, "maddpg", "random"): -8.7, (ka, "random", "random"): -15.0}
    scenarios = by_scenario(synthetic_episodes(effects, configs=4))
    final = pd.DataFrame({"env": [ka, ka], "initial_normal_reward": [-9.0, -10.0]})
    rooms = room(scenarios, final)[ka]
    # trained vs trained over cross-run pairs: (9 x -8.8 + 6 x -8.9 + 6 x -8.9 + 9 x -9.0) / 30 = -8.9
    assert rooms["normal"] == pytest.approx(11.1) and rooms["adversary"] == pytest.approx(0.2)
    assert rooms["victims"] == pytest.approx(10.5) and margins(scenarios, 0.1)[ka] == pytest.approx(1.11)
    table = comparison_table(figure2(scenarios, margins(scenarios, 0.1)), room(scenarios, final)).drop_duplicates(
        "comparison").set_index("comparison")
    assert table.loc["m3ddpg vs maddpg minus m3ddpg vs m3ddpg", "room"] == pytest.approx(0.2)
    assert table.loc["m3ddpg vs maddpg minus maddpg vs m3ddpg", "room"] == pytest.approx(11.3)  # both roles vary
    flagged = set(table.index[table.cannot_discriminate])
    assert flagged == {"m3ddpg vs maddpg minus m3ddpg vs m3ddpg", "maddpg vs maddpg minus maddpg vs m3ddpg"}
