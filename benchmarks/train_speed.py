"""Training speed: the paper's whole budget next to this machine's matmul rate and the budget's FLOP count.

    python benchmarks/train_speed.py [--env predator-prey] [--algos maddpg,m3ddpg] [--episodes 60000]
                                     [--num-envs 100] [--compile]

Prints the sustained float32 matmul rate (a 2048^3 product), the FLOPs of one update round and of one acting
step (counted by torch's FlopCounterMode), the budget's total FLOPs and the floor they imply at that rate, then
trains each algorithm for the budget and reports wall time, env-steps/s and update rounds/s. The issue's goal:
within 2x of the floor, and M3DDPG within 1.5x of MADDPG. With --compile the wall time includes torch.compile's
one-off compilation (10-30 s when its on-disk cache is cold, a few seconds when warm).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

import torch
from torch.utils.flop_counter import FlopCounterMode

from agents.learner import Hyperparameters, Learner
from agents.replay import Batch, ReplayBuffer
from agents.training import TrainConfig, train
from arena.envs import MAX_CYCLES
from arena.scenarios import get


def matmul_rate(size: int = 2048, repeats: int = 20) -> float:
    a, b = torch.randn(size, size), torch.randn(size, size)
    for _ in range(3):
        a @ b
    start = time.perf_counter()
    for _ in range(repeats):
        a @ b
    return 2 * size**3 * repeats / (time.perf_counter() - start)


def flops_per_round_and_step(scenario: str, algo: str, hp: Hyperparameters, num_envs: int) -> tuple[int, int]:
    spec = get(scenario)
    learner = Learner(spec, dict.fromkeys(spec.agents, algo), hp, torch.Generator().manual_seed(0))
    n = 4 * hp.batch_size
    replay = ReplayBuffer(n, spec.num_agents, learner.max_obs, spec.act_dim)
    replay.add(Batch(torch.randn(n, spec.num_agents, learner.max_obs), torch.rand(n, spec.num_agents, spec.act_dim),
                     torch.randn(n, spec.num_agents), torch.randn(n, spec.num_agents, learner.max_obs)))
    with FlopCounterMode(display=False) as update_counter:
        learner.update(replay, torch.Generator().manual_seed(0))
    with FlopCounterMode(display=False) as act_counter, torch.no_grad():
        learner.act(torch.randn(num_envs, spec.num_agents, learner.max_obs), torch.Generator())
    return update_counter.get_total_flops(), act_counter.get_total_flops()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="predator-prey")
    parser.add_argument("--algos", default="maddpg,m3ddpg")
    parser.add_argument("--episodes", type=int, default=60_000)
    parser.add_argument("--num-envs", type=int, default=100)
    parser.add_argument("--compile", action="store_true", help="train with torch.compile (arena train --compile)")
    args = parser.parse_args()
    hp = Hyperparameters()
    rate = matmul_rate()
    print(f"# {os.cpu_count()} cores, torch {torch.__version__}, {torch.get_num_threads()} threads, "
          f"{args.num_envs} parallel worlds, {'compiled' if args.compile else 'eager'}")
    print(f"matmul rate (2048^3 float32): {rate / 1e9:.1f} GFLOP/s")
    transitions = args.episodes * MAX_CYCLES
    times = {}
    for algo in args.algos.split(","):
        per_round, per_step = flops_per_round_and_step(args.env, algo, hp, args.num_envs)
        config = TrainConfig(args.env, normal_algo=algo, adversary_algo=algo, episodes=args.episodes,
                             num_envs=args.num_envs, log_every=args.episodes, save_every=args.episodes,
                             compile=args.compile)
        with tempfile.TemporaryDirectory() as out:
            start = time.perf_counter()
            path = train(config, os.path.join(out, "run"))
            seconds = time.perf_counter() - start
            rounds = json.loads((path / "meta.json").read_text())["training"]["update_rounds"]
        times[algo] = seconds
        total = per_round * rounds + per_step * transitions // args.num_envs
        floor = total / rate
        print(f"{algo}: {rounds} update rounds x {per_round / 1e9:.3f} GFLOP + acting {per_step / 1e6:.2f} MFLOP "
              f"per step = {total / 1e12:.2f} TFLOP; floor {floor:.0f} s; measured {seconds:.0f} s "
              f"({seconds / floor:.2f}x floor); {transitions / seconds:,.0f} env-steps/s, "
              f"{rounds / seconds:.1f} update rounds/s", flush=True)
    if "maddpg" in times and "m3ddpg" in times:
        print(f"m3ddpg / maddpg wall time: {times['m3ddpg'] / times['maddpg']:.2f}")


if __name__ == "__main__":
    main()
