"""Report tables on synthetic results with known answers: means, counts, normalisation, head-to-head,
disruption gaps, and what the CSV, Markdown and LaTeX files hold."""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
import pytest

from results import tables
from results.runs import by_scenario


def synthetic_episodes(effects: dict[tuple[str, str, str], float], seeds: int = 3, configs: int = 40,
                       noise: float = 0.0, seed: int = 0) -> pd.DataFrame:
    """Tidy cross-play rows: normal_reward = effect of (env, normal algo, adversary algo) + optional noise."""
    rng = np.random.default_rng(seed)
    rows = []
    for (env, normal, adversary), effect in effects.items():
        for i, j, c in itertools.product(range(seeds), range(seeds), range(configs)):
            rows.append({"env": env, "normal_checkpoint": f"{env}/{normal}-{i}", "normal_algo": normal,
                         "adversary_checkpoint": f"{env}/{adversary}-{j}", "adversary_algo": adversary,
                         "config": c, "normal_reward": effect + noise * rng.normal(), "adversary_reward": -effect,
                         "normal_sha256": f"{env}{normal}{i}", "adversary_sha256": f"{env}{adversary}{j}"})
    return pd.DataFrame(rows)


PAPER = {("keep-away", "m3ddpg", "maddpg"): -5.0, ("keep-away", "m3ddpg", "m3ddpg"): -6.0,
         ("keep-away", "maddpg", "maddpg"): -7.0, ("keep-away", "maddpg", "m3ddpg"): -9.0,
         ("predator-prey", "maddpg", "maddpg"): 10.0, ("predator-prey", "m3ddpg", "maddpg"): 30.0,
         ("predator-prey", "maddpg", "m3ddpg"): 5.0, ("predator-prey", "m3ddpg", "m3ddpg"): 20.0}


def test_crossplay_matrix_means_counts_and_order() -> None:
    matrix = tables.crossplay_matrix(by_scenario(synthetic_episodes(PAPER, noise=1.0)))
    assert list(matrix.env) == ["keep-away"] * 4 + ["predator-prey"] * 4  # the paper's order
    assert list(matrix.normal_algo[:4]) == ["m3ddpg", "m3ddpg", "maddpg", "maddpg"]
    assert list(matrix.adversary_algo[:4]) == ["m3ddpg", "maddpg", "m3ddpg", "maddpg"]
    for row in matrix.itertuples():
        assert row.normal_reward == pytest.approx(PAPER[(row.env, row.normal_algo, row.adversary_algo)], abs=0.3)
        assert row.normal_reward_low < row.normal_reward < row.normal_reward_high
        pairs = 6 if row.normal_algo == row.adversary_algo else 9  # a run's two teams never meet (cross-run)
        assert (row.normal_seeds, row.adversary_seeds, row.pairs, row.configs, row.episodes) == (3, 3, pairs, 40,
                                                                                               40 * pairs)


def test_normalised_scores_span_zero_to_one_per_scenario() -> None:
    baseline = {(env, a, b): -20.0 for env in ("keep-away", "predator-prey") for a, b in
                (("random", "maddpg"), ("maddpg", "random"), ("random", "random"))}
    scores = tables.normalised_scores(by_scenario(synthetic_episodes({**PAPER, **baseline})))  # random: left out
    assert "random" not in set(scores.normal_algo) | set(scores.adversary_algo)
    by_cell = {(r.env, r.normal_algo, r.adversary_algo): r.score for r in scores.itertuples()}
    assert by_cell[("keep-away", "m3ddpg", "maddpg")] == pytest.approx(1.0)
    assert by_cell[("keep-away", "maddpg", "m3ddpg")] == pytest.approx(0.0)
    assert by_cell[("keep-away", "m3ddpg", "m3ddpg")] == pytest.approx(0.75)  # (-6 - -9) / (-5 - -9)
    assert by_cell[("predator-prey", "maddpg", "maddpg")] == pytest.approx(0.2)  # (10 - 5) / (30 - 5)
    for _, per_env in scores.groupby("env"):
        assert per_env.score.min() == 0.0 and per_env.score.max() == 1.0
    # no noise: every interval collapses onto its point
    np.testing.assert_allclose(scores.score_low, scores.score, atol=1e-12)
    np.testing.assert_allclose(scores.score_high, scores.score, atol=1e-12)
    # noise that swamps the differences: the intervals widen but stay within [0, 1]
    noisy = tables.normalised_scores(by_scenario(synthetic_episodes(PAPER, noise=500.0)))
    assert (noisy.score_low >= 0).all() and (noisy.score_high <= 1).all()
    inner = (noisy.score > 0) & (noisy.score < 1)  # the lowest and highest cells are 0 and 1 by construction
    assert inner.sum() == 4 and ((noisy.score_high - noisy.score_low)[inner] > 0.5).all()
    # small noise: the extreme cells are still clearly the extremes
    clear = tables.normalised_scores(by_scenario(synthetic_episodes(PAPER, noise=0.5)))
    best = clear[(clear.env == "predator-prey") & (clear.normal_algo == "m3ddpg") & (clear.adversary_algo == "maddpg")]
    assert best.score_low.item() > 0.95


def test_head_to_head_probability_of_improvement() -> None:
    duel = tables.head_to_head(by_scenario(synthetic_episodes(PAPER, noise=0.1)))
    assert list(duel.algo_x) == ["m3ddpg", "m3ddpg"] and list(duel.algo_y) == ["maddpg", "maddpg"]
    # M3DDPG's normal team is better against both adversaries in both scenarios, by far more than the noise
    np.testing.assert_allclose(duel.probability, 1.0)
    assert set(duel.adversaries) == {6} and set(duel.x_seeds) == {3}
    tied = tables.head_to_head(by_scenario(synthetic_episodes({("keep-away", "m3ddpg", "maddpg"): 1.0,
                                                   ("keep-away", "maddpg", "maddpg"): 1.0})))
    assert tied.probability.item() == 0.5


