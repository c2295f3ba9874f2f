"""The cost of a stress sweep in cross-play cells: one team pair over a threat's 5 suite strengths, against one
cross-play cell of the same pair.

    python benchmarks/stress_speed.py [--envs keep-away] [--threats all] [--configs 2500] [--repeats 3]

A sweep is what `arena stress` computes for a pair: the cross-play cell (strength 0) and one evaluation per
other strength, each under the threat (a fault or traitor variant: its first agent; a traitor's training is not
timed, it is a disruptor run); on the zoo's seed-0 MADDPG normal team against its seed-0 M3DDPG adversary. Each of
`--repeats` rounds after a warm-up times the cell and then every strength once, and gives the sweep in that
round's cells, so the machine's drift reaches the cell and the sweep alike; printed: the median over rounds and
the range. "beyond" is the sweep less its strength-0 cell: what a stress run adds to a cross-play (or to the
other threats of `--threat all`) whose cells it shares (`tournaments.stress`). The issue's goal: at most 5 cells
for the noise, fault and shift threats, at most 30 for the gradient attack.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from dataclasses import replace
from typing import Any

import numpy as np
import torch

from agents.teams import Team
from arena.configs import SET_SIZE, load
from arena.envs import make
from arena.scenarios import parse_list
from tournaments import stress  # noqa: F401  (registers every built-in threat, the traitor's too)
from tournaments.evaluation import EvaluationSettings, evaluate
from tournaments.population import load_population
from tournaments.scheduling import Execution
from tournaments.threats import THREATS, Threat, ThreatError, make_threat

TINY_TRAITOR = {"episodes": 100, "eval_every": 100, "configs": 64}


def timed(env: str, teams: tuple[Team, Team], settings: EvaluationSettings, cases: list[list[Threat]],
          repeats: int) -> np.ndarray:
    """Seconds of one evaluation of the pair under each case's threats, (repeats, cases): one row per round, after
    a warm-up round."""
    seconds = np.zeros((repeats, len(cases)))
    for round_ in range(repeats + 1):
        for index, threats in enumerate(cases):
            start = time.perf_counter()
            evaluate(env, *teams, settings, threats=threats)
            if round_:  # the first round warms up
                seconds[round_ - 1, index] = time.perf_counter() - start
    return seconds


def setup_seconds(env: str, count: int, repeats: int) -> float:
    """The median seconds of what an evaluation does before its first step: the worlds made and reset."""
    configs = load(env)[:count]
    seconds = []
    for _ in range(repeats):
        start = time.perf_counter()
        make(env, count).reset(configs)
        seconds.append(time.perf_counter() - start)
    return float(np.median(seconds))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", default="keep-away")
    parser.add_argument("--threats", default="all", help="comma-separated threat names, or all")
    parser.add_argument("--configs", type=int, default=SET_SIZE)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    names = list(THREATS) if args.threats == "all" else args.threats.split(",")
    settings = EvaluationSettings(count=args.configs)
    members = load_population(["zoo"])
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads; {args.configs} configurations; {args.repeats} rounds")
    print(f"{'scenario':22} {'threat':18} {'cell s':>7} {'sweep, cells [range]':>22} {'beyond':>7}")
    for env in parse_list(args.envs):
        normal = next(m for m in members if m.label == f"zoo/{env}/maddpg/seed-0")
        adversary = next(m for m in members if m.label == f"zoo/{env}/m3ddpg/seed-0")
        teams = normal.team("normal"), adversary.team("adversary")
        setup = setup_seconds(env, args.configs, args.repeats)
        print(f"# {env}: building and resetting the worlds takes {setup:.4f} s of each evaluation, the only work "
              "strengths could share", flush=True)
        for name in names:
            params: dict[str, Any] = TINY_TRAITOR if name == "traitor" else {}
            try:
                threat = make_threat(name, THREATS[name].suite[-1], **params)
                threat.check(normal.checkpoint.spec)
            except ThreatError as error:
                print(f"{env:22} {name:18} skipped: {error}")
                continue
            variant = threat.variants(normal.checkpoint.spec)[0]
            bound = variant.prepare([normal], settings, Execution(jobs=1))[normal.sha256]
            seconds = timed(env, teams, settings,
                            [[], *([replace(bound, strength=s)] for s in THREATS[name].suite[1:])], args.repeats)
            cells = seconds.sum(1) / seconds[:, 0]  # each round's sweep in that round's cells
            print(f"{env:22} {name:18} {np.median(seconds[:, 0]):7.3f} {np.median(cells):8.2f} "
                  f"[{cells.min():.2f}, {cells.max():.2f}] {np.median(cells - 1):7.2f}", flush=True)


if __name__ == "__main__":
    main()
