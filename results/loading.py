"""Reading run directories for a report: cross-play runs (`episodes.parquet`, or the `episodes.csv` of
runs made before Parquet), disruption runs (`curves.csv`,
`final.csv`) and training runs (`curve.csv` beside a checkpoint), validated so a damaged file is named, not
half-read. Several runs of one kind are combined; a result that appears twice (the same checkpoints' weights on
the same configuration) is counted once."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow.parquet as pq
from pandas.api.types import union_categoricals

from arena.errors import ArenaError
from arena.files import relative_path, write_csv
from tournaments.population import label_path

EPISODES = "episodes.parquet"
EPISODES_CSV = "episodes.csv"  # cross-play runs made before Parquet, and the export users ask for
STRESS = "stress_episodes.parquet"  # `arena stress` runs
CURVES = "curves.csv"
FINAL = "final.csv"
TRAINING_CURVE = "curve.csv"
MATRIX = "matrix.csv"  # a cross-play run's per-cell means
SEAT = "disruptor_agents"  # the agents a disruptor played: the adversary, or one seat of a cooperative team
RUN = "run.json"
# settings that must agree between combined cross-play runs, or their numbers mean different things
COMPARABLE = ("deterministic", "noise_seed", "profile")

EPISODE_COLUMNS = ["env", "normal_checkpoint", "normal_algo", "adversary_checkpoint", "adversary_algo", "config",
               "normal_reward", "adversary_reward", "normal_sha256", "adversary_sha256"]
REQUIRED = {
    EPISODES: EPISODE_COLUMNS,
    EPISODES_CSV: EPISODE_COLUMNS,
    STRESS: ["env", "threat", "variant", "side", "strength", *EPISODE_COLUMNS[1:]],
    CURVES: ["env", "victim_checkpoint", "victim_algo", "disruptor_seed", "victim_sha256", "episode",
             "normal_reward"],
    FINAL: ["env", "victim_checkpoint", "victim_algo", "disruptor_seed", "victim_sha256", "episodes",
            "initial_normal_reward", "final_normal_reward", "gap"],
    TRAINING_CURVE: ["episodes", "reward_normal_team", "reward_adversary_team"],
    MATRIX: ["env", "normal_checkpoint", "normal_algo", "adversary_checkpoint", "adversary_algo", "normal_reward",
             "adversary_reward"],
}
LABELS = ["env", "normal_checkpoint", "normal_algo", "adversary_checkpoint", "adversary_algo", "normal_sha256",
          "adversary_sha256"]
STRESS_LABELS = [*LABELS, "threat", "variant", "side"]  # a stress run's episodes also name the threat
SKIPPED = {"report", "disruptors", "intermediate", "cache"}


class ReportError(ArenaError):
    """Run directories that cannot be reported on: missing, malformed or inconsistent result files."""


@dataclass
class Results:
    episodes: pd.DataFrame | None = None  # cross-play, one row per cell and configuration
    curves: pd.DataFrame | None = None  # disruption learning curves
    final: pd.DataFrame | None = None  # disruption, one row per run
    training: pd.DataFrame | None = None  # `arena train` curves, one row per logged point and checkpoint
    stress: pd.DataFrame | None = None  # `arena stress`, one row per threat variant, strength, cell and configuration
    runs: list[dict[str, Any]] = field(default_factory=list)  # provenance: path, kind, run.json
    mixed: list[str] = field(default_factory=list)  # why the runs are not comparable (`mixed_runs`), if allowed


def read_csv(path: Path) -> pd.DataFrame:
    """A result table (CSV, or Parquet for the episodes), its required columns checked."""
    try:
        if path.suffix == ".parquet":  # labels as categories: 9 million rows of them fit in a few MB
            names = pq.read_schema(path).names
            frame = pq.read_table(path, read_dictionary=[c for c in STRESS_LABELS if c in names],
                                  memory_map=True).to_pandas(self_destruct=True, split_blocks=True)
        else:
            frame = pd.read_csv(path)
    except (OSError, ValueError, pd.errors.ParserError) as error:
        kind = "Parquet" if path.suffix == ".parquet" else "CSV"
        raise ReportError(f"{path}: not a readable {kind} file ({error})") from None
    missing = [column for column in REQUIRED[path.name] if column not in frame.columns]
    if missing:
        raise ReportError(f"{path}: missing columns {', '.join(missing)}")
    numeric = [c for c in REQUIRED[path.name] if c.endswith(("reward", "gap", "episode", "episodes", "config"))]
    bad = [c for c in numeric if not pd.api.types.is_numeric_dtype(frame[c])]
    if bad:
        raise ReportError(f"{path}: non-numeric values in {', '.join(bad)}")
    return frame


def read_json(path: Path) -> dict[str, Any]:
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ReportError(f"{path}: not valid JSON ({error})") from None
    if not isinstance(data, dict):
        raise ReportError(f"{path}: expected a JSON object")
    return data


def episodes_file(directory: Path) -> Path:
    """A cross-play run's episodes: Parquet, or the CSV of a run made before."""
    return directory / EPISODES if (directory / EPISODES).is_file() else directory / EPISODES_CSV


