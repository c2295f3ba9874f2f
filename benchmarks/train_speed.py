"""Training speed: K runs trained as one batch, per-run wall time against the per-run FLOP floor.

    python benchmarks/train_speed.py [--env predator-prey] [--algos maddpg,m3ddpg] [--runs 1,2,4,8]
                                     [--episodes 60000] [--num-envs 100] [--device cpu] [--compile]

Measures the sustained float32 matmul rate in this process (a 2048^3 product on CPU, 8192^3 on a GPU) and the
FLOPs of one run's update round and acting step (counted by torch's FlopCounterMode). Then, for each algorithm
and each K, trains seeds 0..K-1 as one batch (`agents.training.train_runs`) for `--episodes` and prints the
per-run wall time (batch wall time / K), the per-run floor (that run's FLOPs at the matmul rate) and their
ratio; a fraction of the paper's 60,000 episodes is also projected to the whole budget by FLOPs. On a GPU it
also prints the GPU's mean utilisation while training (nvidia-smi, sampled every 0.2 s). The last line is
`per-run ratio to floor: X at K=N` for the best K of the first algorithm. With --compile the wall time includes
torch.compile's one-off compilation.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import tempfile
import threading
import time
from dataclasses import replace
from pathlib import Path

import torch
from torch.utils.flop_counter import FlopCounterMode

from agents.learner import Hyperparameters, Learner
from agents.replay import Batch, ReplayBuffer
from agents.rollout import update_rounds_due
from agents.training import TrainConfig, train_runs
from arena.envs import MAX_CYCLES
from arena.scenarios import get

BUDGET = 60_000  # the paper's episodes


def matmul_rate(device: str, repeats: int = 20) -> float:
    size = 8192 if device.startswith("cuda") else 2048
    a, b = torch.randn(size, size, device=device), torch.randn(size, size, device=device)
    for _ in range(3):
        a @ b
    torch.cuda.synchronize() if device.startswith("cuda") else None
    start = time.perf_counter()
    for _ in range(repeats):
        a @ b
    torch.cuda.synchronize() if device.startswith("cuda") else None
    return 2 * size**3 * repeats / (time.perf_counter() - start)


def flops_per_round_and_step(scenario: str, algo: str, hp: Hyperparameters, num_envs: int) -> tuple[int, int]:
    """One lone run's update round and acting step."""
    spec = get(scenario)
    learner = Learner(spec, dict.fromkeys(spec.agents, algo), hp, torch.Generator().manual_seed(0))
    n = 4 * hp.batch_size
    replay = ReplayBuffer(n, spec.num_agents, learner.max_obs, spec.act_dim)
    replay.add(Batch(torch.randn(n, spec.num_agents, learner.max_obs), torch.rand(n, spec.num_agents, spec.act_dim),
                     torch.randn(n, spec.num_agents), torch.randn(n, spec.num_agents, learner.max_obs)))
    with FlopCounterMode(display=False) as update_counter:
        learner.update(replay, torch.Generator().manual_seed(0))
    with FlopCounterMode(display=False) as act_counter, torch.no_grad():
        learner.act(torch.randn(1, num_envs, spec.num_agents, learner.max_obs), torch.Generator())
    return update_counter.get_total_flops(), act_counter.get_total_flops()


def rounds_and_steps(episodes: int, num_envs: int, hp: Hyperparameters) -> tuple[int, int]:
    """Update rounds and acting steps of a run of `episodes`, as `agents.rollout` schedules them."""
    rounds = steps = transitions = done = 0
    while done < episodes:
        batch = min(num_envs, episodes - done)
        for _ in range(MAX_CYCLES):
            rounds += update_rounds_due(transitions, transitions + batch, hp)
            transitions += batch
            steps += 1
        done += batch
    return rounds, steps


class Utilisation:
    """The GPU's mean utilisation (%) while the block runs, from nvidia-smi; None where it cannot be read."""

    def __enter__(self) -> Utilisation:
        self.samples: list[float] = []
        self.running = True
        self.thread = threading.Thread(target=self.sample, daemon=True)
        self.thread.start()
        return self

    def sample(self) -> None:
        while self.running:
            try:
                done = subprocess.run(["nvidia-smi", "--query-gpu=utilization.gpu", "--format=csv,noheader,nounits"],
                                      capture_output=True, text=True, timeout=5)
                self.samples.append(float(done.stdout.split()[0]))
            except (OSError, ValueError, IndexError, subprocess.SubprocessError):
                return
            time.sleep(0.2)

    def __exit__(self, *exc: object) -> None:
        self.running = False
        self.thread.join()

    @property
    def mean(self) -> float | None:
        return sum(self.samples) / len(self.samples) if self.samples else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="predator-prey")
    parser.add_argument("--algos", default="maddpg,m3ddpg")
    parser.add_argument("--runs", default="1,2,4,8", help="batch sizes K, comma-separated")
    parser.add_argument("--episodes", type=int, default=BUDGET)
    parser.add_argument("--num-envs", type=int, default=100)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--compile", action="store_true", help="train with torch.compile (arena train --compile)")
    args = parser.parse_args()
    hp = Hyperparameters()
    rate = matmul_rate(args.device)
    print(f"# {os.cpu_count()} cores, torch {torch.__version__}, {torch.get_num_threads()} threads, {args.device}, "
          f"{args.num_envs} worlds per run, {args.episodes} episodes per run, "
          f"{'compiled' if args.compile else 'eager'}")
    print(f"matmul rate: {rate / 1e9:.1f} GFLOP/s")
    rounds, steps = rounds_and_steps(args.episodes, args.num_envs, hp)
    full_rounds, full_steps = rounds_and_steps(BUDGET, args.num_envs, hp)
    best: dict[str, tuple[float, int]] = {}
    for algo in args.algos.split(","):
        per_round, per_step = flops_per_round_and_step(args.env, algo, hp, args.num_envs)
        floor = (per_round * rounds + per_step * steps) / rate
        scale = (per_round * full_rounds + per_step * full_steps) / (per_round * rounds + per_step * steps)
        print(f"{algo}: {rounds} update rounds x {per_round / 1e9:.3f} GFLOP + {steps} steps x "
              f"{per_step / 1e6:.2f} MFLOP per run; floor {floor:.1f} s per run")
        for k in (int(value) for value in args.runs.split(",")):
            config = TrainConfig(args.env, normal_algo=algo, adversary_algo=algo, episodes=args.episodes,
                                 num_envs=args.num_envs, log_every=args.episodes, save_every=args.episodes,
                                 device=args.device, compile=args.compile)
            with tempfile.TemporaryDirectory() as out, Utilisation() as gpu:
                start = time.perf_counter()
                train_runs([replace(config, seed=seed) for seed in range(k)],
                           [Path(out) / f"seed-{seed}" for seed in range(k)])
                seconds = (time.perf_counter() - start) / k
            ratio = seconds / floor
            if algo not in best or ratio < best[algo][0]:
                best[algo] = (ratio, k)
            budget = f"; {seconds * scale:.0f} s projected for {BUDGET} episodes" if args.episodes != BUDGET else ""
            utilisation = f"; GPU {gpu.mean:.0f}% busy" if args.device.startswith("cuda") and gpu.mean else ""
            print(f"  K={k}: {seconds:.2f} s per run ({ratio:.2f}x floor){budget}{utilisation}", flush=True)
    first = args.algos.split(",")[0]
    print(f"per-run ratio to floor: {best[first][0]:.2f} at K={best[first][1]}")


if __name__ == "__main__":
    main()
