"""Real, untrained checkpoints for the tournament tests: freshly initialised actors, written as `arena train` does."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from agents.checkpoint import write_checkpoint
from agents.learner import Hyperparameters
from agents.training import Run, TrainConfig


def make_checkpoint(directory: Path, scenario: str, normal_algo: str = "maddpg", adversary_algo: str | None = None,
                    seed: int = 0) -> Path:
    config = TrainConfig(scenario, normal_algo=normal_algo, adversary_algo=adversary_algo or normal_algo,
                         seed=seed, episodes=1, hp=replace(Hyperparameters(), buffer_size=16))
    run = Run(config)
    write_checkpoint(directory, run.learner.actor_tensors(), run.meta())
    return directory
