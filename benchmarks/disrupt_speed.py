"""Wall time of one disruptor run: `arena disrupt`'s cached job, start to finish, evaluations included.

    python benchmarks/disrupt_speed.py [--envs all] [--episodes 20000] [--seed 0]

Against an untrained checkpoint per scenario (the victim's weights do not change the cost), trains a disruptor
with `tournaments.disruption.train_disruptor` under DisruptSettings' defaults (DDPG with the paper's
hyper-parameters, 100 worlds at a time, the curve evaluated on all 2500 fixed configurations every 1000
episodes) and reports total seconds, update rounds, update rounds/s and training env-steps/s, plus the share of
the time the curve's evaluations take (one evaluation timed separately, times the number of curve points). The
issue's goal: under 60 s for 20,000 episodes on 2 CPU cores, evaluation included.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import torch

from agents.checkpoint import Checkpoint
from agents.training import untrained_checkpoint
from arena.configs import SET_SIZE
from arena.envs import MAX_CYCLES
from arena.scenarios import parse_list
from tournaments.disruption import Disruptors, DisruptSettings, run_key, train_disruptor
from tournaments.population import load_population


def evaluation_seconds(victim: Checkpoint, seed: int, settings: DisruptSettings, repeats: int = 3) -> float:
    """One curve point: the victim against a fresh disruptor on `settings.configs` configurations (best of)."""
    run = Disruptors([victim], [seed], settings)
    run.evaluate(0, settings.configs)  # warm-up
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        run.evaluate(0, settings.configs)
        best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", default="all")
    parser.add_argument("--episodes", type=int, default=20_000)
    parser.add_argument("--seed", type=int, default=0, help="the disruptor's seed")
    args = parser.parse_args()
    settings = DisruptSettings(episodes=args.episodes)
    points = -(-settings.episodes // settings.eval_every) + 1  # episode 0, every eval_every, the last episode
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads")
    print(f"# {settings.episodes} episodes, {settings.num_envs} worlds at a time, {points} curve points on "
          f"{settings.configs} configurations; hyper-parameters {settings.hp.as_dict()}")
    print(f"{'scenario':22} {'total s':>8} {'rounds':>7} {'rounds/s':>9} {'env-steps/s':>12} {'eval s':>7} "
          f"{'eval share':>10}")
    with tempfile.TemporaryDirectory() as folder:
        for name in parse_list(args.envs):
            (victim,) = load_population([untrained_checkpoint(Path(folder) / name, name, seed=1)])
            one_evaluation = evaluation_seconds(victim.checkpoint, args.seed, settings)
            start = time.perf_counter()
            result = train_disruptor(run_key(victim, args.seed, settings), victim.checkpoint)
            seconds = time.perf_counter() - start
            rounds = result["update_rounds"]
            steps = result["episodes"] * MAX_CYCLES
            evaluations = one_evaluation * points * settings.configs / SET_SIZE
            print(f"{name:22} {seconds:8.1f} {rounds:7d} {rounds / seconds:9.1f} {steps / seconds:12,.0f} "
                  f"{evaluations:7.1f} {evaluations / seconds:10.0%}", flush=True)
    print("# env-steps/s counts training steps only (episodes x 25); eval s is one evaluation timed separately, "
          "times the number of curve points (an estimate)")


if __name__ == "__main__":
    main()
