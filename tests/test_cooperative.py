"""A cooperative scenario (cooperative navigation, no adversary) through training, partner cross-play, disruption
and the report, as `tournaments.seating` defines them, with the CLI as a user drives it. The learners' numerics
on it are in tests/test_learner.py (MAAL rates, update rounds against autograd)."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pandas as pd
import pytest
import torch

from agents.checkpoint import load_checkpoint
from agents.learner import Hyperparameters
from agents.teams import TeamPolicy
from arena.envs import make
from arena.scenarios import NAMES, get, parse_list
from tests.command_line import in_process
from tournaments.crossplay import cell_key, plan, play_cell
from tournaments.disruption import Disruptors, DisruptSettings
from tournaments.evaluation import EvaluationSettings
from tournaments.population import load_population
from tournaments.reference import reference_evaluate
from tournaments.seating import disrupted_seats, seatings

SCENARIO = "cooperative-navigation"
AGENTS = ["agent_0", "agent_1", "agent_2"]
# a tiny run of a few hundred episodes: 30 update rounds move the actors off their initialisation
TINY_TRAIN = ["--episodes", "200", "--num-envs", "50", "--learning-starts", "2000", "--batch-size", "64",
              "--buffer-size", "10000", "--log-every", "100", "--save-every", "200"]
TINY_DISRUPT = ["--episodes", "50", "--eval-every", "50", "--configs", "100", "--num-envs", "50",
                "--learning-starts", "500", "--batch-size", "64", "--buffer-size", "10000"]
FLOAT64_ATOL = 1e-6  # as tests/test_reference_evaluation.py: float64 kernels differ in the last bits only


@pytest.fixture(scope="module")
def teams(tmp_path_factory):
    """Two tiny teams trained by `arena train --env cooperative-navigation`, MADDPG and M3DDPG."""
    root = tmp_path_factory.mktemp("cooperative")
    for algo, seed in (("maddpg", 0), ("m3ddpg", 1)):
        done = in_process("train", "--env", SCENARIO, "--algo", algo, "--seed", str(seed), "--out",
                          str(root / algo), *TINY_TRAIN)
        assert done.returncode == 0, done.stderr
    return root


def test_arena_train_trains_the_whole_team_with_the_normal_algorithm(teams) -> None:
    checkpoint = load_checkpoint(teams / "m3ddpg")
    assert [(a.name, a.role, a.algorithm) for a in checkpoint.agents] == [(a, "normal", "m3ddpg") for a in AGENTS]
    curve = pd.read_csv(teams / "m3ddpg" / "curve.csv")
    assert curve.reward_adversary_team.isna().all() and np.isfinite(curve.reward_normal_team).all()
    torch.testing.assert_close(torch.tensor(curve.reward_normal_team.to_numpy()),
                               torch.tensor(curve[[f"reward_{a}" for a in AGENTS]].mean(axis=1).to_numpy()))
    assert curve.update_rounds.iloc[-1] > 0


def test_envs_all_is_still_the_papers_four() -> None:
    assert parse_list("all") == list(NAMES) and SCENARIO not in NAMES and len(NAMES) == 4


def test_a_partner_cell_is_the_mean_over_seats_on_mpe2(teams) -> None:
    """Cell (A, B): B's agent in each seat in turn, A's in the others, the team's return averaged over the three
    seatings; checked against mpe2's own env with the two checkpoints' actors as separate teams."""
    team, partner = load_population([teams / "maddpg", teams / "m3ddpg"])
    settings = EvaluationSettings(count=4, dtype="float64")
    cell = next(c for c in plan({SCENARIO: [team, partner]}) if c.normal is team and c.adversary is partner)
    played = play_cell(cell_key(cell, settings), team.checkpoint, partner.checkpoint)
    assert [s.second for s in seatings(get(SCENARIO))] == [(a,) for a in AGENTS]
    per_seat = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the reference's mean over the absent adversary: NaN
        for seat in AGENTS:
            others = TeamPolicy(team.checkpoint, "normal", torch.float64, only=[a for a in AGENTS if a != seat])
            newcomer = TeamPolicy(partner.checkpoint, "normal", torch.float64, only=[seat])
            per_seat.append(reference_evaluate(SCENARIO, others, newcomer, 4).normal)
    np.testing.assert_allclose(played["normal_reward"], np.mean(per_seat, 0), rtol=0, atol=FLOAT64_ATOL)
    assert np.isnan(played["adversary_reward"]).all()
    # the seats differ, so the mean is not any one seating's
    assert max(np.abs(per_seat[0] - per_seat[1]).max(), np.abs(per_seat[0] - per_seat[2]).max()) > 1e-3


def test_a_disruptor_takes_one_seat_and_learns_on_minus_the_teams_reward(teams) -> None:
    victim = load_checkpoint(teams / "maddpg")
    assert disrupted_seats(victim.spec) == [(a,) for a in AGENTS]
    settings = DisruptSettings(episodes=100, hp=Hyperparameters(learning_starts=1000, batch_size=64,
                                                                buffer_size=10_000))
    run = Disruptors([victim], [0], settings, ("agent_1",))
    assert run.learned == ["agent_1"] and run.victims[0].agents == ["agent_0", "agent_2"]
    env = make(SCENARIO, 4)
    rewards = {a: torch.tensor([-1.0, -2.0, 0.0, -3.0]) * (k + 1) for k, a in enumerate(AGENTS)}
    torch.testing.assert_close(run.objective(env, rewards)[:, 0], -torch.stack(list(rewards.values())).mean(0))
    before = {k: v.clone() for k, v in victim.tensors.items()}
    run.run_batch(50)
    assert len(run.replay) == 50 * 25
    assert all(torch.equal(before[k], victim.tensors[k]) for k in before)  # the other members stay frozen
    # the evaluation seats the disruptor among the frozen members: no adversary, the team's mean return
    returns = run.evaluate(0, 5)
    assert np.isnan(returns.adversary).all() and np.isfinite(returns.normal).all()
    tensors = run.actor_tensors(0)
    assert torch.equal(tensors["actor.agent_0.0.weight"], victim.tensors["actor.agent_0.0.weight"])
    assert not torch.equal(tensors["actor.agent_1.0.weight"], victim.tensors["actor.agent_1.0.weight"])


def test_crossplay_disrupt_and_report_on_the_cli(teams, tmp_path) -> None:
    out, cache = tmp_path / "crossplay", tmp_path / "cache"
    done = in_process("crossplay", "--envs", SCENARIO, "--population", str(teams), "--configs", "40", "--out",
                      str(out), "--cache", str(cache), "--no-report")
    assert done.returncode == 0, done.stderr
    assert "4 cells (0 from the cache)" in done.stdout
    episodes = pd.read_parquet(out / "episodes.parquet")
    assert len(episodes) == 4 * 40 and episodes.adversary_reward.isna().all()
    pairs = set(zip(episodes.normal_algo, episodes.adversary_algo, strict=True))
    assert pairs == {(a, b) for a in ("maddpg", "m3ddpg") for b in ("maddpg", "m3ddpg")}
    assert {m["adversary_algo"] for m in json.loads((out / "run.json").read_text())["population"]} == {
        "maddpg", "m3ddpg"}

    disrupted = tmp_path / "disrupt"
    done = in_process("disrupt", "--victim", str(teams / "m3ddpg"), "--seeds", "0", "--out", str(disrupted),
                      "--cache", str(cache), "--no-report", *TINY_DISRUPT)
    assert done.returncode == 0, done.stderr
    final = pd.read_csv(disrupted / "final.csv")
    assert sorted(final.disruptor_agents) == AGENTS and set(final.final_configs) == {2500}
    curves = pd.read_csv(disrupted / "curves.csv")
    assert sorted(curves[curves.disruptor_agents == "agent_2"].episode) == [0, 50]
    folders = sorted((disrupted / "disruptors" / SCENARIO).rglob("seed-0"))
    assert [folder.parent.name for folder in folders] == [f"seat-{a}" for a in AGENTS]
    for folder in folders:
        assert load_checkpoint(folder).meta["disruptor"]["agents"] == [folder.parent.name.removeprefix("seat-")]

    done = in_process("report", str(out), str(disrupted), "--out", str(tmp_path / "report"))
    assert done.returncode == 0, done.stderr
    report = (tmp_path / "report" / "REPORT.md").read_text()
    assert "Cooperative navigation: cooperative (no adversary), so its cross-play is partner cross-play" in report
    assert "not defined: no adversary returns" in report  # the two-role ratings need an adversary
    assert "The paper's findings" not in report  # they are about opponents, not partners
    assert "one member replaced by a disruptor, per seat" in report
    by_seat = pd.read_csv(tmp_path / "report" / "disruption_by_seat.csv")
    assert list(by_seat.seat) == AGENTS
    np.testing.assert_allclose(by_seat.final, final.set_index("disruptor_agents").final_normal_reward[AGENTS],
                               rtol=1e-12)
    overall = pd.read_csv(tmp_path / "report" / "disruption.csv")
    np.testing.assert_allclose(overall.final.iloc[0], final.final_normal_reward.mean(), rtol=1e-12)
