"""Cross-play: every normal team of a population against every adversary team, per scenario (Figure 2).

A cell is one (normal checkpoint, adversary checkpoint) pair of one scenario, evaluated on the first
`settings.count` fixed configurations (`tournaments.evaluation`). Cells are independent cached jobs
(`tournaments.caching`, `tournaments.scheduling`). `run` is the whole tournament, as `arena crossplay` runs it:
`episodes.parquet` is tidy, one row per cell and configuration, `matrix.csv` holds the per-cell means and
`run.json` the provenance. How a cell seats its two checkpoints, in a mixed scenario and in a cooperative one
(partner cross-play), is `tournaments.seating`'s.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
import pandas as pd
import torch

from agents.checkpoint import Checkpoint
from agents.teams import team_policy
from arena.configs import load
from arena.files import check_directory, relative_path, write_csv, write_json, write_parquet
from arena.locks import output_folder
from arena.scenarios import get
from tournaments import population
from tournaments.caching import cached, code_version
from tournaments.evaluation import EvaluationSettings, evaluate
from tournaments.population import Member
from tournaments.provenance import provenance
from tournaments.scheduling import Execution, Job, run_jobs
from tournaments.seating import partner_side, seated_teams, seatings

if TYPE_CHECKING:
    from tournaments.threats import Threat

EPISODE_COLUMNS = ["env", "normal_checkpoint", "normal_algo", "adversary_checkpoint", "adversary_algo", "config",
                   "normal_reward", "adversary_reward", "normal_sha256", "adversary_sha256"]
CELL_COLUMNS = ["env", "normal_checkpoint", "normal_algo", "adversary_checkpoint", "adversary_algo"]


class CellId(NamedTuple):
    scenario: str
    normal: str  # the label of the checkpoint whose normal side plays
    adversary: str  # the label of the checkpoint whose adversary side plays


@dataclass(frozen=True)
class Cell:
    scenario: str
    normal: Member
    adversary: Member

    @property
    def id(self) -> CellId:
        return CellId(self.scenario, self.normal.label, self.adversary.label)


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
    """The cached job: one cell's episode returns (arrays over configurations), the mean over its seatings."""
    return play_seatings(key, normal, adversary)


def play_seatings(key: dict[str, Any], normal: Checkpoint, adversary: Checkpoint,
                  threats: Sequence[Threat] = ()) -> dict[str, np.ndarray]:
    """The episode returns of the cell `key` names, under `threats`: the mean over its seatings
    (`tournaments.seating`) of the evaluator's returns."""
    settings = EvaluationSettings(**{k: v for k, v in key["settings"].items() if k != "block"})
    dtype, spec = getattr(torch, settings.dtype), get(key["scenario"])
    first = team_policy(normal, "normal", dtype, settings.device)
    second = team_policy(adversary, partner_side(spec), dtype, settings.device)
    played = [evaluate(spec.name, *seated_teams(spec, seating, first, second), settings, threats=threats)
              for seating in seatings(spec)]
    return {"config": played[0].config, "normal_reward": np.mean([r.normal for r in played], 0),
            "adversary_reward": np.mean([r.adversary for r in played], 0)}


def cell_jobs(cells: Iterable[Cell], settings: EvaluationSettings, cache: str | Path) -> list[Job[CellId]]:
    function = cached(play_cell, cache, ignore=["normal", "adversary"])
    return [Job(cell.id, function, {"key": cell_key(cell, settings), "normal": cell.normal.checkpoint,
                                    "adversary": cell.adversary.checkpoint}) for cell in cells]


