"""One update round on its own: milliseconds per round of every algorithm, best of a few repeats.

    python benchmarks/update_round.py [--env predator-prey] [--algos maddpg,m3ddpg,ddpg] [--rounds 100] [--profile]

The round is the hot path of training (14,745 of them in the paper's budget); timing it apart from the env and
the rollout separates a change to the learner from the noise of a whole training run. With --profile it also
prints, per algorithm, torch.profiler's table of 20 rounds by operator and input shape: where a round's time goes.
"""

from __future__ import annotations

import argparse
import time

import torch
from torch.profiler import ProfilerActivity, profile

from agents.learner import Hyperparameters, Learner
from agents.replay import Batch, ReplayBuffer
from arena.scenarios import get


def setup(scenario: str, algo: str) -> tuple[Learner, ReplayBuffer]:
    """A lone learner and a replay of 50,000 random transitions."""
    spec = get(scenario)
    learner = Learner(spec, dict.fromkeys(spec.agents, algo), Hyperparameters(), torch.Generator().manual_seed(0))
    size, g = 50_000, torch.Generator().manual_seed(1)
    replay = ReplayBuffer(size, spec.num_agents, learner.max_obs, spec.act_dim)
    replay.add(Batch(torch.randn(size, spec.num_agents, learner.max_obs, generator=g),
                     torch.rand(size, spec.num_agents, spec.act_dim, generator=g),
                     torch.randn(size, spec.num_agents, generator=g),
                     torch.randn(size, spec.num_agents, learner.max_obs, generator=g)))
    return learner, replay


def milliseconds_per_round(scenario: str, algo: str, rounds: int, repeats: int = 3) -> float:
    learner, replay = setup(scenario, algo)
    generator = torch.Generator().manual_seed(2)
    for _ in range(rounds // 5):  # warm-up
        learner.update(replay, generator)
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(rounds):
            learner.update(replay, generator)
        best = min(best, (time.perf_counter() - start) / rounds)
    return best * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="predator-prey")
    parser.add_argument("--algos", default="maddpg,m3ddpg,ddpg")
    parser.add_argument("--rounds", type=int, default=100)
    parser.add_argument("--profile", action="store_true", help="also profile 20 rounds by operator and shape")
    args = parser.parse_args()
    print(f"# {args.env}, torch {torch.__version__}, {torch.get_num_threads()} threads, batch 1024")
    for algo in args.algos.split(","):
        print(f"{algo}: {milliseconds_per_round(args.env, algo, args.rounds):.2f} ms per update round", flush=True)
        if args.profile:
            learner, replay = setup(args.env, algo)
            generator = torch.Generator().manual_seed(2)
            for _ in range(5):  # warm-up
                learner.update(replay, generator)
            with profile(activities=[ProfilerActivity.CPU], record_shapes=True) as profiled:
                for _ in range(20):
                    learner.update(replay, generator)
            print(profiled.key_averages(group_by_input_shape=True).table(
                sort_by="self_cpu_time_total", row_limit=20, max_name_column_width=24, max_shapes_column_width=70))


if __name__ == "__main__":
    main()
