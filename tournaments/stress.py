"""`arena stress`: every normal team of a population against every adversary, as in cross-play, under a threat
(`tournaments.threats`) at a list of strengths.

A stress cell is a cross-play cell (scenario, normal checkpoint, adversary checkpoint; in a cooperative scenario, team
and partner, seated as the cross-play seats them, the threat on the whole seated team) played with one threat
variant at one strength; its numbers come from the cross-play's evaluator on the fixed configurations with its
noise, so a cell at strength 0 is the cross-play cell itself: it is computed as one, shares its cache entry,
and equals it to the bit. Cells are cached jobs (`tournaments.caching`), run in parallel or on dask
(`tournaments.scheduling`); an interrupted run continues from them. Threats that need something made for each
team first (a traitor) make it as cached jobs before the cells.

`--threat all` is the default suite: every registered threat at its own strengths (`Threat.suite`), for the
scenarios it applies to (those it does not are listed in run.json). A named threat that does not apply to a
requested scenario, a strength out of its range or an unknown name is refused before any work.

Outputs: `stress_episodes.parquet` (tidy: one row per threat variant, strength, cell and configuration),
`stress_means.csv` (per scenario, threat, strength and pair of algorithms), `prepared_curves.csv` (the learning
curves of what the threats trained, e.g. traitors) and `run.json`. `arena report` turns the episodes into
robustness curves with calibrated intervals, areas under them and comparisons (`results.stress`).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pandas as pd

from agents.checkpoint import Checkpoint
from arena.files import check_directory, relative_path, write_csv, write_json, write_parquet
from arena.locks import output_folder
from arena.scenarios import get
from arena.settings import setting
from tournaments import crossplay, population, traitors  # noqa: F401  (traitors registers its threat)
from tournaments.caching import cached
from tournaments.crossplay import Cell
from tournaments.evaluation import EvaluationSettings
from tournaments.population import Member
from tournaments.provenance import provenance
from tournaments.scheduling import Execution, Job, run_jobs
from tournaments.seating import cooperative
from tournaments.threats import SIDES, THREATS, Threat, ThreatError, make_threat, threat_class

ALL = "all"
EPISODE_COLUMNS = ["env", "threat", "variant", "side", "strength", "normal_checkpoint", "normal_algo",
                   "adversary_checkpoint", "adversary_algo", "config", "normal_reward", "adversary_reward",
                   "normal_sha256", "adversary_sha256"]


@dataclass(frozen=True)
class StressSettings:
    """Which threat, at which strengths, on which side; everything else is the cross-play's evaluation."""

    threat: str = setting(ALL, "A threat (obs-noise, obs-attack, action-tremble, ...; see the README) or 'all', "
                               "the default suite: every threat at its own strengths where it applies.")
    strengths: str | None = setting(None, "Comma-separated strengths (default: the threat's suite; not with "
                                          "--threat all).")
    side: str = setting("normal", "The team perturbed: normal or adversary.")
    agent: str | None = setting(None, "The agent a teammate fault or traitor takes (default: each in turn).")
    traitor_episodes: int = setting(20_000, "Training episodes of each traitor (as a disruptor's).")
    traitor_seed: int = setting(0, "Seed of each traitor's training.")

    def __post_init__(self) -> None:
        if self.threat != ALL:
            threat_class(self.threat)
        if self.side not in SIDES:
            raise ThreatError(f"--side must be one of {', '.join(SIDES)}, got {self.side!r}")
        if self.threat == ALL and self.strengths is not None:
            raise ThreatError("--strengths needs one --threat: strengths mean different things for each threat; "
                              "--threat all runs each at its own")
        self.strength_list(self.threat if self.threat != ALL else next(iter(THREATS)))

    def strength_list(self, name: str) -> list[float]:
        """The strengths of threat `name`, 0 first (the cross-play cell every curve starts from)."""
        if self.strengths is None:
            return list(threat_class(name).suite)
        try:
            values = [float(part) for part in self.strengths.split(",") if part.strip()]
        except ValueError:
            raise ThreatError(f"--strengths must be comma-separated numbers, got {self.strengths!r}") from None
        if not values:
            raise ThreatError("--strengths is empty")
        return sorted({0.0, *values})

    def threats(self, scenario: str) -> tuple[list[list[Threat]], list[str]]:
        """Per threat variant, its instances at every strength; and the suite's threats skipped for not
        applying (why, one line each). ThreatError for a named threat that does not apply."""
        spec = get(scenario)
        if self.side == "adversary" and cooperative(spec):
            raise ThreatError(f"--side adversary: {spec.name} is cooperative, it has no adversary team to perturb")
        names = list(THREATS) if self.threat == ALL else [self.threat]
        planned, skipped = [], []
        for name in names:
            params: dict[str, Any] = {"agent": self.agent} if "agent" in threat_class(name).label_fields else {}
            if name == "traitor":
                params |= {"episodes": self.traitor_episodes, "seed": self.traitor_seed}
            strengths = self.strength_list(name)
            try:
                base = make_threat(name, strengths[-1], self.side, **params)
                base.check(spec)
            except ThreatError as error:
                if self.threat != ALL:
                    raise
                skipped.append(str(error))
                continue
            for variant in base.variants(spec):
                planned.append([make_threat(name, s, self.side, **{**params, **variant_params(variant)})
                                for s in strengths])
        return planned, skipped


