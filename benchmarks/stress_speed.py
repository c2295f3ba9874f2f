"""The cost of a stress sweep in cross-play cells: one team pair over a threat's 5 suite strengths, against one
cross-play cell of the same pair.

    python benchmarks/stress_speed.py [--envs keep-away] [--threats all] [--configs 2500] [--repeats 3]

A sweep is what `arena stress` computes for a pair: the cross-play cell (strength 0) and one evaluation per
other strength, each under the threat (a fault or traitor variant: its first agent; a traitor's training is not
timed, it is a disruptor run). Times are the best of `--repeats` rounds after a warm-up, each round timing the
cell and then every strength once, so that the machine's drift reaches the cell and the sweep alike; on the
zoo's seed-0 MADDPG normal team against its seed-0 M3DDPG adversary. The issue's goal: at most 5 cells for the
noise, fault and shift threats, at most 30 for the gradient attack.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from dataclasses import replace

import torch

from agents.teams import Team
from arena.configs import SET_SIZE
from arena.scenarios import parse_list
from tournaments import stress  # noqa: F401  (registers every built-in threat, the traitor's too)
from tournaments.evaluation import EvaluationSettings, evaluate
from tournaments.population import load_population
from tournaments.scheduling import Execution
from tournaments.threats import THREATS, Threat, ThreatError, make_threat

TINY_TRAITOR = {"episodes": 100, "eval_every": 100, "configs": 64}


def timed(env: str, teams: tuple[Team, Team], settings: EvaluationSettings, cases: list[list[Threat]],
          repeats: int) -> list[float]:
    """Seconds of one evaluation of the pair under each case's threats: the best of `repeats` interleaved rounds
    after a warm-up."""
    best = [float("inf")] * len(cases)
    for round_ in range(repeats + 1):
        for index, threats in enumerate(cases):
            start = time.perf_counter()
            evaluate(env, *teams, settings, threats=threats)
            if round_:  # the first round warms up
                best[index] = min(best[index], time.perf_counter() - start)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", default="keep-away")
    parser.add_argument("--threats", default="all", help="comma-separated threat names, or all")
    parser.add_argument("--configs", type=int, default=SET_SIZE)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    names = list(THREATS) if args.threats == "all" else args.threats.split(",")
    settings = EvaluationSettings(count=args.configs)
    members = load_population(["zoo"])
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads; {args.configs} configurations; best of {args.repeats}")
    print(f"{'scenario':22} {'threat':18} {'cell s':>8} {'sweep s':>8} {'cells':>6}")
    for env in parse_list(args.envs):
        normal = next(m for m in members if m.label == f"zoo/{env}/maddpg/seed-0")
        adversary = next(m for m in members if m.label == f"zoo/{env}/m3ddpg/seed-0")
        teams = normal.team("normal"), adversary.team("adversary")
        for name in names:
            params = TINY_TRAITOR if name == "traitor" else {}
            try:
                threat = make_threat(name, THREATS[name].suite[-1], **params)
                threat.check(normal.checkpoint.spec)
            except ThreatError as error:
                print(f"{env:22} {name:18} skipped: {error}")
                continue
            variant = threat.variants(normal.checkpoint.spec)[0]
            bound = variant.prepare([normal], settings, Execution(jobs=1))[normal.sha256]
            cell, *perturbed = timed(env, teams, settings,
                                     [[], *([replace(bound, strength=s)] for s in THREATS[name].suite[1:])],
                                     args.repeats)
            sweep = cell + sum(perturbed)
            print(f"{env:22} {name:18} {cell:8.3f} {sweep:8.3f} {sweep / cell:6.2f}", flush=True)


if __name__ == "__main__":
    main()
