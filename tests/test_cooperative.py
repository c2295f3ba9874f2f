"""A cooperative scenario (cooperative navigation, no adversary) through training, partner cross-play, disruption
and the report, as `tournaments.seating` defines them, with the CLI as a user drives it. The learners' numerics
on it are in tests/test_learner.py (MAAL rates, update rounds against autograd)."""

from __future__ import annotations

import json
import warnings
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
import torch

from agents.checkpoint import load_checkpoint
from agents.learner import Hyperparameters
from agents.teams import TeamPolicy
from arena.envs import make
from arena.scenarios import NAMES, get, parse_list
from results.replays import captions
from tests.command_line import in_process
from tournaments.crossplay import cell_key, plan, play_cell
from tournaments.disruption import Disruptors, DisruptSettings
from tournaments.evaluation import EvaluationSettings, evaluate
from tournaments.population import load_population
from tournaments.reference import reference_evaluate
from tournaments.replay import record
from tournaments.seating import disrupted_seats, partner_seating, seated_teams, seatings
from tournaments.threats import make_threat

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
    # partner scores are rliable tasks of their own, never pooled with opponents' (none here: no mixed table)
    pooled = pd.read_csv(tmp_path / "report" / "aggregates_cooperative.csv")
    assert set(pooled.tasks) == {1} and not (tmp_path / "report" / "aggregates.csv").exists()
    assert "Aggregates across scenarios (cooperative scenarios)" in report
    by_seat = pd.read_csv(tmp_path / "report" / "disruption_by_seat.csv")
    assert list(by_seat.seat) == AGENTS
    np.testing.assert_allclose(by_seat.final, final.set_index("disruptor_agents").final_normal_reward[AGENTS],
                               rtol=1e-12)
    overall = pd.read_csv(tmp_path / "report" / "disruption.csv")
    np.testing.assert_allclose(overall.final.iloc[0], final.final_normal_reward.mean(), rtol=1e-12)


def test_a_stress_cell_is_the_partner_cell_under_its_threat(teams, tmp_path) -> None:
    """`arena stress` on a cooperative scenario seats its cells as the cross-play does and perturbs the whole
    seated team: strength 0 is the partner cell, a perturbed cell is the mean over seatings of the evaluator under
    the threat; what has no meaning without an adversary is a one-line refusal."""
    out, cache = tmp_path / "stress", tmp_path / "cache"
    done = in_process("stress", "--envs", SCENARIO, "--population", str(teams), "--threat", "action-noise",
                      "--strengths", "0.3", "--configs", "20", "--out", str(out), "--cache", str(cache))
    assert done.returncode == 0, done.stderr
    episodes = pd.read_parquet(out / "stress_episodes.parquet")
    assert len(episodes) == 2 * 4 * 20 and episodes.adversary_reward.isna().all()
    team, partner = load_population([teams / "maddpg", teams / "m3ddpg"])
    settings = EvaluationSettings(count=20)
    cell = next(c for c in plan({SCENARIO: [team, partner]}) if c.normal is team and c.adversary is partner)
    clean = play_cell(cell_key(cell, settings), team.checkpoint, partner.checkpoint)
    threat = make_threat("action-noise", 0.3)
    first, second = TeamPolicy(team.checkpoint, "normal"), TeamPolicy(partner.checkpoint, "normal")
    perturbed = np.mean([evaluate(SCENARIO, *seated_teams(get(SCENARIO), seating, first, second), settings,
                                  threats=[threat]).normal for seating in seatings(get(SCENARIO))], 0)
    rows = episodes[(episodes.normal_checkpoint == team.label) & (episodes.adversary_checkpoint == partner.label)]
    np.testing.assert_array_equal(rows[rows.strength == 0].normal_reward, clean["normal_reward"])
    np.testing.assert_array_equal(rows[rows.strength == 0.3].normal_reward, perturbed)
    assert not np.array_equal(perturbed, clean["normal_reward"])
    # one team alone (its cells from the cache): no cross-run pair, so no curve, and the report says so
    done = in_process("stress", "--envs", SCENARIO, "--population", str(teams / "maddpg"), "--threat",
                      "action-noise", "--strengths", "0.3", "--configs", "20", "--out", str(tmp_path / "alone"),
                      "--cache", str(cache))
    assert done.returncode == 0, done.stderr
    assert "No robustness curve" in (tmp_path / "alone" / "report" / "REPORT.md").read_text()

    for flags, fragment in ((["--threat", "obs-noise", "--side", "adversary"], "cooperative, it has no adversary"),
                            (["--threat", "traitor"], "`arena disrupt`'s disruptor, one per seat")):
        done = in_process("stress", "--envs", SCENARIO, "--population", str(teams), *flags, "--out",
                          str(tmp_path / "refused"), "--cache", str(cache))
        assert done.returncode == 1 and fragment in done.stderr and len(done.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "refused").exists()