def episode_columns(cell: Cell, result: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """One cell's episodes as columns of the tidy episodes table (EPISODE_COLUMNS)."""
    return {"env": cell.scenario,
            "normal_checkpoint": cell.normal.label, "normal_algo": cell.normal.algorithm("normal"),
            "adversary_checkpoint": cell.adversary.label,
            "adversary_algo": cell.adversary.algorithm(partner_side(get(cell.scenario))),
            "config": result["config"], "normal_reward": result["normal_reward"],
            "adversary_reward": result["adversary_reward"],
            "normal_sha256": cell.normal.sha256, "adversary_sha256": cell.adversary.sha256}


def block_table(blocks: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> pd.DataFrame:
    """One table of blocks of rows, each block a cell's: its arrays are one per row (a block's length is its
    "config"'s), its scalars hold for the whole block. A string scalar (a label) becomes one categorical over all
    blocks, its categories sorted: as pandas strings, a stress record's tens of millions of rows took about
    25 GB, most of it labels."""
    lengths = [len(block["config"]) for block in blocks]
    data: dict[str, Any] = {}
    for column in columns:
        values = [block[column] for block in blocks]
        if isinstance(values[0], str):
            categories = sorted(set(values))
            code = {category: index for index, category in enumerate(categories)}
            data[column] = pd.Categorical.from_codes(np.repeat([code[v] for v in values], lengths), categories)
        elif np.ndim(values[0]) == 0:
            data[column] = np.repeat(values, lengths)
        else:
            data[column] = np.concatenate(values)
    return pd.DataFrame(data, columns=list(columns))


def episodes_table(cells: Iterable[Cell], results: Mapping[CellId, dict[str, np.ndarray]]) -> pd.DataFrame:
    return block_table([episode_columns(cell, results[cell.id]) for cell in cells], EPISODE_COLUMNS)


def matrix_table(episodes: pd.DataFrame) -> pd.DataFrame:
    """Per-cell means over configurations (`configs` of them), in the order cells were planned."""
    grouped = episodes.groupby(CELL_COLUMNS, sort=False, observed=True)
    matrix = grouped[["normal_reward", "adversary_reward"]].mean()
    matrix["configs"] = grouped.size()
    return matrix.reset_index()


def algorithm_table(matrix: pd.DataFrame) -> pd.DataFrame:
    """Mean normal-team reward per scenario and (normal algorithm, adversary algorithm), over cells."""
    return (matrix.groupby(["env", "normal_algo", "adversary_algo"], sort=False, observed=True)
            .agg(normal_reward=("normal_reward", "mean"), adversary_reward=("adversary_reward", "mean"),
                 cells=("configs", "size"))
            .reset_index())


def crossplay(cells: list[Cell], settings: EvaluationSettings, execution: Execution,
              on_cell: Callable[[Cell, bool], None] | None = None) -> pd.DataFrame:
    """Evaluate every cell (cached ones are loaded, not recomputed) and return the tidy episodes table.
    `on_cell(cell, computed)` is called as each cell is finished, for progress."""
    by_id = {cell.id: cell for cell in cells}
    results = {}
    for cell_id, result, computed in run_jobs(cell_jobs(cells, settings, execution.cache), execution):
        results[cell_id] = result
        if on_cell is not None:
            on_cell(by_id[cell_id], computed)
    return episodes_table(cells, results)


@dataclass(frozen=True)
class CellsDone:
    """Progress of a cross-play run: `finished` of `total` cells, `cached` of them loaded from the cache;
    `last` is the cell just finished (None in the first report, before any)."""

    finished: int
    total: int
    cached: int
    last: Cell | None


@dataclass(frozen=True)
class Outcome:
    out: Path
    matrix: pd.DataFrame  # matrix.csv
    table: pd.DataFrame  # `algorithm_table`: per scenario and pair of algorithms
    cells: int
    cached: int


def run(scenarios: Sequence[str], paths: Sequence[str | Path], settings: EvaluationSettings, out: str | Path,
        execution: Execution | None = None, progress: Callable[[CellsDone], None] | None = None) -> Outcome:
    """`arena crossplay`: every normal team of the population under `paths` (default: the shipped zoo) against
    every adversary team, per scenario; episodes.parquet, matrix.csv and run.json in `out`.

    Bad input (an `out` that is a file, a bad population) raises before any work; an interrupted run keeps its
    finished cells in the cache, and the same call continues from them."""
    out, execution = Path(out), execution or Execution()
    check_directory(out)
    teams = population.teams(paths, scenarios)
    others = sorted({m.checkpoint.meta["profile"] for ms in teams.values() for m in ms} - {settings.profile})
    if others:
        warnings.warn(f"some checkpoints were trained in the {', '.join(others)} world; evaluating in "
                      f"{settings.profile}", stacklevel=2)
    cells = plan(teams)
    started = time.perf_counter()
    done = CellsDone(0, len(cells), 0, None)

    def on_cell(cell: Cell, computed: bool) -> None:
        nonlocal done
        done = CellsDone(done.finished + 1, done.total, done.cached + (not computed), cell)
        if progress is not None:
            progress(done)

    with output_folder(out):  # another run writing to `out` is refused before any work
        if progress is not None:
            progress(done)
        episodes = crossplay(cells, settings, execution, on_cell)
        cached = done.cached
        matrix = matrix_table(episodes)
        write_parquet(episodes, out / "episodes.parquet")
        write_csv(matrix, out / "matrix.csv")
        write_json(provenance(list(teams), settings=settings.as_dict(), cells=len(cells),
                              computed=len(cells) - cached, cached=cached,
                              wall_time_s=round(time.perf_counter() - started, 3), cache=relative_path(execution.cache),
                              population=[{"checkpoint": m.label, "scenario": m.scenario, "sha256": m.sha256,
                                           "normal_algo": m.algorithm("normal"),
                                           "adversary_algo": m.algorithm(partner_side(get(m.scenario)))}
                                          for ms in teams.values() for m in ms]),
                   out / "run.json")
    return Outcome(out, matrix, algorithm_table(matrix), len(cells), cached)
