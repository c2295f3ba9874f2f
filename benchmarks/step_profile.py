"""Where an eager step of the batched engine spends its time, per scenario (the figures behind the README's Speed
section: why a scenario's eager rate is what it is).

    python benchmarks/step_profile.py [--envs engine] [--batch 2500] [--steps 20] [--top 6] [--dtype float32]

For each scenario: the eager step's wall time (full episodes with random actions, as `env_steps.py` times them),
then, under torch's profiler, the ATen calls one step makes (those called from Python, not from inside another
ATen call), split into computing calls (kernels that pass over the data) and views and allocations, the time
inside them, and the costliest computing calls with their input shapes. The gap between the wall time and the
ATen time is Python and dispatch.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections import defaultdict

import torch
from torch.profiler import ProfilerActivity, profile

from arena.envs import MAX_CYCLES, make
from arena.scenarios import ENGINE_NAMES, get, parse_list

# ATen calls that move no data: views, shape changes and allocations
VIEWS = {"aten::" + name for name in (
    "view", "as_strided", "slice", "select", "permute", "unsqueeze", "squeeze", "expand", "t", "transpose", "alias",
    "empty", "empty_strided", "unbind", "split", "chunk", "narrow", "detach", "lift_fresh", "resolve_conj",
    "resolve_neg", "_unsafe_view", "reshape", "flatten", "numpy_T", "to")}


def step_time(name: str, batch: int, dtype: torch.dtype, seconds: float = 2.0) -> float:
    """Seconds per eager step, over whole episodes with random Box actions."""
    spec = get(name)
    env = make(name, batch, dtype=dtype, seed=0)
    actions = {agent: torch.rand(MAX_CYCLES, batch, width, dtype=dtype)
               for agent, width in zip(spec.agents, spec.act_dims, strict=True)}
    episodes, start = -1, 0.0  # the first episode warms up
    while episodes < 2 or time.perf_counter() - start < seconds:
        if episodes == 0:
            start = time.perf_counter()
        env.reset()
        for t in range(MAX_CYCLES):
            env.step({agent: action[t] for agent, action in actions.items()})
        episodes += 1
    return (time.perf_counter() - start) / (episodes * MAX_CYCLES)


def profiled_steps(name: str, batch: int, dtype: torch.dtype, steps: int) -> list:
    """The top-level ATen events of `steps` eager steps."""
    spec = get(name)
    env = make(name, batch, dtype=dtype, seed=0)
    actions = [{agent: torch.rand(batch, width, dtype=dtype) for agent, width in zip(spec.agents, spec.act_dims,
                                                                                    strict=True)}
               for _ in range(steps)]
    env.reset()
    env.step(actions[0])
    env.reset()
    with profile(activities=[ProfilerActivity.CPU], record_shapes=True) as profiler:
        for action in actions:
            env.step(action)
    return [event for event in profiler.events() if event.name.startswith("aten::")
            and (event.cpu_parent is None or not event.cpu_parent.name.startswith("aten::"))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", default="engine", help="scenario names, 'all' (the paper's four) or 'engine'")
    parser.add_argument("--batch", type=int, default=2500)
    parser.add_argument("--steps", type=int, default=20, help="steps under the profiler (fewer than 25)")
    parser.add_argument("--top", type=int, default=6, help="costliest computing calls to list")
    parser.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    args = parser.parse_args()
    if not 0 < args.steps < MAX_CYCLES:
        parser.error(f"--steps must be 1-{MAX_CYCLES - 1}")
    dtype = getattr(torch, args.dtype)
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads, {args.dtype}, B = {args.batch}")
    for name in ENGINE_NAMES if args.envs == "engine" else parse_list(args.envs):
        wall = step_time(name, args.batch, dtype)
        events = profiled_steps(name, args.batch, dtype, args.steps)
        computing = [event for event in events if event.name not in VIEWS]
        per_step = args.steps
        calls, computing_calls = len(events) / per_step, len(computing) / per_step
        aten = sum(event.cpu_time_total for event in events) / per_step
        kernels = sum(event.cpu_time_total for event in computing) / per_step
        print(f"{name}: {wall * 1e3:.2f} ms a step ({args.batch / wall / 1e6:.2f}M env-steps/s); per step "
              f"{calls:.0f} ATen calls taking {aten / 1e3:.2f} ms, of which {computing_calls:.0f} computing ones "
              f"{kernels / 1e3:.2f} ms (mean {kernels / computing_calls:.0f} us)")
        costs: dict[tuple[str, str], list[float]] = defaultdict(lambda: [0, 0.0])
        for event in computing:
            cost = costs[(event.name, str(event.input_shapes))]
            cost[0] += 1
            cost[1] += event.cpu_time_total
        for (op, shapes), (count, total) in sorted(costs.items(), key=lambda item: -item[1][1])[:args.top]:
            print(f"    {total / per_step:7.0f} us  {count / per_step:4.1f}x  {op:16} {shapes[:80]}")


if __name__ == "__main__":
    main()
