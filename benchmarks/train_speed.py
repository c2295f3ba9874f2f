"""Training speed: K runs trained as one batch, per-run wall time against the per-run FLOP floor.

    python benchmarks/train_speed.py [--env predator-prey] [--algos maddpg,m3ddpg] [--runs 1,2,4,8]
                                     [--episodes 60000] [--num-envs 100] [--jobs 1] [--device cpu]
                                     [--compile]

Counts the FLOPs of one run's update round and acting step (torch's FlopCounterMode). Then, for each algorithm
and each K, measures the sustained float32 matmul rate in this process (a 2048^3 product on CPU, 8192^3 on a
GPU) and trains seeds 0..K-1 as one batch (`agents.training.train_runs`) for `--episodes` and prints the
per-run wall time (batch wall time / K), the per-run floor (that run's FLOPs at the matmul rate) and their
ratio; a fraction of the paper's 60,000 episodes is also projected to the whole budget by FLOPs. With
`--jobs J`, J such batches train at once in processes of their own (as `arena zoo train --jobs J --batch K`
does), each with its share of the cores, and the per-run time is the wall time over J * K.

With one process, each K's line then says where a run's time went: the time inside its update rounds (the rest is
acting, stepping the worlds and the replay), and the share of a round its matrix products take, replayed alone at
their shapes and layouts on a K-run learner: what the rounds would cost if every pass but the products were free.
On a GPU it also prints the GPU's mean utilisation while training (nvidia-smi, sampled every 0.2 s). The last line is
`per-run ratio to floor: X at K=N` for the best K of the first algorithm. With --compile the wall time includes
torch.compile's one-off compilation, and so do its rounds; the products' share is measured on eager rounds.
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
from typing import Any

import torch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils.flop_counter import FlopCounterMode
from update_round import stacked  # this folder's round benchmark: its learner and replay

from agents.learner import Hyperparameters, Learner
from agents.replay import ReplayBuffer
from agents.rollout import update_rounds_due
from agents.training import TrainConfig, train_runs, train_seeds
from arena.envs import MAX_CYCLES
from arena.scenarios import get

BUDGET = 60_000  # the paper's episodes


def matmul_rate(device: str, repeats: int = 20) -> float:
    size = 8192 if device.startswith("cuda") else 2048
    a, b = torch.randn(size, size, device=device), torch.randn(size, size, device=device)
    for _ in range(3):
        a @ b
    synchronize(device)
    start = time.perf_counter()
    for _ in range(repeats):
        a @ b
    synchronize(device)
    return 2 * size**3 * repeats / (time.perf_counter() - start)


# a replay as full as a twelfth of the budget leaves it: rounds over 150,000 to 1,000,000 rows a run cost within 3%
# of each other, over a cache-resident 4096 rows 1-11% less (`update_round.py --runs 4 --replay
# 4096,150000,375000,1000000`, two runs and a scratch one before it, on the 2-core AMD EPYC)
REPLAY_ROWS = 150_000


PRODUCTS = {torch.ops.aten.bmm.default, torch.ops.aten.baddbmm.default, torch.ops.aten.mm.default,
            torch.ops.aten.addmm.default}


class Products(TorchDispatchMode):
    """Records the matrix products a block calls: the op, and each argument's shape and strides (or value)."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[tuple[object, list[object]]] = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):  # type: ignore[no-untyped-def]
        if func in PRODUCTS:
            self.calls.append((func, [(a.shape, a.stride()) if isinstance(a, torch.Tensor) else a for a in args]))
        return func(*args, **(kwargs or {}))


def products_share(learner: Learner, replay: ReplayBuffer, generators: list[torch.Generator],
                   rounds: int = 10, repeats: int = 5) -> float:
    """The share of a K-run learner's update round its matrix products take when replayed alone at their shapes
    and layouts: each timed `repeats` times, interleaved, and the fastest of each taken (this host's speed
    drifts by tens of percent over minutes, so only a ratio of timings taken together is kept)."""
    for _ in range(3):
        learner.update(replay, generators)
    with Products() as recorded:
        learner.update(replay, generators)
    calls = [(func, [random_strided(a[0], a[1], learner.device) if isinstance(a, tuple) else a for a in arguments])
             for func, arguments in recorded.calls]

    def products() -> None:
        for func, arguments in calls:
            func(*arguments)

    best = {"round": float("inf"), "products": float("inf")}
    for _ in range(repeats):
        for name, block in (("round", lambda: learner.update(replay, generators)), ("products", products)):
            synchronize(str(learner.device))
            start = time.perf_counter()
            for _ in range(rounds):
                block()
            synchronize(str(learner.device))
            best[name] = min(best[name], time.perf_counter() - start)
    return best["products"] / best["round"]


