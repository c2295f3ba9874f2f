"""Seconds per cross-play cell for an imported ONNX team next to the native team it was exported from.

    python benchmarks/onnx_crossplay_speed.py [--envs all] [--repeats 5]

Per scenario, the normal side of a zoo member plays the adversary side of another zoo member on all 2500 fixed
configurations x 25 steps with sampled actions (float32), three ways: the native checkpoint; the same actors
exported with `arena export onnx` and imported with `arena import onnx` (plain MLPs, so stacked torch weights);
and imported with `--onnxruntime` (every model played by onnxruntime, one call per step for the side). Each
time is the best of `--repeats`, the three interleaved, after a warm-up; the ratio is imported / native. The
returns of the three are compared too (max |difference| over configurations).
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

from agents.onnx_export import export_onnx
from agents.onnx_import import ImportSettings, import_onnx
from agents.teams import team_policy
from arena.configs import SET_SIZE
from arena.scenarios import parse_list
from tournaments.evaluation import EvaluationSettings, evaluate
from tournaments.population import for_scenario, load_population


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", default="all")
    parser.add_argument("--repeats", type=int, default=5, help="each time is the best of these")
    args = parser.parse_args()
    settings = EvaluationSettings(count=SET_SIZE, dtype="float32")
    zoo = load_population(["zoo"])
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads; one cell: {SET_SIZE} configurations x 25 steps, sampled actions, "
          f"float32, best of {args.repeats}")
    print(f"{'scenario':22} {'native s':>9} {'weights s':>10} {'ratio':>6} {'onnxruntime s':>14} {'ratio':>6} "
          f"{'max |diff|':>11}")
    with tempfile.TemporaryDirectory() as folder:
        for name in parse_list(args.envs):
            members = for_scenario(zoo, name)
            if len(members) < 2:
                print(f"{name:22} (fewer than two zoo members)")
                continue
            normal, adversary = members[0], members[1]
            files = export_onnx(normal.checkpoint.path, Path(folder) / name / "exported")
            models = {path.stem: path for path in files if path.suffix == ".onnx"}
            teams = {
                "native": normal.checkpoint,
                "weights": import_onnx(name, models, "imported", Path(folder) / name / "weights"),
                "onnxruntime": import_onnx(name, models, "imported", Path(folder) / name / "graphs",
                                           ImportSettings(onnxruntime=True)),
            }
            opponent = adversary.team("adversary")
            players = {way: team_policy(checkpoint, "normal") for way, checkpoint in teams.items()}
            results = {way: evaluate(name, player, opponent, settings) for way, player in players.items()}
            best = dict.fromkeys(players, float("inf"))
            for _ in range(args.repeats):
                for way, player in players.items():
                    start = time.perf_counter()
                    evaluate(name, player, opponent, settings)
                    best[way] = min(best[way], time.perf_counter() - start)
            difference = max(float(np.abs(results[way].normal - results["native"].normal).max())
                             for way in ("weights", "onnxruntime"))
            print(f"{name:22} {best['native']:9.3f} {best['weights']:10.3f} {best['weights'] / best['native']:6.2f} "
                  f"{best['onnxruntime']:14.3f} {best['onnxruntime'] / best['native']:6.2f} {difference:11.2e}")


if __name__ == "__main__":
    main()
