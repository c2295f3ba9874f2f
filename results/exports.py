"""Results in the formats of the field's tools: marl-eval's JSON (InstaDeep's marl-eval, the MARL convention
built on rliable; its README's "Data Structure for Raw Experiment data").

    {environment: {task: {algorithm: {run: {"step_<i>": {"step_count": int, <metric>: [float, ...]}, ...,
                                            "absolute_metrics": {<metric>: [float, ...]}}}}}}

Here the environment is "mpe" (the particle worlds), a task is a scenario, an algorithm is the normal team's
training algorithm and a run is one checkpoint (`run_<i>` in checkpoint order). The steps are the checkpoint's
training curve (curve.csv: step_count its environment steps, or its episodes where steps are not logged; the
metric `return` its normal team's logged mean return); `absolute_metrics` hold its normal team's returns in
the cross-play, one per (trained adversary, configuration) of the pairs the report's cells hold (cross-run).
A run without a training curve has `absolute_metrics` only. The random team is left out: it was not trained.
marl-eval itself (id-marl-eval 0.0.4) does not install (its setup.py needs pkg_resources), so the export is
tested against this documented structure.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from arena.files import write_json
from results.labels import BASELINES, algorithm_order, scenario_order
from results.loading import load_crossplay
from results.runs import by_scenario

ENVIRONMENT = "mpe"
METRIC = "return"


def marl_eval(paths: list[Path], allow_mixed: bool = False) -> dict[str, Any]:
    """marl-eval's raw-data dictionary of the cross-play runs (and training runs) at `paths`."""
    results = load_crossplay(paths, allow_mixed)
    assert results.episodes is not None
    curves = results.training
    tasks: dict[str, Any] = {}
    for env, games in by_scenario(results.episodes).items():
        adversaries = games.teams("adversary", None)
        algorithms: dict[str, Any] = {}
        for algo in algorithm_order(games.algorithms("normal") - set(BASELINES)):
            runs = sorted(games.teams("normal", algo), key=lambda r: games.normal["checkpoint"][r])
            entries: dict[str, Any] = {}
            for i, run in enumerate(runs):
                checkpoint = str(games.normal["checkpoint"][run])
                values = games.cell_of(np.array([run]), adversaries).values.ravel()
                entry: dict[str, Any] = {}
                if curves is not None:
                    curve = curves[curves["checkpoint"] == checkpoint].sort_values("episodes")
                    for k, point in enumerate(curve.itertuples()):
                        steps = point.transitions if np.isfinite(point.transitions) else point.episodes
                        entry[f"step_{k}"] = {"step_count": int(steps), METRIC: [float(point.reward_normal_team)]}
                entry["absolute_metrics"] = {METRIC: [float(v) for v in values[~np.isnan(values)]]}
                entries[f"run_{i}"] = entry
            algorithms[algo] = entries
        if algorithms:
            tasks[env] = algorithms
    return {ENVIRONMENT: {env: tasks[env] for env in scenario_order(tasks)}}


def export_marl_eval(paths: list[Path], out: Path, allow_mixed: bool = False) -> Path:
    """`marl_eval` written as JSON at `out`."""
    write_json(marl_eval(paths, allow_mixed), out)
    return out
