"""Report speed at the scale of a 10-seed zoo: a synthetic cross-play of 30 x 30 checkpoints per scenario
(3 algorithms x 10 runs, each run a normal team and an adversary) x 4 scenarios x 2500 configurations, 9 million
episodes, reported by `arena report`'s library function.

    python benchmarks/report_speed.py [--runs 10] [--configs 2500]

Prints the time to write the episodes (Parquet), then the report's wall time and peak resident memory
(ru_maxrss) measured in a fresh process that only reads the run and reports it, as `arena report` does. The
issue's goal: at most 3 minutes and 4 GB on a 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from arena.files import write_parquet
from results.report import write_report

SCENARIOS = ("covert-communication", "keep-away", "physical-deception", "predator-prey")
ALGOS = ("maddpg", "m3ddpg", "ddpg")


def synthetic_run(folder: Path, runs: int, configs: int, seed: int = 0) -> int:
    """A cross-play run folder with crossed random effects per run, pair and configuration; returns rows."""
    rng = np.random.default_rng(seed)
    frames = []
    for env in SCENARIOS:
        labels = [f"zoo/{env}/{algo}/seed-{s}" for algo in ALGOS for s in range(runs)]
        algos = np.repeat(ALGOS, runs)
        k = len(labels)
        effect = rng.normal(size=k)[:, None, None] - rng.normal(size=k)[None, :, None]
        values = effect + rng.normal(size=(1, 1, configs)) + 0.5 * rng.normal(size=(k, k, configs))
        normal, adversary, config = (a.ravel() for a in np.meshgrid(np.arange(k), np.arange(k), np.arange(configs),
                                                                    indexing="ij"))
        frames.append(pd.DataFrame({
            "env": env, "normal_checkpoint": np.array(labels)[normal], "normal_algo": algos[normal],
            "adversary_checkpoint": np.array(labels)[adversary], "adversary_algo": algos[adversary],
            "config": config, "normal_reward": values.ravel(), "adversary_reward": -values.ravel(),
            "normal_sha256": np.array([f"{env}-{x}" for x in labels])[normal],
            "adversary_sha256": np.array([f"{env}-{x}" for x in labels])[adversary]}))
    episodes = pd.concat(frames, ignore_index=True)
    folder.mkdir(parents=True)
    write_parquet(episodes, folder / "episodes.parquet")
    (folder / "run.json").write_text(json.dumps({"command": ["benchmark"], "settings": {}}))
    return len(episodes)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10, help="runs per algorithm and scenario")
    parser.add_argument("--configs", type=int, default=2500)
    parser.add_argument("--report", nargs=2, type=Path, metavar=("RUN", "OUT"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.report:
        return report_only(*args.report)
    with tempfile.TemporaryDirectory() as scratch:
        run = Path(scratch) / "crossplay"
        started = time.perf_counter()
        rows = synthetic_run(run, args.runs, args.configs)
        print(f"episodes: {rows:,} rows written in {time.perf_counter() - started:.1f} s "
              f"({(run / 'episodes.parquet').stat().st_size / 1e6:.0f} MB Parquet)")
        report = subprocess.run([sys.executable, __file__, "--report", str(run), str(Path(scratch) / "report")],
                                capture_output=True, text=True, check=True)
        print(report.stdout.strip())


def report_only(run: Path, out: Path) -> None:
    started = time.perf_counter()
    files = write_report([run], out)
    elapsed = time.perf_counter() - started
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6  # kB -> GB on Linux
    print(f"report: {len(files)} files in {elapsed:.1f} s; peak resident memory {peak:.2f} GB")


if __name__ == "__main__":
    main()