def run_kind(directory: Path) -> str | None:
    if episodes_file(directory).is_file():
        return "crossplay"
    if (directory / CURVES).is_file() or (directory / FINAL).is_file():
        return "disrupt"
    if (directory / STRESS).is_file():
        return "stress"
    if (directory / TRAINING_CURVE).is_file() and (directory / "meta.json").is_file():
        return "train"
    return None


def find_runs(path: Path) -> list[Path]:
    """`path` if it is a run directory, else every run directory below it."""
    if not path.is_dir():
        raise ReportError(f"{path} is not a directory" if path.exists() else f"{path} does not exist")
    if run_kind(path):
        return [path]
    found = []
    for candidate in sorted(p for p in path.rglob("*") if p.is_dir()):
        if SKIPPED & set(candidate.relative_to(path).parts):
            continue
        if run_kind(candidate) and not any(parent in found for parent in candidate.parents):
            found.append(candidate)
    return found


def _training_rows(directory: Path, label: str) -> pd.DataFrame:
    meta = read_json(directory / "meta.json")
    algorithms = {side: sorted({a.get("algorithm") for a in meta.get("agents", []) if a.get("role") == side})
                  for side in ("normal", "adversary")}
    curve = read_csv(directory / TRAINING_CURVE)
    return pd.DataFrame({"env": meta.get("scenario", "unknown"), "checkpoint": label,
                         "normal_algo": "/".join(map(str, algorithms["normal"])) or "unknown",
                         "adversary_algo": "/".join(map(str, algorithms["adversary"])) or "unknown",
                         "episodes": curve["episodes"],
                         # environment steps, where the curve logs them (marl-eval's step count)
                         "transitions": curve["transitions"] if "transitions" in curve else float("nan"),
                         "reward_normal_team": curve["reward_normal_team"],
                         "reward_adversary_team": curve["reward_adversary_team"]})


def mixed_runs(runs: list[dict[str, Any]]) -> list[str]:
    """Why these runs' numbers are not comparable, one line each naming two runs: made by different code
    versions, or evaluated on different configuration sets of a scenario (from their run.json)."""
    problems = []
    versions: dict[str, str] = {}
    for run in runs:
        if isinstance(run["run"].get("code_version"), str):
            versions.setdefault(run["run"]["code_version"], run["path"])
    if len(versions) > 1:
        (a, first), (b, second) = list(versions.items())[:2]
        problems.append(f"{first} and {second} were made by different code versions ({a}, {b})")
    sets: dict[str, dict[str, str]] = {}
    for run in runs:
        recorded = run["run"].get("configuration_sets")
        for scenario, digest in (recorded.items() if isinstance(recorded, dict) else ()):
            sets.setdefault(str(scenario), {}).setdefault(str(digest), run["path"])
    for scenario, paths in sets.items():
        if len(paths) > 1:
            first, second = list(paths.values())[:2]
            problems.append(f"{first} and {second} were evaluated on different {scenario} configuration sets")
    return problems


def _seat(frame: pd.DataFrame) -> list[str]:
    """The column that tells a victim's disruptors apart by seat (a cooperative team has one per member), where
    the runs have it (those written before it existed had one disruptor per victim and seed)."""
    if SEAT in frame.columns:
        frame[SEAT] = frame[SEAT].fillna("")
        return [SEAT]
    return []