def variant_params(threat: Threat) -> dict[str, Any]:
    return {name: getattr(threat, name) for name in threat.label_fields}


class StressCellId(NamedTuple):
    scenario: str
    normal: str
    adversary: str
    variant: str  # the threat variant's label
    strength: float


@dataclass(frozen=True)
class StressCell:
    scenario: str
    normal: Member
    adversary: Member
    threat: Threat  # prepared for the perturbed team, at its strength

    @property
    def id(self) -> StressCellId:
        return StressCellId(self.scenario, self.normal.label, self.adversary.label, self.threat.label,
                            float(self.threat.strength))

    @property
    def crossplay(self) -> Cell:
        return Cell(self.scenario, self.normal, self.adversary)


def stress_key(cell: StressCell, settings: EvaluationSettings) -> dict[str, Any]:
    """What determines a stress cell's numbers, and so its cache entry."""
    return {**crossplay.cell_key(cell.crossplay, settings), "job": "stress-cell", "threat": cell.threat.as_dict()}


def play_stress_cell(key: dict[str, Any], normal: Checkpoint, adversary: Checkpoint,
                     threat: Threat) -> dict[str, np.ndarray]:
    """The cached job: one cell's episode returns under its threat (arrays over configurations), seated as the
    cross-play seats it (in a cooperative scenario, the mean over its partner seatings, the threat on the
    whole seated team)."""
    return crossplay.play_seatings(key, normal, adversary, [threat])


def cell_jobs(cells: Sequence[StressCell], settings: EvaluationSettings, cache: str | Path
              ) -> list[Job[Any]]:
    """A job per stress cell above strength 0, and one cross-play job per cell at strength 0 (shared)."""
    function = cached(play_stress_cell, cache, ignore=["normal", "adversary", "threat"])
    zero = {cell.crossplay.id: cell.crossplay for cell in cells if cell.threat.strength == 0}
    return [*crossplay.cell_jobs(zero.values(), settings, cache),
            *(Job(cell.id, function, {"key": stress_key(cell, settings), "normal": cell.normal.checkpoint,
                                      "adversary": cell.adversary.checkpoint, "threat": cell.threat})
              for cell in cells if cell.threat.strength != 0)]


def episodes_table(cells: Iterable[StressCell], results: dict[Any, dict[str, np.ndarray]]) -> pd.DataFrame:
    return crossplay.block_table([
        {"threat": cell.threat.name, "variant": cell.threat.label, "side": cell.threat.side,
         "strength": float(cell.threat.strength),
         **crossplay.episode_columns(cell.crossplay, results[cell.crossplay.id if cell.threat.strength == 0
                                                             else cell.id])}
        for cell in cells], EPISODE_COLUMNS)


def means_table(episodes: pd.DataFrame) -> pd.DataFrame:
    """Mean returns per scenario, threat, side, strength and pair of algorithms (over variants, cells and
    configurations), in the order planned."""
    keys = ["env", "threat", "side", "strength", "normal_algo", "adversary_algo"]
    grouped = episodes.groupby(keys, sort=False, observed=True)
    return (grouped.agg(normal_reward=("normal_reward", "mean"), adversary_reward=("adversary_reward", "mean"),
                        episodes=("config", "size")).reset_index())


def prepared_curves(prepared: dict[tuple[str, str], dict[str, Threat]], members: dict[str, Member]
                    ) -> pd.DataFrame:
    """The learning curves of what threats trained (a traitor per team), one row per point."""
    frames = []
    for (scenario, variant), bound in prepared.items():
        for sha, threat in bound.items():
            curve = getattr(threat, "curve", None)
            if curve:
                member = members[sha]
                frame = pd.DataFrame(curve)
                frame.insert(0, "env", scenario)
                frame.insert(1, "variant", variant)
                frame.insert(2, "checkpoint", member.label)
                frame.insert(3, "algo", member.algorithm(threat.side))
                frames.append(frame)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=["env", "variant", "checkpoint",
                                                                                      "algo"])


