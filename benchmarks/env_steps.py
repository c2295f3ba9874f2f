"""Env-steps per second of the batched engine next to mpe2's single env, measured in one run.

    python benchmarks/env_steps.py [--seconds 2] [--batches 1,100,2500,25000] [--dtype float32] [--envs engine]
                                   [--eager-only]

`--envs` takes scenario names, `all` (the paper's four) or `engine` (every scenario the engine runs, the default).
Episodes are full 25-step episodes from fresh draws with random actions in [0, 1], one Box per agent of its own
width; compilation and warm-up are excluded. The issue's goal: at B = 2500, float32, at least 300x mpe2 on every
scenario and 2M env-steps/s.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
import torch

from arena.configs.reference import mpe2_env
from arena.envs import MAX_CYCLES, make
from arena.scenarios import ENGINE_NAMES, get, parse_list


def mpe2_steps_per_second(name: str, seconds: float, wrappers: bool) -> float:
    """mpe2's single env: through its PettingZoo ParallelEnv as users call it (wrappers=True), or its bare
    world step (actions set, physics, rewards, observations) without the PettingZoo wrappers."""
    env = mpe2_env(name)
    raw = env.unwrapped
    agents = env.possible_agents
    rng = np.random.default_rng(0)
    actions = [[rng.uniform(0, 1, env.action_space(a).shape).astype(np.float32) for a in agents]
               for _ in range(MAX_CYCLES)]
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        env.reset()
        for t in range(MAX_CYCLES):
            if wrappers:
                env.step(dict(zip(agents, actions[t], strict=True)))
            else:
                raw.current_actions = actions[t]
                raw._execute_world_step()
                [raw.observe(a) for a in agents]
        steps += MAX_CYCLES
    return steps / (time.perf_counter() - start)


def engine_steps_per_second(name: str, batch: int, dtype: torch.dtype, compile: bool, seconds: float) -> float:
    spec = get(name)
    env = make(name, batch, dtype=dtype, seed=0, compile=compile)
    actions = {agent: torch.rand(MAX_CYCLES, batch, width, dtype=dtype)
               for agent, width in zip(spec.agents, spec.act_dims, strict=True)}

    def episode() -> None:
        env.reset()
        for t in range(MAX_CYCLES):
            env.step({agent: action[t] for agent, action in actions.items()})

    episode()  # compilation and warm-up
    episodes, start = 0, time.perf_counter()
    while episodes < 2 or time.perf_counter() - start < seconds:
        episode()
        episodes += 1
    return episodes * MAX_CYCLES * batch / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=2.0, help="time per measurement")
    parser.add_argument("--batches", default="1,100,2500,25000", help="comma-separated batch sizes")
    parser.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    parser.add_argument("--envs", default="engine")
    parser.add_argument("--eager-only", action="store_true", help="skip the compiled step (and its compilation)")
    args = parser.parse_args()
    dtype = getattr(torch, args.dtype)
    batches = [int(b) for b in args.batches.split(",")]
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads, {args.dtype}")
    print("# mpe2: its ParallelEnv / its bare world step (no PettingZoo wrappers); 'x mpe2' divides the faster")
    print("# arena engine configuration by the faster mpe2 figure")
    print(f"{'scenario':26} {'mpe2 env':>9} {'mpe2 core':>9} {'B':>6} {'eager':>12} {'compiled':>12} {'x mpe2':>8}")
    for name in ENGINE_NAMES if args.envs == "engine" else parse_list(args.envs):
        wrapped = mpe2_steps_per_second(name, args.seconds, wrappers=True)
        core = mpe2_steps_per_second(name, args.seconds, wrappers=False)
        for batch in batches:
            eager = engine_steps_per_second(name, batch, dtype, False, args.seconds)
            compiled = float("nan") if args.eager_only else engine_steps_per_second(name, batch, dtype, True,
                                                                                     args.seconds)
            ratio = max(eager, 0.0 if args.eager_only else compiled) / max(wrapped, core)
            print(f"{name:26} {wrapped:9.0f} {core:9.0f} {batch:6d} {eager:12.0f} {compiled:12.0f} {ratio:8.0f}",
                  flush=True)


if __name__ == "__main__":
    main()