def load_results(paths: list[Path], allow_mixed: bool = False) -> Results:
    """Every run under `paths`, combined by kind; ReportError naming the file on bad input, and naming the runs
    if they were made by different code versions or on different configuration sets (unless `allow_mixed`)."""
    results = Results()
    episodes, curves, finals, training, stress = [], [], [], [], []
    trained: set[str] = set()
    for given in paths:
        runs = find_runs(Path(given))
        if not runs:
            raise ReportError(f"no cross-play, disruption, stress or training results under {given}")
        for directory in runs:
            kind = run_kind(directory)
            provenance = read_json(directory / RUN)
            results.runs.append({"path": str(directory), "kind": kind, "run": provenance})
            if kind == "crossplay":
                episodes.append(read_csv(episodes_file(directory)))
                # training curves of the population's checkpoints, where they were trained in place
                for member in provenance.get("population", []):
                    label = str(member.get("checkpoint", ""))
                    checkpoint = Path(label_path(label))
                    if (checkpoint / TRAINING_CURVE).is_file() and str(checkpoint) not in trained:
                        trained.add(str(checkpoint))
                        training.append(_training_rows(checkpoint, label))
            elif kind == "disrupt":
                if (directory / CURVES).is_file():
                    curves.append(read_csv(directory / CURVES))
                if (directory / FINAL).is_file():
                    finals.append(read_csv(directory / FINAL))
            elif kind == "stress":
                stress.append(read_csv(directory / STRESS))
            elif str(directory) not in trained:
                trained.add(str(directory))
                training.append(_training_rows(directory, Path(relative_path(directory)).as_posix()))
    results.mixed = mixed_runs(results.runs)
    if results.mixed and not allow_mixed:
        raise ReportError(f"{results.mixed[0]}; report them separately, or pass --allow-mixed to report them "
                          "together")
    crossplay_settings = {json.dumps({k: run["run"].get("settings", {}).get(k) for k in COMPARABLE})
                          for run in results.runs if run["kind"] == "crossplay"}
    if len(crossplay_settings) > 1:
        raise ReportError(f"the cross-play runs were evaluated with different settings ({', '.join(COMPARABLE)}); "
                          "report them separately")
    if len(episodes) == 1:
        results.episodes = episodes[0]
    elif episodes:
        results.episodes = combined_categories(episodes, LABELS).drop_duplicates(
            ["env", "normal_sha256", "adversary_sha256", "config"], ignore_index=True)
    if curves:
        frame = pd.concat(curves, ignore_index=True)
        results.curves = frame.drop_duplicates(["env", "victim_sha256", "disruptor_seed", *_seat(frame), "episode"],
                                               ignore_index=True)
    if finals:
        frame = pd.concat(finals, ignore_index=True)
        results.final = frame.drop_duplicates(["env", "victim_sha256", "disruptor_seed", *_seat(frame)],
                                              ignore_index=True)
    if training:
        results.training = pd.concat(training, ignore_index=True)
    if stress:  # a result that appears twice (the same threat, strength, teams and configuration) counts once
        results.stress = combined_categories(stress, STRESS_LABELS).drop_duplicates(
            ["env", "variant", "side", "strength", "normal_sha256", "adversary_sha256", "config"], ignore_index=True)
    return results


def combined_categories(frames: list[pd.DataFrame], labels: list[str]) -> pd.DataFrame:
    """The frames one after another, each label column one categorical over all their categories, sorted (the
    order strings would have). Labels stay codes of a byte or two per row: as strings, a record's tens of
    millions of stress episodes would not fit in memory."""
    frames = [frame.copy(deep=False) for frame in frames]
    for column in labels:
        if all(column in frame for frame in frames):
            categories = union_categoricals([frame[column].astype("category") for frame in frames],
                                            sort_categories=True).categories
            for frame in frames:
                frame[column] = pd.Categorical(frame[column], categories=categories)
    return pd.concat(frames, ignore_index=True) if len(frames) > 1 else frames[0]


def export_episodes(run: Path, out: Path) -> Path:
    """A cross-play run's episodes as CSV at `out`; ReportError if `run` is not a cross-play run."""
    if run_kind(run) != "crossplay":
        raise ReportError(f"{run} is not a cross-play run (no {EPISODES} in it)")
    write_csv(read_csv(episodes_file(run)), out)
    return out


def matrix_episodes(directory: Path) -> pd.DataFrame:
    """A cross-play run's matrix.csv as episodes of one configuration each, every cell's mean over its
    configurations: for a run whose per-episode file is not at hand (the record's committed matrix). A
    checkpoint's label stands for its weights' digest."""
    frame = read_csv(directory / MATRIX)
    return frame.assign(config=0, normal_sha256=frame["normal_checkpoint"].astype(str),
                        adversary_sha256=frame["adversary_checkpoint"].astype(str))[EPISODE_COLUMNS]


def load_crossplay(paths: list[Path], allow_mixed: bool = False) -> Results:
    """`load_results`, where a folder holding only a cross-play's matrix.csv counts as a cross-play run of cell
    means (`matrix_episodes`); ReportError if no cross-play results are among `paths`, or if cell means and
    per-episode results are mixed."""
    matrices = [Path(p) for p in paths
                if Path(p).is_dir() and run_kind(Path(p)) is None and (Path(p) / MATRIX).is_file()]
    others = [Path(p) for p in paths if Path(p) not in matrices]
    results = load_results(others, allow_mixed) if others else Results()
    if matrices:
        if results.episodes is not None:
            raise ReportError(f"{matrices[0]} holds cell means only ({MATRIX}) and other runs hold episodes; rate "
                              "them separately")
        results.episodes = pd.concat([matrix_episodes(p) for p in matrices], ignore_index=True)
        results.runs += [{"path": str(p), "kind": "crossplay", "run": read_json(p / RUN)} for p in matrices]
    if results.episodes is None:
        raise ReportError(f"no cross-play results under {', '.join(map(str, paths))}: ratings need a cross-play "
                          f"run ({EPISODES}, or its {MATRIX})")
    return results
