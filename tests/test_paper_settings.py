"""The training configuration pinned against the paper and the released code, with their values written out here
(never read from this project's own defaults), and the update schedule against the released code's count."""

from __future__ import annotations

import dataclasses

import pytest

from agents.learner import Hyperparameters
from agents.rollout import update_rounds_due
from agents.training import TrainConfig
from arena.envs import MAX_CYCLES

# Lowe et al. 2017 (MADDPG), appendix: the training configuration the M3DDPG paper adopts ("the same training
# configurations", section 5)
PAPER = {
    "lr_actor": 0.01,
    "lr_critic": 0.01,
    "gamma": 0.95,
    "batch_size": 1024,
    "buffer_size": 1_000_000,
    "update_every": 100,  # "update the parameters after every 100 samples added to the replay buffer"
    "tau": 0.01,
    "hidden": (64, 64),  # two-layer ReLU MLP, 64 units per layer
    "maal_variant": "paper",  # Eqs. 13-14
    "maal_steps": 1,  # one gradient step (Eq. 12)
}
# openai/maddpg and dadadidodi/m3ddpg (maddpg/trainer/maddpg.py, experiments/train.py), where the papers are silent
RELEASED = {
    "learning_starts": 1024 * 25,  # max_replay_buffer_len = batch_size * max_episode_len
    "grad_clip": 0.5,  # minimize_and_clip(..., grad_norm_clipping=0.5)
    "actor_reg": 1e-3,  # loss = pg_loss + p_reg * 1e-3
    "alpha_team": 1e-5,  # --adv-eps-s
    "target_init": "independent",  # target_p_func / target_q_func: their own variables, Polyak updates only
}
ALPHA_GRID = (0.1, 0.01, 0.001)  # "alpha is selected from a grid search over 0.1, 0.01 and 0.001"
EPISODES, EPISODE_LENGTH = 60_000, 25  # train.py --num-episodes, --max-episode-len


def test_every_hyperparameter_default_is_pinned() -> None:
    defaults = Hyperparameters()
    fields = {f.name for f in dataclasses.fields(Hyperparameters)}
    assert fields == {*PAPER, *RELEASED, "alpha"}, "a new hyper-parameter needs its source pinned here"
    for name, value in {**PAPER, **RELEASED}.items():
        assert getattr(defaults, name) == value, name
    assert defaults.alpha in ALPHA_GRID  # the paper gives the grid, not a default
    assert all(f.metadata.get("help") for f in dataclasses.fields(Hyperparameters))


def test_run_defaults_are_the_papers() -> None:
    config = TrainConfig("keep-away")
    assert (config.episodes, MAX_CYCLES, config.profile) == (EPISODES, EPISODE_LENGTH, "mpe2")
    assert config.hp == Hyperparameters()


def released_rounds(episodes: int, learning_starts: int = 1024 * 25, every: int = 100) -> int:
    """experiments/train.py: one env, train_step += 1 after every step; maddpg.py update() runs a round when
    len(replay_buffer) >= max_replay_buffer_len and train_step % 100 == 0 (the buffer holds train_step
    transitions until it is full, after which it is far past learning_starts)."""
    return sum(1 for t in range(1, episodes * EPISODE_LENGTH + 1) if t >= learning_starts and t % every == 0)


def batched_rounds(episodes: int, num_envs: int, hp: Hyperparameters) -> int:
    """The arithmetic of agents.training.Run: batches of up to num_envs episodes, every step adding one
    transition per world and owing update_rounds_due rounds."""
    done = transitions = rounds = 0
    while done < episodes:
        batch = min(num_envs, episodes - done)
        for _ in range(EPISODE_LENGTH):
            rounds += update_rounds_due(transitions, transitions + batch, hp)
            transitions += batch
        done += batch
    return rounds


def test_the_paper_budget_has_the_released_codes_update_rounds() -> None:
    assert released_rounds(EPISODES) == 14_745


@pytest.mark.parametrize("num_envs", [1, 64, 100, 300, 1000, 2500])
def test_update_rounds_over_the_full_budget(num_envs: int) -> None:
    assert batched_rounds(EPISODES, num_envs, Hyperparameters()) == 14_745


@pytest.mark.parametrize(("episodes", "num_envs", "learning_starts", "every"), [
    (1_234, 300, 25_600, 100),  # 1,234 episodes: four batches of 300 and one of 34
    (777, 64, 5_050, 100),  # learning_starts not a multiple of the update period
    (500, 7, 1_000, 30),
])
def test_update_rounds_over_other_budgets(episodes: int, num_envs: int, learning_starts: int, every: int) -> None:
    hp = dataclasses.replace(Hyperparameters(), learning_starts=learning_starts, update_every=every)
    assert batched_rounds(episodes, num_envs, hp) == released_rounds(episodes, learning_starts, every)
