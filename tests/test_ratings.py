"""`results.ratings`, `results.aggregates` and `results.exports`: ratings on games with known answers, OpenSpiel's
own results on the record's matrix, rliable's published examples, marl-eval's schema, and bad input."""

from __future__ import annotations

import json
from pathlib import Path

import cvxpy
import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from arena.cli import app
from results import aggregates
from results.exports import marl_eval
from results.loading import ReportError, load_crossplay, matrix_episodes
from results.ratings import RATINGS, nash
from results.ratings.game import GameData
from results.ratings.nash import max_entropy_nash, normalised
from results.ratings.population import RatingSettings, rate
from results.runs import ScenarioRuns
from tests.test_report import crossplay_run

RECORD = Path(__file__).resolve().parent.parent / "results" / "reference" / "crossplay"
RPS = np.array([[0.0, -1.0, 1.0], [1.0, 0.0, -1.0], [-1.0, 1.0, 0.0]])


def game_episodes(normal: np.ndarray, adversary: np.ndarray, configs: int = 1, noise: float = 0.0,
                  env: str = "keep-away") -> pd.DataFrame:
    """Tidy episodes of a game in which every normal team and every adversary is a run of its own algorithm
    (n<i>, a<j>): returns normal[i, j] and adversary[i, j] (+ noise) on each configuration."""
    rng = np.random.default_rng(0)
    rows = []
    for i, j, c in np.ndindex(*normal.shape, configs):
        rows.append({"env": env, "normal_checkpoint": f"n{i}", "normal_algo": f"n{i}", "adversary_checkpoint": f"a{j}",
                     "adversary_algo": f"a{j}", "config": c,
                     "normal_reward": normal[i, j] + noise * rng.normal(),
                     "adversary_reward": adversary[i, j] + noise * rng.normal(),
                     "normal_sha256": f"n{i}", "adversary_sha256": f"a{j}"})
    return pd.DataFrame(rows)


def team_ratings(episodes: pd.DataFrame, **settings) -> pd.DataFrame:
    table = rate(episodes, RatingSettings(**settings)).table
    return table[table.level == "team"]


def test_rock_paper_scissors_has_the_uniform_nash_and_equal_alpha_rank_masses() -> None:
    table = team_ratings(game_episodes(RPS, -RPS))
    for name in ("alpha-rank", "nash", "elo"):
        for role in ("normal", "adversary"):
            values = table[(table.rating == name) & (table.role == role)].value.to_numpy()
            assert len(values) == 3 and np.ptp(values) < 1e-6 * max(1.0, np.abs(values).max()), (name, role)
    masses = table[table.rating == "alpha-rank"].value
    assert masses.to_numpy() == pytest.approx(np.full(6, 1 / 3), abs=1e-9)
    agents, tasks = max_entropy_nash(normalised(RPS))
    assert agents == pytest.approx(np.full(3, 1 / 3), abs=1e-5) and tasks == pytest.approx(np.full(3, 1 / 3), abs=1e-5)


def test_a_nash_is_taken_only_when_its_equilibrium_gap_is_within_the_tolerance(monkeypatch) -> None:
    rng = np.random.default_rng(3)
    for shape in ((3, 3), (6, 4), (12, 12)):
        scores = normalised(rng.uniform(0, 1, shape))
        agents, tasks = max_entropy_nash(scores)
        assert nash.equilibrium_gap(scores, agents, tasks) <= nash.GAP
        assert agents.sum() == pytest.approx(1.0) and tasks.sum() == pytest.approx(1.0) and (agents >= 0).all()
    # a solver stopped after two iterations returns a solution cvxpy calls inaccurate, far from any Nash: it is
    # refused, and a game no solver solves is not rated, with the reason
    scores = normalised(rng.uniform(0, 1, (5, 5)))
    monkeypatch.setattr(nash, "SOLVERS", ((cvxpy.SCS, {"max_iters": 2}),))
    assert np.isnan(max_entropy_nash(scores)[0]).all() and np.isnan(max_entropy_nash(scores)[1]).all()
    table = team_ratings(game_episodes(scores, -scores))
    found = table[table.rating == "nash"]
    assert found.note.str.contains("not defined: no solver found the game's Nash").all() and found.value.isna().all()


