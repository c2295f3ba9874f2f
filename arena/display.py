"""What the `arena` command shows in a terminal: tables and progress bars fed by the library's progress
callbacks. Only the command line imports this module (rich is imported here, not by the library)."""

from __future__ import annotations

from collections.abc import Hashable
from types import TracebackType
from typing import TYPE_CHECKING, Any, Self

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

if TYPE_CHECKING:
    import pandas as pd

    from agents.model_zoo import Entry
    from agents.training import Progress as TrainProgress
    from arena.configs.reference import Verification
    from tournaments.crossplay import CellsDone
    from tournaments.disruption import RunsDone, RunUpdate
    from tournaments.stress import StressDone, ThreatPrepared
    from tournaments.zoo_training import BuildEvent


def console() -> Console:
    """A rich console that does not squeeze tables when output goes to a pipe or a CI log."""
    plain = Console()
    return plain if plain.is_terminal else Console(width=140)


def print_table(title: str, rows: list[list[str]], columns: list[str]) -> None:
    """Text columns left, numbers right."""
    shown = Table(title=title)
    for i, column in enumerate(columns):
        numeric = bool(rows) and all(row[i].lstrip("-").replace(".", "", 1).isdigit() for row in rows)
        shown.add_column(column, justify="right" if numeric else "left")
    for row in rows:
        shown.add_row(*row)
    console().print(shown)


def print_scenarios() -> None:
    from arena.scenarios import NAMES, SCENARIOS

    rows = [[name if i == 0 else "", spec.mpe2_id if i == 0 else "", agent, spec.role(agent), str(spec.obs_dims[i]),
             str(spec.act_dims[i])]
            for name in NAMES for spec in [SCENARIOS[name]] for i, agent in enumerate(spec.agents)]
    print_table("Scenarios (mpe2 1.1, continuous actions, 25 steps)", rows,
                ["scenario", "mpe2 id", "agent", "role", "obs", "act"])


def print_config_checks(checks: list[Verification]) -> int:
    """The configuration-set checks as a table, problems on stderr; returns the number of failed checks."""
    for check in checks:
        if check.problem:
            Console(stderr=True).print(f"[red]{check.scenario}: {check.problem}[/red]")
    print_table("Configuration sets", [[c.scenario, str(c.count), c.expected[:16] + "...", "ok" if c.shipped_ok else
                                        "MISMATCH", "ok" if c.regenerated_ok else f"MISMATCH ({c.regenerated[:16]}...)"]
                                       for c in checks],
                ["scenario", "configs", "sha256 (manifest)", "shipped file", "regenerated from mpe2"])
    return sum((not c.shipped_ok) + (not c.regenerated_ok) for c in checks)


def print_manifest(entries: list[Entry]) -> None:
    rows = [[e.env, e.algo, str(e.seed), "" if e.alpha is None else f"{e.alpha:g}", e.purpose, f"{e.wall_time_s:.0f}",
             e.sha256[:12], e.path] for e in entries]
    print_table(f"Model zoo ({len(entries)} members)", rows,
                ["scenario", "algo", "seed", "alpha", "purpose", "wall s", "sha256", "path"])


# a summary table's column names as headers
HEADERS = {"env": "scenario", "normal_algo": "normal", "adversary_algo": "adversary", "normal_reward": "normal return",
           "adversary_reward": "adversary return", "victim_algo": "victim"}


def print_frame(title: str, frame: pd.DataFrame) -> None:
    """A library summary table, floats to three decimals."""
    rows = [[f"{value:.3f}" if isinstance(value, float) else str(value) for value in row]
            for row in frame.itertuples(index=False)]
    print_table(title, rows, [HEADERS.get(column, column) for column in frame.columns])


class Bars:
    """Progress bars with one free-text column per name in `notes`; a context manager, and a progress
    callback in subclasses. `finished` and `total` are the last counts seen (None before the first)."""

    notes: tuple[str, ...] = ("note",)

    def __init__(self) -> None:
        self.bars = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                             *(TextColumn(f"{{task.fields[{name}]}}") for name in self.notes), TimeElapsedColumn(),
                             TimeRemainingColumn(), console=console())
        self.finished: int | None = None
        self.total: int | None = None

    def add(self, description: str, total: float | None = None) -> TaskID:
        notes: dict[str, Any] = dict.fromkeys(self.notes, "")
        return self.bars.add_task(description, total=total, **notes)

    def __enter__(self) -> Self:
        self.bars.__enter__()
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 traceback: TracebackType | None) -> None:
        self.bars.__exit__(kind, error, traceback)


class TrainBars(Bars):
    notes = ("rewards", "rate")

    def __init__(self, scenario: str, episodes: int) -> None:
        super().__init__()
        self.task = self.add(f"train {scenario}", episodes)

    def __call__(self, progress: TrainProgress) -> None:
        self.bars.update(self.task, completed=progress.episodes, rate=f"{progress.env_steps_per_s:,.0f} env-steps/s",
                         rewards=" ".join(f"{side} {value:8.2f}" for side, value in progress.team_rewards.items()))


class CrossplayBars(Bars):
    def __init__(self) -> None:
        super().__init__()
        self.task = self.add("cross-play cells")

    def __call__(self, progress: CellsDone) -> None:
        self.finished, self.total = progress.finished, progress.total
        note = f"{progress.last.scenario} ({progress.cached} from cache)" if progress.last else ""
        self.bars.update(self.task, total=progress.total, completed=progress.finished, note=note)


class StressBars(Bars):
    def __init__(self) -> None:
        super().__init__()
        self.task = self.add("stress cells")

    def __call__(self, progress: StressDone) -> None:
        self.finished, self.total = progress.finished, progress.total
        note = f"{progress.scenario} ({progress.cached} from cache)" if progress.scenario else ""
        self.bars.update(self.task, total=progress.total, completed=progress.finished, note=note)

    def prepared(self, event: ThreatPrepared) -> None:
        """A threat made ready before the cells (traitors trained): a line of its own."""
        self.bars.console.print(f"prepared: {event.label} on {event.scenario}, {event.teams} teams "
                                f"({event.seconds:.0f} s)")


class DisruptionBars(Bars):
    """One bar for all runs, and one per run in progress (reported from the workers)."""

    def __init__(self) -> None:
        super().__init__()
        self.overall = self.add("disruptor runs")
        self.runs: dict[Hashable, TaskID] = {}

    def __call__(self, progress: RunsDone) -> None:
        self.finished, self.total, last = progress.finished, progress.total, progress.last
        if last in self.runs:
            self.bars.update(self.runs[last], visible=False)
        note = f"last: {last.scenario} seed {last.seed} -> {progress.final_normal_reward:.3f}" if last else ""
        self.bars.update(self.overall, total=progress.total, completed=progress.finished, note=note)

    def run(self, progress: RunUpdate) -> None:
        run = progress.run
        if run not in self.runs:
            self.runs[run] = self.add(f"  {run.scenario} {progress.victim_algo} seed {run.seed}", progress.total)
        self.bars.update(self.runs[run], completed=progress.episode,
                         note=f"normal reward {progress.normal_reward:8.3f}")


class ZooBars(Bars):
    """One bar over the zoo's members, and a line for every member added and every alpha chosen."""

    def __init__(self) -> None:
        super().__init__()
        self.task = self.add("zoo members")

    def __call__(self, event: BuildEvent) -> None:
        self.finished, self.total = event.done, event.total
        self.bars.update(self.task, total=event.total, completed=event.done, note=event.detail)
        self.bars.console.print(f"{event.kind}: {event.scenario} {event.detail}".replace(":  ", ": "))
