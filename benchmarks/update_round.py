"""One update round on its own: milliseconds per round and run of every algorithm, best of a few repeats.

    python benchmarks/update_round.py [--env predator-prey] [--algos maddpg,m3ddpg,ddpg] [--runs 1]
                                      [--replay 50000] [--rounds 100] [--profile]

The round is the hot path of training (14,745 of them in the paper's budget); timing it apart from the env and
the rollout separates a change to the learner from the noise of a whole training run. `--runs K` times a learner
of K runs stacked (per run: the round over K); `--replay` takes several replay sizes, comma-separated, timed
interleaved on the same learner, so that what the minibatch gather costs over a larger replay is told apart from
the host's drift. With --profile it also prints, per algorithm, torch.profiler's table of 20 rounds by operator and
input shape: where a round's time goes.
"""

from __future__ import annotations

import argparse
import time

import torch
from torch.profiler import ProfilerActivity, profile

from agents.learner import Hyperparameters, Learner
from agents.replay import Batch, ReplayBuffer
from arena.scenarios import get


def stacked(scenario: str, algo: str, runs: int = 1, rows: int = 50_000, hp: Hyperparameters | None = None,
            device: str = "cpu") -> tuple[Learner, ReplayBuffer, list[torch.Generator]]:
    """A learner of `runs` runs of `algo`, a replay of `rows` random transitions a run, and each run's update
    generator."""
    spec, hp = get(scenario), hp or Hyperparameters()
    learner = Learner(spec, [dict.fromkeys(spec.agents, algo)] * runs, [hp] * runs,
                      [torch.Generator().manual_seed(run) for run in range(runs)], device=device)
    # the update generators live on the device the minibatch indices and noise are drawn on
    return learner, random_replay(learner, runs, rows, device), [torch.Generator(device=device).manual_seed(2 + run)
                                                                 for run in range(runs)]


def random_replay(learner: Learner, runs: int, rows: int, device: str = "cpu") -> ReplayBuffer:
    """A replay of `rows` transitions a run, drawn at random and filled in chunks (a million rows of four runs is
    2.4 GB)."""
    spec, g = learner.spec, torch.Generator().manual_seed(1)
    replay = ReplayBuffer(rows, spec.num_agents, learner.max_obs, spec.act_dim, device=device, runs=runs)
    for start in range(0, rows, 50_000):
        n = min(50_000, rows - start)
        replay.add(Batch(torch.randn(runs, n, spec.num_agents, learner.max_obs, generator=g).to(device),
                         torch.rand(runs, n, spec.num_agents, spec.act_dim, generator=g).to(device),
                         torch.randn(runs, n, spec.num_agents, generator=g).to(device),
                         torch.randn(runs, n, spec.num_agents, learner.max_obs, generator=g).to(device)))
    return replay


def milliseconds_per_round(learner: Learner, replays: list[ReplayBuffer], generators: list[torch.Generator],
                           rounds: int, repeats: int = 3) -> list[float]:
    """Per replay, the fastest of `repeats` timings of `rounds` rounds, the replays taken in turn each repeat; in
    milliseconds a run."""
    for _ in range(max(1, rounds // 5)):  # warm-up
        learner.update(replays[0], generators)
    best = [float("inf")] * len(replays)
    for _ in range(repeats):
        for i, replay in enumerate(replays):
            start = time.perf_counter()
            for _ in range(rounds):
                learner.update(replay, generators)
            best[i] = min(best[i], (time.perf_counter() - start) / rounds)
    return [seconds * 1e3 / learner.runs for seconds in best]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="predator-prey")
    parser.add_argument("--algos", default="maddpg,m3ddpg,ddpg")
    parser.add_argument("--runs", type=int, default=1, help="K runs stacked in one learner")
    parser.add_argument("--replay", default="50000", help="replay sizes (rows a run), comma-separated")
    parser.add_argument("--rounds", type=int, default=100)
    parser.add_argument("--profile", action="store_true", help="also profile 20 rounds by operator and shape")
    args = parser.parse_args()
    sizes = [int(size) for size in args.replay.split(",")]
    print(f"# {args.env}, torch {torch.__version__}, {torch.get_num_threads()} threads, batch 1024, "
          f"K={args.runs}")
    for algo in args.algos.split(","):
        learner, first, generators = stacked(args.env, algo, args.runs, sizes[0])
        replays = [first] + [random_replay(learner, args.runs, size) for size in sizes[1:]]
        timings = milliseconds_per_round(learner, replays, generators, args.rounds)
        for size, milliseconds in zip(sizes, timings, strict=True):
            print(f"{algo}: {milliseconds:.2f} ms per update round and run, replay of {size} rows", flush=True)
        if args.profile:
            with profile(activities=[ProfilerActivity.CPU], record_shapes=True) as profiled:
                for _ in range(20):
                    learner.update(first, generators)
            print(profiled.key_averages(group_by_input_shape=True).table(
                sort_by="self_cpu_time_total", row_limit=20, max_name_column_width=24, max_shapes_column_width=70))


if __name__ == "__main__":
    main()