def test_a_dominant_team_ranks_first_in_every_rating() -> None:
    rng = np.random.default_rng(1)
    normal, adversary = rng.uniform(0, 1, (4, 3)), rng.uniform(0, 1, (4, 3))
    normal[1] += 2.0  # normal team n1 scores highest against every adversary
    normal[:, 2] -= 1.0  # adversary a2 holds every normal team lowest ...
    adversary[:, 2] += 2.0  # ... and scores highest itself against every normal team
    table = team_ratings(game_episodes(normal, adversary, configs=8, noise=0.05))
    assert set(table.rating) == set(RATINGS)
    for (name, role), part in table.groupby(["rating", "role"]):
        best = part.loc[part["rank"] == 1, "entity"].tolist()
        if (name, role) == ("nash", "adversary"):
            # the Nash mixture of normal teams is n1 alone, which scores its best against every adversary: they tie
            assert best == ["a0", "a1", "a2"]
        else:
            assert best == (["n1"] if role == "normal" else ["a2"]), (name, role, part[["entity", "value"]])


def test_a_transitive_chain_gives_the_elo_order() -> None:
    strength = np.array([3.0, 2.0, 1.0, 0.0])
    normal = strength[:, None] + np.zeros((4, 3))
    table = team_ratings(game_episodes(normal, -normal, configs=20, noise=0.8), blocks=5)
    elo = table[(table.rating == "elo") & (table.role == "normal")].set_index("entity")
    assert list(elo.loc[["n0", "n1", "n2", "n3"], "rank"]) == [1, 2, 3, 4]
    assert (np.diff(elo.loc[["n0", "n1", "n2", "n3"], "value"]) < 0).all()
    # configuration blocks give intervals and rank stability at the team level
    assert (elo.value_low <= elo.value).all() and (elo.value <= elo.value_high).all()
    assert elo.rank_stability.between(0, 1).all()


def _record_game(env: str) -> tuple[GameData, pd.DataFrame]:
    """The record's game in `env` among the random team and the zoo's seeds 0-2 (10 x 10 teams in the 3-seed
    and the 10-seed record alike): OpenSpiel's alpha-Rank takes minutes on the 10-seed record's 31 x 31."""
    episodes = matrix_episodes(RECORD)

    def kept(label: pd.Series) -> pd.Series:
        return label.str.startswith("random/") | label.str.fullmatch(r"zoo/.*/seed-[0-2]")

    games = episodes[(episodes.env == env) & kept(episodes.normal_checkpoint) & kept(episodes.adversary_checkpoint)]
    assert games.normal_checkpoint.nunique() == games.adversary_checkpoint.nunique() == 10
    return GameData(ScenarioRuns(games), ScenarioRuns(games, value="adversary_reward"), 1), games


@pytest.mark.parametrize("env", ["keep-away", "predator-prey"])
def test_openspiel_gives_the_same_ratings_on_the_record_matrix(env) -> None:
    from open_spiel.python.algorithms import nash_averaging
    from open_spiel.python.egt import alpharank, utils

    data, _ = _record_game(env)
    game = data.game("team")
    normal, adversary = game.payoffs["normal"], game.payoffs["adversary"]
    _, (normal_score, adversary_score) = nash_averaging.nash_averaging_avt_matrix(normal)
    ours = RATINGS["nash"].rate(game)
    # both solve the same convex program; the solvers stop within about 1e-7 of its optimum
    assert ours["normal"] == pytest.approx(np.ravel(normal_score), abs=1e-5)
    assert ours["adversary"] == pytest.approx(np.ravel(adversary_score), abs=1e-5)
    # alpha-Rank's marginals, summed over OpenSpiel's own profile labels
    pi = alpharank.compute([normal, adversary], m=50, alpha=1.0, use_inf_alpha=True)[2]
    expected = [np.zeros(len(normal)), np.zeros(normal.shape[1])]
    for profile, mass in enumerate(pi):
        i, j = utils.get_strat_profile_from_id([len(normal), normal.shape[1]], profile)
        expected[0][i] += mass
        expected[1][j] += mass
    masses = RATINGS["alpha-rank"].rate(game)
    assert masses["normal"] == pytest.approx(expected[0], abs=1e-12)
    assert masses["adversary"] == pytest.approx(expected[1], abs=1e-12)