class RoundClock:
    """The seconds spent in `Learner.update` while the block trains, in this process."""

    def __init__(self, device: str) -> None:
        self.device, self.seconds = device, 0.0

    def __enter__(self) -> RoundClock:
        self.original = Learner.update
        clock = self

        def timed(learner: Learner, *args: Any, **kwargs: Any) -> Any:
            synchronize(clock.device)
            start = time.perf_counter()
            result = clock.original(learner, *args, **kwargs)
            synchronize(clock.device)
            clock.seconds += time.perf_counter() - start
            return result

        Learner.update = timed  # type: ignore[method-assign,assignment]
        return self

    def __exit__(self, *exc: object) -> None:
        Learner.update = self.original  # type: ignore[method-assign]


def random_strided(shape: torch.Size, stride: tuple[int, ...], device: torch.device) -> torch.Tensor:
    """A tensor of that layout (views, transposes and broadcasts alike) over normally distributed memory."""
    tensor = torch.empty_strided(shape, stride, device=device)
    storage = tensor.untyped_storage().nbytes() // tensor.element_size()
    tensor.as_strided((storage,), (1,)).normal_()
    return tensor


def synchronize(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def flops_per_round_and_step(scenario: str, algo: str, hp: Hyperparameters, num_envs: int) -> tuple[int, int]:
    """One lone run's update round and acting step."""
    spec = get(scenario)
    learner, replay, generators = stacked(scenario, algo, 1, 4 * hp.batch_size, hp)
    with FlopCounterMode(display=False) as update_counter:
        learner.update(replay, generators)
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
    parser.add_argument("--jobs", type=int, default=1, help="J processes, each training a batch of K runs")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--compile", action="store_true", help="train with torch.compile (arena train --compile)")
    args = parser.parse_args()
    hp = Hyperparameters()
    print(f"# {os.cpu_count()} cores, torch {torch.__version__}, {torch.get_num_threads()} threads, {args.device}, "
          f"{args.num_envs} worlds per run, {args.episodes} episodes per run, {args.jobs} process(es), "
          f"{'compiled' if args.compile else 'eager'}")
    rounds, steps = rounds_and_steps(args.episodes, args.num_envs, hp)
    full_rounds, full_steps = rounds_and_steps(BUDGET, args.num_envs, hp)
    best: dict[str, tuple[float, int]] = {}
    for algo in args.algos.split(","):
        per_round, per_step = flops_per_round_and_step(args.env, algo, hp, args.num_envs)
        flops = per_round * rounds + per_step * steps
        scale = (per_round * full_rounds + per_step * full_steps) / flops
        print(f"{algo}: {rounds} update rounds x {per_round / 1e9:.3f} GFLOP + {steps} steps x "
              f"{per_step / 1e6:.2f} MFLOP per run ({flops / 1e9:.0f} GFLOP)")
        for k in (int(value) for value in args.runs.split(",")):
            config = TrainConfig(args.env, normal_algo=algo, adversary_algo=algo, episodes=args.episodes,
                                 num_envs=args.num_envs, log_every=args.episodes, save_every=args.episodes,
                                 device=args.device, compile=args.compile)
            runs = k * args.jobs
            # this host's matmul rate drifts by tens of percent over minutes: each K's floor is taken at the rate
            # measured just before it trains
            rate = matmul_rate(args.device)
            floor = flops / rate
            with tempfile.TemporaryDirectory() as out, Utilisation() as gpu, RoundClock(args.device) as clock:
                start = time.perf_counter()
                if args.jobs == 1:
                    train_runs([replace(config, seed=seed) for seed in range(k)],
                               [Path(out) / f"seed-{seed}" for seed in range(k)])
                else:
                    list(train_seeds(config, range(runs), out, jobs=args.jobs, batch=k))
                seconds = (time.perf_counter() - start) / runs
            ratio = seconds / floor
            if algo not in best or ratio < best[algo][0]:
                best[algo] = (ratio, k)
            budget = f"; {seconds * scale:.0f} s projected for {BUDGET} episodes" if args.episodes != BUDGET else ""
            utilisation = f"; GPU {gpu.mean:.0f}% busy" if args.device.startswith("cuda") and gpu.mean else ""
            print(f"  K={k}: {seconds:.2f} s per run, floor {floor:.1f} s at {rate / 1e9:.1f} GFLOP/s ({ratio:.2f}x)"
                  f"{budget}{utilisation}", flush=True)
            if args.jobs == 1:  # the rounds are timed in this process only
                in_rounds, rounds_floor = clock.seconds / k, per_round * rounds / rate
                share = products_share(*stacked(args.env, algo, k, REPLAY_ROWS, hp, args.device))
                print(f"    update rounds {in_rounds:.2f} s ({in_rounds / rounds_floor:.2f}x their floor), of which "
                      f"matrix products about {share * in_rounds:.2f} s ({share * in_rounds / rounds_floor:.2f}x; "
                      f"{share:.0%} of a round, timed alone); acting, stepping and the replay "
                      f"{seconds - in_rounds:.2f} s", flush=True)
    first = args.algos.split(",")[0]
    print(f"per-run ratio to floor: {best[first][0]:.2f} at K={best[first][1]}")


if __name__ == "__main__":
    main()
