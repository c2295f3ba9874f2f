"""`results.alpha_sensitivity`: M3DDPG teams of several alphas reported per alpha, and the alpha figure's two
measures against the plain means they must equal on a complete design."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from results.alpha_sensitivity import by_alpha, sweep
from results.loading import ReportError, Results
from results.report import write_report

ENV, OTHER = "keep-away", "physical-deception"
# (algorithm, alpha, seed) of every checkpoint; M3DDPG at alpha 0.01 has a seed (7) outside the figure's 0-4
TEAMS = ([("maddpg", None, s) for s in range(4)] + [("m3ddpg", 0.01, s) for s in (0, 1, 2, 3, 7)]
         + [("m3ddpg", 0.1, s) for s in range(3)])
VICTIM_ONLY = ("maddpg", None, 6)  # a MADDPG victim outside the figure's seeds
EFFECT = {None: 0.0, 0.01: 1.0, 0.1: 3.0}  # how much an M3DDPG team gains, as either side, by its alpha


def label(algo: str, alpha: float | None, seed: int, env: str = ENV) -> str:
    return f"ck/{env}/{algo}-{alpha}-{seed}"


@pytest.fixture
def checkpoints(tmp_path, monkeypatch):
    """Checkpoint folders holding only what the alpha labelling reads (meta.json), found by their labels."""
    monkeypatch.chdir(tmp_path)
    for env, teams in ((ENV, [*TEAMS, VICTIM_ONLY]), (OTHER, [("m3ddpg", 0.001, 0), ("maddpg", None, 0)])):
        for algo, alpha, seed in teams:
            folder = tmp_path / label(algo, alpha, seed, env)
            folder.mkdir(parents=True)
            hp = {"alpha": 0.001 if alpha is None else alpha}  # MADDPG's checkpoints carry the default alpha
            (folder / "meta.json").write_text(json.dumps({"hyperparameters": hp, "seed": seed}))
    return tmp_path


def episodes(configs: int = 6) -> pd.DataFrame:
    rng = np.random.default_rng(0)
    rows = []
    for env, teams in ((ENV, TEAMS), (OTHER, [("m3ddpg", 0.001, 0), ("maddpg", None, 0)])):
        for normal in teams:
            for adversary in teams:
                for config in range(configs):
                    value = EFFECT.get(normal[1], 0.0) - EFFECT.get(adversary[1], 0.0) + rng.normal()
                    if normal == ("m3ddpg", 0.01, 7):  # an outlier: it must not enter the figure
                        value += 100.0
                    rows.append({"env": env, "normal_checkpoint": label(*normal, env), "normal_algo": normal[0],
                                 "adversary_checkpoint": label(*adversary, env), "adversary_algo": adversary[0],
                                 "config": config, "normal_reward": value, "adversary_reward": -value,
                                 "normal_sha256": label(*normal, env), "adversary_sha256": label(*adversary, env)})
    return pd.DataFrame(rows)


def final() -> pd.DataFrame:
    rows = []
    victims = [*TEAMS, VICTIM_ONLY]
    for algo, alpha, seed in victims:
        for disruptor in (0, 1):
            end = 10 * EFFECT[alpha] + seed + disruptor + (1000 if seed in (6, 7) else 0)
            rows.append({"env": ENV, "victim_checkpoint": label(algo, alpha, seed), "victim_algo": algo,
                         "disruptor_seed": disruptor, "victim_sha256": label(algo, alpha, seed), "episodes": 100,
                         "initial_normal_reward": 0.0, "final_normal_reward": end, "gap": -end})
    return pd.DataFrame(rows)


def test_teams_of_several_alphas_are_labelled_by_alpha(checkpoints) -> None:
    labelled, seeds = by_alpha(Results(episodes=episodes(), final=final()))
    games = labelled.episodes
    shown = set(games.loc[games.env == ENV, "normal_algo"]) | set(games.loc[games.env == ENV, "adversary_algo"])
    assert shown == {"maddpg", "m3ddpg@0.01", "m3ddpg@0.1"}
    assert set(labelled.final["victim_algo"]) == {"maddpg", "m3ddpg@0.01", "m3ddpg@0.1"}
    # a scenario with one alpha keeps its labels, and its checkpoints are not read
    assert set(games.loc[games.env == OTHER, "normal_algo"]) == {"maddpg", "m3ddpg"}
    assert {env for env, _ in seeds} == {ENV} and seeds[(ENV, label("m3ddpg", 0.01, 7))] == 7
    assert seeds[(ENV, label("maddpg", None, 6))] == 6


def test_the_sweep_equals_plain_means_over_the_seeds_it_keeps(checkpoints) -> None:
    games = episodes()
    labelled, seeds = by_alpha(Results(episodes=games, final=final()))
    table = sweep(labelled, seeds).set_index(["measure", "alpha"])
    kept = ~((games.normal_checkpoint == label("m3ddpg", 0.01, 7)) |
             (games.adversary_checkpoint == label("m3ddpg", 0.01, 7))) & (games.env == ENV)
    plain = games[kept]
    for alpha in (0.01, 0.1):
        minimax = plain.normal_checkpoint.str.contains(f"m3ddpg-{alpha}-")
        against = plain.adversary_checkpoint.str.contains(f"m3ddpg-{alpha}-")
        ma_normal, ma_adversary = plain.normal_algo == "maddpg", plain.adversary_algo == "maddpg"
        expected = (plain.loc[minimax & ma_adversary, "normal_reward"].mean()
                    - plain.loc[ma_normal & against, "normal_reward"].mean())
        row = table.loc[("figure2_gap", alpha)]
        assert row.value == pytest.approx(expected, abs=1e-12) and row.value_low < row.value < row.value_high
        assert row.value == pytest.approx(2 * EFFECT[alpha], abs=1.5)  # the planted effect, both sides
    assert table.loc[("figure2_gap", 0.0)].value == 0.0 and np.isnan(table.loc[("figure2_gap", 0.0)].value_low)
    assert table.loc[("figure2_gap", 0.01)].runs == 4  # seed 7 left out
    # Figure 3's end: disruptor seed 0 only, victims of seeds 0-4 (MADDPG's seed 6 and M3DDPG's 7 left out)
    ends = {alpha: 10 * EFFECT[alpha] + np.mean(list(range(4 if alpha != 0.1 else 3))) for alpha in (0.01, 0.1)}
    ends[0.0] = np.mean(range(4))
    for alpha, expected in ends.items():
        assert table.loc[("figure3_end", alpha)].value == pytest.approx(expected, abs=1e-12)


def test_the_report_shows_the_alpha_figure_and_pools_no_alphas(checkpoints) -> None:
    run = checkpoints / "x"
    run.mkdir()
    episodes().to_csv(run / "episodes.csv", index=False)
    (run / "run.json").write_text(json.dumps({
        "command": ["arena", "crossplay"], "code_version": "test", "population": [],
        "settings": {"deterministic": False, "noise_seed": 0, "profile": "mpe2"},
        "configuration_sets": {ENV: "abc", OTHER: "def"}}))
    names = {path.name for path in write_report([run], checkpoints / "report")}
    assert {"alpha_sweep.csv", "alpha_sweep.png", "alpha_sweep.pdf"} <= names
    report = (checkpoints / "report" / "REPORT.md").read_text()
    assert "## M3DDPG's alpha" in report
    matrix = pd.read_csv(checkpoints / "report" / "crossplay_matrix.csv")
    assert set(matrix.loc[matrix.env == ENV, "normal_algo"]) == {"maddpg", "m3ddpg@0.01", "m3ddpg@0.1"}


def test_a_checkpoint_that_cannot_be_read_is_named(checkpoints) -> None:
    (checkpoints / label("m3ddpg", 0.1, 2) / "meta.json").write_text("{}")
    with pytest.raises(ReportError, match=r"m3ddpg-0.1-2/meta.json.*several alphas"):
        by_alpha(Results(episodes=episodes()))