@pytest.mark.parametrize("shape", [(1, 1), (1, 4), (5, 1), (2, 2), (6, 9), (12, 7)])
def test_the_infinite_alpha_chain_is_openspiel_s(shape) -> None:
    """Transition by transition, on games with ties (payoffs on a few levels, and within np.isclose), and the
    stationary masses to the precision of OpenSpiel's eigenvectors."""
    from open_spiel.python.egt import alpharank

    from results.ratings.alpharank import NOISE, infinite_alpha_chain, stationary

    rng = np.random.default_rng(sum(shape))
    normal = rng.integers(0, 3, size=shape).astype(float)
    adversary = rng.normal(size=shape)
    adversary[0] = adversary[0, 0] * (1 + 1e-9)  # ties within isclose's relative tolerance
    with np.errstate(divide="ignore"):  # OpenSpiel's eta of a one-profile game, never used
        expected, _ = alpharank._get_multipop_transition_matrix([normal, adversary], False, 50, 1.0,
                                                               use_inf_alpha=True, inf_alpha_eps=NOISE)
    chain = infinite_alpha_chain(normal, adversary)
    # the diagonals are 1 minus a sum of the (n - 1) + (m - 1) moves, taken in another order
    assert chain == pytest.approx(expected, abs=sum(shape) * np.finfo(float).eps)
    pi = alpharank.compute([normal, adversary], m=50, alpha=1.0, use_inf_alpha=True)[2]
    assert stationary(chain) == pytest.approx(pi, abs=1e-12)


def test_the_algorithm_level_has_intervals_from_the_runs() -> None:
    from tests.test_tables import PAPER, synthetic_episodes

    table = rate(synthetic_episodes(PAPER, noise=1.0), RatingSettings(resamples=5)).table
    elo = table[(table.level == "algorithm") & (table.rating == "elo") & (table.role == "normal")]
    assert len(elo) == 4 and elo.value_low.notna().all()
    assert (elo.value_low <= elo.value + 1e-9).all() and (elo.value <= elo.value_high + 1e-9).all()
    assert set(elo.entity) == {"m3ddpg", "maddpg"}


def test_rliable_published_examples() -> None:
    # rliable's tests/rliable/metrics_test.py: score matrices of (runs, tasks)
    x = np.array([[1, 2], [2, 2], [1, 1], [2, 1]], dtype=float)
    y = np.array([[1, 1], [2, 2], [3, 3]], dtype=float)
    tasks_x, tasks_y = [x[:, t] for t in range(2)], [y[:, t] for t in range(2)]
    for metric in (aggregates.median, aggregates.mean, aggregates.iqm):
        assert metric(tasks_x) == 1.5 and metric(tasks_y) == 2
    assert aggregates.probability_of_improvement(tasks_x, tasks_y) == pytest.approx(1 / 3)
    # the interquartile mean drops the lowest and highest quarter; the gap caps scores at 1
    assert aggregates.iqm([np.array([0.0, 1, 2, 3, 4, 5, 6, 100])]) == pytest.approx(3.5)
    assert aggregates.optimality_gap([np.array([0.5, 1.5]), np.array([0.0, 1.0])]) == pytest.approx(0.375)
    assert list(aggregates.profile([np.array([0.1, 0.6]), np.array([0.9, 1.0])], np.array([0.0, 0.5, 0.95]))) == \
        [1.0, 0.75, 0.25]