def test_disruption_robustness_and_curve_bands() -> None:
    rows = [{"env": "keep-away", "victim_checkpoint": f"v{v}", "victim_sha256": f"s{v}", "victim_algo": algo,
             "disruptor_seed": s, "episodes": 1000, "initial_normal_reward": 10.0 + v,
             "final_normal_reward": 10.0 + v - drop - 0.1 * s, "gap": drop + 0.1 * s}
            for algo, drop, offset in (("m3ddpg", 1.0, 0), ("maddpg", 4.0, 3)) for v in range(offset, offset + 3)
            for s in range(2)]
    robustness = tables.disruption_robustness(pd.DataFrame(rows))
    assert list(robustness.victim_algo) == ["m3ddpg", "maddpg"]
    assert list(robustness.gap) == pytest.approx([1.05, 4.05])
    assert list(robustness.initial) == pytest.approx([11.0, 14.0])
    assert list(robustness.victim_seeds) == [3, 3] and list(robustness.disruptor_seeds) == [2, 2]
    curves = pd.DataFrame([{**{k: r[k] for k in ("env", "victim_checkpoint", "victim_sha256", "victim_algo",
                                                   "disruptor_seed")}, "episode": e,
                            "normal_reward": r["initial_normal_reward"] - e / 1000 * r["gap"]}
                           for r in rows for e in (0, 500, 1000)])
    bands = tables.curve_bands(curves)
    assert len(bands) == 6 and set(bands.runs) == {6}
    start = bands[(bands.victim_algo == "maddpg") & (bands.episode == 0)]
    assert start["mean"].item() == pytest.approx(14.0) and start["low"].item() < 14.0 < start["high"].item()


def test_only_a_victim_with_a_disruptor_per_seat_is_shown_per_seat() -> None:
    """A cooperative victim has one run per seat and disruptor seed; parts of a competitive scenario name the
    whole adversary side, or nothing where they predate the column, and are no seats."""
    def final(env: str, seats: list[str], victims: range) -> list[dict]:
        return [{"env": env, "victim_checkpoint": f"v{v}", "victim_sha256": f"{env}{v}", "victim_algo": "maddpg",
                 "disruptor_seed": 0, "disruptor_agents": seat, "episodes": 1000, "initial_normal_reward": 1.0,
                 "final_normal_reward": 0.5 + 0.1 * k + 0.01 * v, "gap": 0.5}
                for v in victims for k, seat in enumerate(seats)]

    mixed = pd.DataFrame(final("covert-communication", [""], range(3)) + final("covert-communication", ["eve_0"],
                                                                              range(3, 6)))
    assert tables.disruption_by_seat(mixed).empty
    cooperative = final("cooperative-navigation", ["agent_0", "agent_1"], range(3))
    by_seat = tables.disruption_by_seat(pd.concat([mixed, pd.DataFrame(cooperative)], ignore_index=True))
    assert list(by_seat.env) == ["cooperative-navigation"] * 2 and list(by_seat.seat) == ["agent_0", "agent_1"]
    assert list(by_seat.final) == pytest.approx([0.51, 0.61])


def test_written_tables(tmp_path) -> None:
    matrix = tables.crossplay_matrix(by_scenario(synthetic_episodes(PAPER, noise=1.0)))
    shown = tables.display(matrix, {"normal_reward": "Normal return [95% CI]"}, ["normal_seeds", "episodes"])
    assert list(shown.columns) == ["Scenario", "Normal", "Adversary", "Normal return [95% CI]", "normal seeds",
                                   "episodes"]
    assert shown.Normal.iloc[0] == "Minimax" and shown.Scenario.iloc[-1] == "Predator-prey"
    paths = tables.write_table(shown, matrix, tmp_path / "matrix", "Cross-play")
    assert [p.name for p in paths] == ["matrix.csv", "matrix.md", "matrix.tex"]
    pd.testing.assert_frame_equal(pd.read_csv(paths[0]), matrix, check_exact=False)
    markdown = paths[1].read_text()
    assert markdown.splitlines()[0].startswith("| Scenario") and "Minimax" in markdown
    latex = paths[2].read_text()
    assert "\\toprule" in latex and "\\caption{Cross-play}" in latex and "95\\% CI" in latex
    assert "95% CI" not in latex.replace("95\\% CI", "")  # every percent sign escaped


def test_a_runs_two_teams_are_resampled_as_one_draw() -> None:
    """Self-play cell of one algorithm whose run r's normal team scores e_r above average and whose adversary
    holds normal teams down by the same e_r: over any multiset of runs, drawn once for both roles, the cell's
    mean is exactly 0, so its interval is as narrow as the noise; drawing the roles separately would spread it
    by the run effects (standard deviation 2)."""
    rng = np.random.default_rng(7)
    effect = rng.normal(size=6) * 2.0
    rows = [{"env": "keep-away", "normal_algo": "maddpg", "adversary_algo": "maddpg", "config": c,
             "normal_sha256": f"run{i}", "adversary_sha256": f"run{j}",
             "normal_reward": effect[i] - effect[j] + 0.01 * rng.normal()}
            for i in range(6) for j in range(6) for c in range(30)]
    row = tables.crossplay_matrix(by_scenario(pd.DataFrame(rows))).iloc[0]
    assert row.normal_reward == pytest.approx(0.0, abs=0.01)
    assert row.normal_reward_high - row.normal_reward_low < 0.02
