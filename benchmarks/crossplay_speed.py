"""Seconds per cross-play cell: the batched evaluator next to the same evaluation done the obvious way on mpe2,
both measured in one run.

    python benchmarks/crossplay_speed.py [--envs all] [--repeats 5] [--reference-configs 250]

A cell is one normal team against one adversary team on all 2500 fixed configurations x 25 steps with sampled
(Gumbel-softmax) actions, both teams' policies evaluated at every step; the teams are the normal side of one
untrained checkpoint and the adversary side of another (speed does not depend on the weights). The batched
evaluator (`tournaments.evaluation.evaluate`, float32) is timed as the best of `--repeats` runs after a warm-up;
the reference (`tournaments.reference.reference_evaluate`: mpe2's PettingZoo ParallelEnv, one configuration
and one batch-of-one policy call at a time, float32 policies on mpe2's float32 observations) is timed once on
the first `--reference-configs` configurations and extrapolated linearly to 2500 (its cost per configuration
is constant); `--reference-configs 2500` times it whole. The two are also compared on those configurations.
The issue's goal: at least 100x the reference and under 0.3 s per cell on 2 CPU cores.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from agents.training import untrained_checkpoint
from arena.configs import SET_SIZE
from arena.envs import MAX_CYCLES
from arena.scenarios import parse_list
from tournaments.evaluation import EvaluationSettings, evaluate
from tournaments.population import Member, load_population
from tournaments.reference import reference_evaluate


def time_evaluate(name: str, normal: Member, adversary: Member, repeats: int) -> float:
    teams = normal.team("normal"), adversary.team("adversary")
    settings = EvaluationSettings(count=SET_SIZE, dtype="float32")
    evaluate(name, *teams, settings)  # warm-up: allocations, first-call overheads
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        evaluate(name, *teams, settings)
        best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", default="all")
    parser.add_argument("--repeats", type=int, default=5, help="the batched evaluator's time is the best of these")
    parser.add_argument("--reference-configs", type=int, default=250,
                        help="configurations the reference is timed on, extrapolated to 2500 (2500: no extrapolation)")
    args = parser.parse_args()
    if not 1 <= args.reference_configs <= SET_SIZE:
        parser.error(f"--reference-configs must be between 1 and {SET_SIZE}")
    steps = SET_SIZE * MAX_CYCLES
    extrapolated = args.reference_configs < SET_SIZE
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads")
    print(f"# one cell: {SET_SIZE} configurations x {MAX_CYCLES} steps, sampled actions, float32; batched: best of "
          f"{args.repeats} after a warm-up; reference: "
          + (f"timed on {args.reference_configs} configurations and EXTRAPOLATED linearly to {SET_SIZE}"
             if extrapolated else f"timed on all {SET_SIZE} configurations"))
    print(f"{'scenario':22} {'batched s':>10} {'steps/s':>12} {'reference s':>12} {'steps/s':>9} {'speed-up':>9} "
          f"{'max |diff|':>11}")
    with tempfile.TemporaryDirectory() as folder:
        for name in parse_list(args.envs):
            normal, adversary = load_population([untrained_checkpoint(Path(folder) / f"{name}-1", name, seed=1),
                                                 untrained_checkpoint(Path(folder) / f"{name}-2", name, seed=2)])
            batched = time_evaluate(name, normal, adversary, args.repeats)
            teams = normal.team("normal"), adversary.team("adversary")
            start = time.perf_counter()
            slow = reference_evaluate(name, *teams, args.reference_configs, dtype="float32")
            reference = (time.perf_counter() - start) * SET_SIZE / args.reference_configs
            fast = evaluate(name, *teams, EvaluationSettings(count=args.reference_configs))
            difference = max(np.abs(fast.normal - slow.normal).max(), np.abs(fast.adversary - slow.adversary).max())
            mark = "*" if extrapolated else ""
            print(f"{name:22} {batched:10.3f} {steps / batched:12,.0f} {reference:11.1f}{mark:1} "
                  f"{steps / reference:9,.0f} {reference / batched:8.0f}x {difference:11.1e}", flush=True)
    if extrapolated:
        print(f"* extrapolated from {args.reference_configs} configurations")


if __name__ == "__main__":
    main()