def test_marl_eval_export_follows_its_documented_structure(tmp_path) -> None:
    data = marl_eval([crossplay_run(tmp_path / "x")])
    (environment, tasks), = data.items()
    assert environment == "mpe" and set(tasks) == {"keep-away", "predator-prey"}
    for algorithms in tasks.values():
        assert set(algorithms) == {"m3ddpg", "maddpg"}
        for runs in algorithms.values():
            assert sorted(runs) == ["run_0", "run_1", "run_2"]
            for run in runs.values():
                returns = run["absolute_metrics"]["return"]
                # 6 trained adversaries, the run's own left out (cross-run), 40 configurations
                assert len(returns) == 5 * 40 and all(isinstance(v, float) for v in returns)
    json.dumps(data)


def test_bad_input_is_refused_or_not_defined(tmp_path) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(ReportError, match="no cross-play"):
        load_crossplay([tmp_path / "empty"])
    one = team_ratings(game_episodes(np.ones((1, 3)), np.ones((1, 3))))
    assert (one.note.str.startswith("not defined: one normal team")).all() and one.value.isna().all()
    missing = game_episodes(RPS, -RPS).assign(adversary_reward=np.nan)
    table = team_ratings(missing)
    alpha = table[table.rating == "alpha-rank"]
    assert alpha.note.str.contains("not defined: .* no adversary results").all()
    assert table[(table.rating == "nash")].value.notna().all()  # Nash averaging needs the normal side only


def test_arena_rate_and_export_on_the_command_line(tmp_path) -> None:
    run = crossplay_run(tmp_path / "x")
    runner = CliRunner()
    done = runner.invoke(app, ["rate", str(run), "--out", str(tmp_path / "r"), "--resamples", "2", "--blocks", "2"])
    assert done.exit_code == 0, done.output
    text = (tmp_path / "r" / "RATINGS.md").read_text()
    assert "## Ratings" in text and "alpha-Rank" in text and (tmp_path / "r" / "ratings.tex").is_file()
    # the per-team table is linked, not inlined: every team is in its Markdown file and in no row of the report
    teams = pd.read_csv(tmp_path / "r" / "ratings_teams.csv").entity.dropna().unique()
    linked = (tmp_path / "r" / "ratings_teams.md").read_text()
    assert len(teams) and all(team in linked and team not in text for team in teams)
    assert f"{len(linked.splitlines()) - 2} rows: [Markdown](ratings_teams.md)" in text
    assert (tmp_path / "r" / "performance_profiles.png").is_file()
    done = runner.invoke(app, ["export", "marl-eval", str(run), "--out", str(tmp_path / "m.json")])
    assert done.exit_code == 0 and "mpe" in json.loads((tmp_path / "m.json").read_text())
    (tmp_path / "nothing").mkdir()
    done = runner.invoke(app, ["rate", str(tmp_path / "nothing")])
    assert done.exit_code == 1 and "no cross-play" in done.output and len(done.output.strip().splitlines()) == 1


def test_the_algorithm_game_holds_the_cross_play_matrix_cells() -> None:
    from results import tables
    from tests.test_tables import PAPER, synthetic_episodes

    episodes = synthetic_episodes(PAPER, noise=1.0)
    games = episodes[episodes.env == "predator-prey"]
    runs = ScenarioRuns(games)
    game = GameData(runs, ScenarioRuns(games, value="adversary_reward"), 5).game("algorithm")
    matrix = tables.crossplay_matrix({"predator-prey": runs}).set_index(["normal_algo", "adversary_algo"])
    for i, normal in enumerate(game.names["normal"]):
        for j, adversary in enumerate(game.names["adversary"]):
            # the same cross-run pairs as the report's cells; sums in another order agree to rounding
            assert game.payoffs["normal"][i, j] == pytest.approx(matrix.loc[(normal, adversary), "normal_reward"],
                                                                 rel=1e-12)