@dataclass(frozen=True)
class StressDone:
    """Progress of a stress run: `finished` of `total` jobs, `cached` of them from the cache; `scenario` of the
    last one finished (None before any)."""

    finished: int
    total: int
    cached: int
    scenario: str | None


@dataclass(frozen=True)
class ThreatPrepared:
    """A threat variant made ready before the cells (its traitors trained, or loaded from the cache), so that a
    run whose first phase takes hours says what it has done."""

    scenario: str
    label: str
    teams: int
    seconds: float


@dataclass(frozen=True)
class Outcome:
    out: Path
    means: pd.DataFrame  # stress_means.csv
    cells: int
    cached: int
    skipped: list[str]


def run(scenarios: Sequence[str], paths: Sequence[str | Path], stress: StressSettings, settings: EvaluationSettings,
        out: str | Path, execution: Execution | None = None,
        progress: Callable[[StressDone], None] | None = None,
        prepared_progress: Callable[[ThreatPrepared], None] | None = None) -> Outcome:
    """`arena stress` (module docstring). Bad input (an unknown threat, a strength out of range, a threat that
    does not apply to a scenario or a team, an `out` that is a file, a bad population) raises before any work;
    an interrupted run keeps its finished cells in the cache, and the same call continues from them. `progress`
    hears of every finished cell, `prepared_progress` of every threat variant made per team before the cells."""
    out, execution = Path(out), execution or Execution()
    check_directory(out)
    teams = population.teams(paths, scenarios)
    others = sorted({m.checkpoint.meta["profile"] for ms in teams.values() for m in ms} - {settings.profile})
    if others:
        warnings.warn(f"some checkpoints were trained in the {', '.join(others)} world; evaluating in "
                      f"{settings.profile}", stacklevel=2)
    plans, skipped = {}, []
    for scenario in teams:
        plans[scenario], dropped = stress.threats(scenario)
        skipped += dropped
        for variants in plans[scenario]:
            for member in teams[scenario]:
                variants[-1].check_team(member)
    if not any(plans.values()):
        raise ThreatError(f"no threat of the suite applies to {', '.join(teams)}: {'; '.join(skipped)}")
    started = time.perf_counter()
    members = {m.sha256: m for ms in teams.values() for m in ms}
    with output_folder(out):  # another run writing to `out` is refused before any work
        prepared: dict[tuple[str, str], dict[str, Threat]] = {}
        cells = []
        for scenario, planned in plans.items():
            for variants in planned:
                began = time.perf_counter()
                bound = variants[-1].prepare(teams[scenario], settings, execution)
                prepared[(scenario, variants[-1].label)] = bound
                if prepared_progress is not None and any(t is not variants[-1] for t in bound.values()):
                    prepared_progress(ThreatPrepared(scenario, variants[-1].label, len(bound),
                                                     time.perf_counter() - began))
                for threat in variants:
                    for normal in teams[scenario]:
                        for adversary in teams[scenario]:
                            team = normal if threat.side == "normal" else adversary
                            cells.append(StressCell(scenario, normal, adversary,
                                                    replace(bound[team.sha256], strength=threat.strength)))
        jobs = cell_jobs(cells, settings, execution.cache)
        done = StressDone(0, len(jobs), 0, None)
        if progress is not None:
            progress(done)
        results = {}
        for job_id, result, computed in run_jobs(jobs, execution):
            results[job_id] = result
            done = StressDone(done.finished + 1, done.total, done.cached + (not computed), job_id.scenario)
            if progress is not None:
                progress(done)
        episodes = episodes_table(cells, results)
        means = means_table(episodes)
        write_parquet(episodes, out / "stress_episodes.parquet")
        write_csv(means, out / "stress_means.csv")
        write_csv(prepared_curves(prepared, members), out / "prepared_curves.csv")
        write_json(provenance(list(teams), settings=settings.as_dict(), stress=asdict(stress), jobs=len(jobs),
                              computed=len(jobs) - done.cached, cached=done.cached,
                              threats={scenario: [{**variants[-1].as_dict(), "strength": None,
                                                   "strengths": [t.strength for t in variants]}
                                                  for variants in planned] for scenario, planned in plans.items()},
                              skipped=skipped, wall_time_s=round(time.perf_counter() - started, 3),
                              cache=relative_path(execution.cache),
                              population=[{"checkpoint": m.label, "scenario": m.scenario, "sha256": m.sha256,
                                           "normal_algo": m.algorithm("normal"),
                                           "adversary_algo": m.algorithm("adversary")}
                                          for ms in teams.values() for m in ms]),
                   out / "run.json")
    return Outcome(out, means, len(jobs), done.cached, skipped)
