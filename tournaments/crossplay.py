"""Cross-play: every normal team of a population against every adversary team, per scenario (Figure 2).

A cell is one (normal checkpoint, adversary checkpoint) pair of one scenario, evaluated on the first
`settings.count` fixed configurations (`tournaments.evaluation`). Cells are independent cached jobs
(`tournaments.caching`, `tournaments.scheduling`); `episodes.csv` is tidy, one row per cell and configuration,
and `matrix.csv` holds the per-cell means.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from agents.checkpoint import Checkpoint
from agents.policy import TeamPolicy
from arena.configs import load
from tournaments.caching import cached, code_version
from tournaments.evaluation import EvaluationSettings, evaluate
from tournaments.population import Member
from tournaments.scheduling import Job, run_jobs

EPISODE_COLUMNS = ["env", "normal_checkpoint", "normal_algo", "adversary_checkpoint", "adversary_algo", "config",
                   "normal_reward", "adversary_reward", "normal_sha256", "adversary_sha256"]
CELL_COLUMNS = ["env", "normal_checkpoint", "normal_algo", "adversary_checkpoint", "adversary_algo"]


@dataclass(frozen=True)
class Cell:
    scenario: str
    normal: Member
    adversary: Member

    @property
    def id(self) -> tuple[str, str, str]:
        return self.scenario, self.normal.label, self.adversary.label


def plan(population: dict[str, list[Member]]) -> list[Cell]:
    """All cells: per scenario, every checkpoint's normal side against every checkpoint's adversary side."""
    return [Cell(scenario, normal, adversary) for scenario, members in population.items()
            for normal in members for adversary in members]


def cell_key(cell: Cell, settings: EvaluationSettings) -> dict[str, Any]:
    """What determines a cell's numbers, and so its cache entry."""
    return {"job": "crossplay-cell", "scenario": cell.scenario, "normal_sha256": cell.normal.sha256,
            "adversary_sha256": cell.adversary.sha256, "configs_sha256": load(cell.scenario).sha256,
            "settings": settings.as_dict(), "code_version": code_version()}


def play_cell(key: dict[str, Any], normal: Checkpoint, adversary: Checkpoint) -> dict[str, np.ndarray]:
    """The cached job: one cell's episode returns (arrays over configurations)."""
    settings = EvaluationSettings(**{k: v for k, v in key["settings"].items() if k != "block"})
    dtype = getattr(torch, settings.dtype)
    returns = evaluate(key["scenario"], TeamPolicy(normal, "normal", dtype, settings.device),
                       TeamPolicy(adversary, "adversary", dtype, settings.device), settings)
    return {"config": returns.config, "normal_reward": returns.normal, "adversary_reward": returns.adversary}


def cell_jobs(cells: Iterable[Cell], settings: EvaluationSettings, cache: str | Path) -> list[Job]:
    function = cached(play_cell, cache, ignore=["normal", "adversary"])
    return [Job(cell.id, function, {"key": cell_key(cell, settings), "normal": cell.normal.checkpoint,
                                    "adversary": cell.adversary.checkpoint}) for cell in cells]


def episodes_table(cells: Iterable[Cell], results: dict[tuple[str, str, str], dict[str, np.ndarray]]) -> pd.DataFrame:
    frames = []
    for cell in cells:
        result = results[cell.id]
        frames.append(pd.DataFrame({
            "env": cell.scenario,
            "normal_checkpoint": cell.normal.label, "normal_algo": cell.normal.algorithm("normal"),
            "adversary_checkpoint": cell.adversary.label, "adversary_algo": cell.adversary.algorithm("adversary"),
            "config": result["config"], "normal_reward": result["normal_reward"],
            "adversary_reward": result["adversary_reward"],
            "normal_sha256": cell.normal.sha256, "adversary_sha256": cell.adversary.sha256,
        }))
    return pd.concat(frames, ignore_index=True)[EPISODE_COLUMNS]


def matrix_table(episodes: pd.DataFrame) -> pd.DataFrame:
    """Per-cell means over configurations (`configs` of them), in the order cells were planned."""
    grouped = episodes.groupby(CELL_COLUMNS, sort=False)
    matrix = grouped[["normal_reward", "adversary_reward"]].mean()
    matrix["configs"] = grouped.size()
    return matrix.reset_index()


def algorithm_table(matrix: pd.DataFrame) -> pd.DataFrame:
    """Mean normal-team reward per scenario and (normal algorithm, adversary algorithm), over cells."""
    return (matrix.groupby(["env", "normal_algo", "adversary_algo"], sort=False)
            .agg(normal_reward=("normal_reward", "mean"), adversary_reward=("adversary_reward", "mean"),
                 cells=("configs", "size"))
            .reset_index())


def crossplay(cells: list[Cell], settings: EvaluationSettings, cache: str | Path, jobs: int = 1,
              backend: str = "loky", scheduler: str | None = None, force: bool = False,
              on_cell: Callable[[Cell, bool], None] | None = None) -> pd.DataFrame:
    """Evaluate every cell (cached ones are loaded, not recomputed) and return the tidy episodes table.
    `on_cell(cell, computed)` is called as each cell is finished, for progress."""
    by_id = {cell.id: cell for cell in cells}
    results = {}
    for cell_id, result, computed in run_jobs(cell_jobs(cells, settings, cache), jobs, backend, scheduler, force):
        results[cell_id] = result
        if on_cell is not None:
            on_cell(by_id[cell_id], computed)
    return episodes_table(cells, results)