def test_a_replay_is_one_partner_seating(teams, tmp_path) -> None:
    """A cooperative match seats the partner's agent in one seat: its return is that seating's (the team's own
    on the diagonal, where it equals the cross-play cell), and the frames say where the partner sits."""
    team, partner = load_population([teams / "maddpg", teams / "m3ddpg"])
    settings = EvaluationSettings()
    spec = get(SCENARIO)
    config = 3
    match = record(team, partner, config, settings, seat="agent_1")
    seating = partner_seating(spec, "agent_1")
    assert seating.second == ("agent_1",) and match.seat == "agent_1"
    first, second = TeamPolicy(team.checkpoint, "normal"), TeamPolicy(partner.checkpoint, "normal")
    alone = evaluate(SCENARIO, *seated_teams(spec, seating, first, second), replace(settings, count=config + 1))
    assert match.normal_return[-1] == pytest.approx(alone.normal[config], abs=1e-5)
    assert np.isnan(match.adversary_return).all()
    diagonal = record(team, team, config, settings)
    cell = next(c for c in plan({SCENARIO: [team]}))
    own = play_cell(cell_key(cell, replace(settings, count=config + 1)), team.checkpoint, team.checkpoint)
    assert diagonal.seat == "agent_0" and diagonal.normal_return[-1] == pytest.approx(own["normal_reward"][config],
                                                                                      abs=1e-5)
    assert captions(match, 25) == (f"team: MA (maddpg)  {match.normal_return[25]:+.2f}",
                                   "partner in agent_1: Minimax (m3ddpg)")

    done = in_process("replay", str(teams / "maddpg"), str(teams / "m3ddpg"), "--seat", "agent_9", "--out",
                      str(tmp_path / "match.gif"))
    assert done.returncode == 1 and "not a seat of cooperative-navigation" in done.stderr
    done = in_process("replay", str(teams / "maddpg"), str(teams / "m3ddpg"), "--seat", "agent_2", "--out",
                      str(tmp_path / "match.gif"))
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "match.gif").stat().st_size > 0


def test_one_agents_partner_cell_is_the_partner_alone(tmp_path) -> None:
    """`simple` has one seat: cell (A, B) seats B's agent and none of A's, so it is B's team alone, (B, B); and
    with no teammates left there is nothing to disrupt."""
    for algo, seed in (("maddpg", 0), ("ddpg", 1)):
        done = in_process("train", "--env", "simple", "--algo", algo, "--seed", str(seed), "--out",
                          str(tmp_path / algo), *TINY_TRAIN)
        assert done.returncode == 0, done.stderr
    first, second = load_population([tmp_path / "maddpg", tmp_path / "ddpg"])
    settings = EvaluationSettings(count=20)
    cells = {(c.normal.label, c.adversary.label): c for c in plan({"simple": [first, second]})}
    played = {pair: play_cell(cell_key(cell, settings), cell.normal.checkpoint, cell.adversary.checkpoint)
              for pair, cell in cells.items()}
    a, b = first.label, second.label
    np.testing.assert_array_equal(played[(a, b)]["normal_reward"], played[(b, b)]["normal_reward"])
    np.testing.assert_array_equal(played[(b, a)]["normal_reward"], played[(a, a)]["normal_reward"])
    assert not np.array_equal(played[(a, a)]["normal_reward"], played[(b, b)]["normal_reward"])
    done = in_process("disrupt", "--victim", str(tmp_path / "maddpg"), "--seeds", "0", "--out",
                      str(tmp_path / "disrupt"), "--no-report", *TINY_DISRUPT)
    assert done.returncode == 1 and "simple has one agent" in done.stderr
