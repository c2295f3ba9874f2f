"""Disruptive adversaries: zero-sum rewards, a frozen victim, the convergence rule, learning, reproducibility."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from agents.checkpoint import load_checkpoint
from agents.learner import Hyperparameters
from agents.training import untrained_checkpoint
from tournaments.disruption import (
    Disruptors,
    DisruptSettings,
    converged,
    disruptor_jobs,
    run_key,
    train_disruptor,
    train_disruptors,
    write_disruptor,
)
from tournaments.population import load_population
from tournaments.scheduling import Execution, run_jobs

FAST = replace(Hyperparameters(), learning_starts=5000, batch_size=256, buffer_size=100_000)


def victim(tmp_path, scenario, algo="maddpg"):
    return load_population([untrained_checkpoint(tmp_path / scenario, scenario, algo)])[0]


def test_convergence_rule() -> None:
    assert not converged([5.0, 4.0, 3.0], patience=0, tolerance=0.0)  # disabled
    assert not converged([5.0, 4.0, 3.0, 2.0], patience=2, tolerance=0.0)  # still finding new lows
    assert converged([5.0, 3.0, 3.5, 3.2], patience=2, tolerance=0.0)  # two points without a new low
    assert not converged([5.0, 3.0, 3.5, 2.9], patience=2, tolerance=0.0)
    assert converged([5.0, 3.0, 3.5, 2.9], patience=2, tolerance=0.2)  # 0.1 lower is within the tolerance
    assert not converged([5.0, 3.0], patience=2, tolerance=0.0)  # too few points to judge


@pytest.mark.parametrize("scenario", ["keep-away", "predator-prey"])
def test_the_disruptor_learns_from_minus_the_frozen_teams_reward(scenario, tmp_path) -> None:
    member = victim(tmp_path, scenario)
    run = Disruptors([member.checkpoint], [0], DisruptSettings(episodes=100, hp=FAST))
    before = {k: v.clone() for k, v in member.checkpoint.tensors.items()}
    run.run_batch(50)
    rewards = run.replay.split(run.replay.rows[0, : len(run.replay)]).rewards
    assert len(run.replay) == 50 * 25 and rewards.shape[1] == 1  # one learner: the adversary
    if scenario == "keep-away":  # the normal reward is -dist(goal) <= 0, so minus it is >= 0
        assert (rewards >= 0).all() and (rewards > 0).any()
    else:  # the predators' reward is +10 per touch >= 0, so the prey's zero-sum reward is <= 0
        assert (rewards <= 0).all() and torch.all(rewards % 10 == 0)
    # the victim is never trained
    assert all(torch.equal(before[k], member.checkpoint.tensors[k]) for k in before)
    assert all(torch.equal(run.victims[0].network.weights[0][k, :w.shape[0]], w)
               for k, w in enumerate(member.checkpoint.tensors[f"actor.{a}.0.weight"] for a in run.victims[0].agents))


def test_a_disruptor_lowers_the_frozen_teams_reward(tmp_path) -> None:
    member = victim(tmp_path, "physical-deception")
    settings = DisruptSettings(episodes=2000, eval_every=500, hp=FAST)
    result = train_disruptor(run_key(member, 0, settings), member.checkpoint)
    curve = result["curve"]
    assert curve["episode"] == [0, 500, 1000, 1500, 2000] and curve["configs"][-1] == 2500
    assert curve["update_rounds"][0] == 0 and curve["update_rounds"][-1] > 400
    # physical deception: the disruptor learns to sit on the goal, which the normal team's reward pays for
    assert curve["normal_reward"][-1] < curve["normal_reward"][0] - 4.0
    assert result["final"]["normal_reward"].mean() == pytest.approx(curve["normal_reward"][-1])


def test_runs_repeat_bit_for_bit_and_stop_early_by_the_rule(tmp_path) -> None:
    member = victim(tmp_path, "keep-away")
    settings = DisruptSettings(episodes=600, eval_every=100, configs=300, hp=FAST)
    first, second = (train_disruptor(run_key(member, 3, settings), member.checkpoint) for _ in range(2))
    numbers = [column for column in first["curve"] if column != "wall_time_s"]
    assert all(first["curve"][column] == second["curve"][column] for column in numbers)
    assert all(np.array_equal(first["tensors"][k], second["tensors"][k]) for k in first["tensors"])
    other_seed = train_disruptor(run_key(member, 4, settings), member.checkpoint)
    assert other_seed["curve"]["normal_reward"] != first["curve"]["normal_reward"]
    # with a huge tolerance nothing counts as progress: the run stops `patience` points after episode 0
    patient = replace(settings, patience=2, tolerance=1e9)
    stopped = train_disruptor(run_key(member, 3, patient), member.checkpoint)
    assert stopped["converged"] and stopped["episodes"] == 200
    assert stopped["curve"]["episode"] == [0, 100, 200] and stopped["curve"]["configs"] == [300, 300, 2500]


def test_disruptors_trained_as_one_batch_equal_their_lone_runs(tmp_path) -> None:
    """Two victims x two seeds as one batch, the victims stacked; with patience 2 the runs stop at different
    points, and each run's curve, final evaluation, weights and metadata are its lone run's, to the bit."""
    members = load_population([untrained_checkpoint(tmp_path / algo, "keep-away", algo, seed=seed)
                               for algo, seed in (("maddpg", 0), ("m3ddpg", 5))])
    settings = DisruptSettings(episodes=600, eval_every=100, configs=50, patience=2,
                               hp=replace(FAST, learning_starts=500))
    keys = [run_key(member, seed, settings) for member in members for seed in (0, 1)]
    victims = [member.checkpoint for member in members for _ in (0, 1)]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # bit identity is a claim about one thread count
    try:
        batched = train_disruptors(keys, victims, [None] * len(keys))
        lone = [train_disruptor(key, checkpoint) for key, checkpoint in zip(keys, victims, strict=True)]
    finally:
        torch.set_num_threads(threads)
    assert len({result["episodes"] for result in lone}) > 1  # some stopped early, while the others trained on
    for mine, theirs in zip(batched, lone, strict=True):
        assert {k: v for k, v in mine["curve"].items() if k != "wall_time_s"} == {
            k: v for k, v in theirs["curve"].items() if k != "wall_time_s"}
        for part in ("final", "tensors"):
            assert mine[part].keys() == theirs[part].keys()
            assert all(np.array_equal(mine[part][k], theirs[part][k]) for k in mine[part]), part
        assert [mine[k] for k in ("episodes", "converged", "update_rounds")] == [
            theirs[k] for k in ("episodes", "converged", "update_rounds")]
        assert {**mine["meta"], "wall_time_s": 0} == {**theirs["meta"], "wall_time_s": 0}


def test_disruptor_checkpoints_hold_the_victim_and_the_new_adversary(tmp_path) -> None:
    member = victim(tmp_path, "predator-prey", "m3ddpg")
    settings = DisruptSettings(episodes=100, eval_every=100, configs=50, hp=FAST)
    result = train_disruptor(run_key(member, 0, settings), member.checkpoint)
    write_disruptor(tmp_path / "disruptor", result)
    checkpoint = load_checkpoint(tmp_path / "disruptor")
    assert (checkpoint.algorithm("normal"), checkpoint.algorithm("adversary")) == ("m3ddpg", "ddpg")
    assert checkpoint.meta["disruptor"]["victim_sha256"] == member.sha256
    for name, tensor in member.checkpoint.tensors.items():
        if not name.startswith("actor.agent_0."):  # the prey is the adversary; the predators are the victim
            assert torch.equal(checkpoint.tensors[name], tensor)


def test_disruptor_runs_are_cached_by_content(tmp_path) -> None:
    member = victim(tmp_path, "keep-away")
    settings = DisruptSettings(episodes=100, eval_every=100, configs=20, hp=FAST)
    jobs = disruptor_jobs([member], [0, 1], settings, tmp_path / "cache")
    first = {job_id: (result, computed) for job_id, result, computed in run_jobs(jobs, Execution(jobs=1))}
    assert all(computed for _, computed in first.values())
    again = {job_id: (result, computed) for job_id, result, computed in run_jobs(jobs, Execution(jobs=1))}
    assert not any(computed for _, computed in again.values())
    for job_id, (result, _) in again.items():
        assert result["curve"] == first[job_id][0]["curve"]


def test_progress_reports_episodes_and_the_latest_curve_point(tmp_path) -> None:
    member = victim(tmp_path, "keep-away")
    settings = DisruptSettings(episodes=300, eval_every=200, num_envs=50, configs=20, hp=FAST)
    updates = []
    result = train_disruptor(run_key(member, 0, settings), member.checkpoint, updates.append)
    episodes = [update["episode"] for update in updates]
    assert episodes == sorted(episodes) and episodes[0] == 0 and episodes[-1] == 300
    assert {50, 100, 150, 250} <= set(episodes)  # every batch, not only the curve points
    assert {update["normal_reward"] for update in updates} == set(result["curve"]["normal_reward"])
    assert all(update["total"] == 300 for update in updates)
