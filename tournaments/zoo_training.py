"""Regenerating the model zoo from its plan: every member trained, M3DDPG's alpha chosen by a rule fixed in advance.

The plan (`ZooPlan`) is scenarios x algorithms x seeds at the paper's budget, plus the alpha-selection and
alpha-sensitivity runs. It runs in two stages:

1. MADDPG and DDPG members, and the selection runs: M3DDPG on both sides for every alpha of the paper's grid
   {0.1, 0.01, 0.001}, with selection seeds that are not the zoo's;
2. once a scenario's selection runs and the MADDPG members they are scored against are done, its alpha is
   chosen (`select_alpha`); its M3DDPG members are trained with it, and its alpha-sensitivity members (M3DDPG
   at the grid's other alphas, `sensitivity_seeds`) with those. A scenario whose alpha is already chosen trains
   them beside the first stage.

A plan may grow: a zoo built from a plan is extended by a plan that differs only in more seeds or more
sensitivity seeds (`ZooPlan.extends`); anything else is refused, since the members already there would not be
the new plan's.

The selection rule (`select_alpha`, written down before any selection run finished): each selection run plays
against every MADDPG zoo member of its scenario among the selection-opponent seeds (the shipped zoo's: 0, 1, 2),
in both roles, on held-out configurations drawn exactly like the fixed 2500 (mpe2's `reset(seed=s)`) but from
seeds that the fixed sets never use (10,000 onwards), with Gumbel-noise seed 1 (the tournaments use 0). A run's
score is its normal team's mean return against the MADDPG adversaries minus the MADDPG normal teams' mean return
against its adversary: both in the normal team's reward, so the score is Figure 2's gap (Minimax vs MA minus MA
vs Minimax) measured on data Figure 2 never sees. An alpha's score is the mean over its selection runs; the
highest wins, a tie going to the smaller alpha.

A member trains in the work folder (`runs/zoo/<member path>`), resuming from its training state if it was
interrupted, and is copied into the zoo (actors, metadata and curve: `agents.model_zoo.add_member`) the moment
it finishes, so every finished member survives a stop; its training state is then deleted. Members that can
share a batch (`agents.training.batch_problem`: same scenario, world, network and batch sizes) train as one, up
to `Execution.batch` per process (`agents.training.train_runs`); a member's numbers are its lone run's, so its
manifest command stays the one that reproduces it. Batches run in parallel on the tournaments' backends.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from agents.algorithms import ALGORITHMS
from agents.checkpoint import load_checkpoint
from agents.learner import Hyperparameters
from agents.model_zoo import ZOO_DIR, Entry, ZooError, add_member, member_dir, read_manifest
from agents.teams import TeamPolicy
from agents.training import STATE, STATE_META, Diverged, TrainConfig, batch_problem, train_runs
from arena.configs import SET_SIZE, ConfigSet
from arena.errors import SettingsError
from arena.files import atomic_write_bytes, write_csv
from arena.scenarios import NAMES
from arena.settings import setting
from tournaments.evaluation import EvaluationSettings, evaluate
from tournaments.scheduling import Execution, run_calls

PLAN = "plan.json"
SELECTION_SCORES = "alpha_selection.csv"  # one row per selection run, opponent and role
SELECTION = "alpha_selection.json"  # per scenario: the chosen alpha, every alpha's score, the held-out set
ALPHA_GRID = (0.1, 0.01, 0.001)  # the paper's grid (section 5)


@dataclass(frozen=True)
class ZooPlan:
    """What `arena zoo train` trains. The defaults are the shipped zoo's plan."""

    scenarios: tuple[str, ...] = setting(NAMES, "Scenarios, comma-separated.")
    algorithms: tuple[str, ...] = setting(("maddpg", "ddpg", "m3ddpg"), "Algorithms (each on both sides).")
    seeds: tuple[int, ...] = setting(tuple(range(10)), "Seeds of every zoo member.")
    alpha_grid: tuple[float, ...] = setting(ALPHA_GRID, "M3DDPG's alpha candidates (the paper's grid).")
    selection_seeds: tuple[int, ...] = setting((100, 101), "Seeds of the alpha-selection runs (not the zoo's).")
    selection_opponent_seeds: tuple[int, ...] = setting((0, 1, 2), "Seeds of the MADDPG members the selection "
                                                                   "runs are scored against (those among --seeds).")
    sensitivity_seeds: tuple[int, ...] = setting(tuple(range(5)), "Seeds of the alpha-sensitivity members: "
                                                                  "M3DDPG at the grid's other alphas.")
    selection_configs: int = setting(500, "Held-out configurations that score the selection runs.")
    selection_first_config: int = setting(10_000, "mpe2 reset seed of the first held-out configuration (the fixed "
                                                  "sets use 0-2499).")
    selection_noise_seed: int = setting(1, "Gumbel-noise seed of the selection scoring.")
    episodes: int = setting(60_000, "Training episodes of every member (the paper's budget).")
    num_envs: int = setting(100, "Parallel worlds per member (arena train's default).")
    profile: str = setting("mpe2", "World of training and selection: mpe2 or mpe-2018.")

    def __post_init__(self) -> None:
        unknown = sorted(set(self.scenarios) - set(NAMES)) or sorted(set(self.algorithms) - set(ALGORITHMS))
        if unknown:
            raise SettingsError(f"unknown scenario or algorithm {unknown[0]!r}; choose from {', '.join(NAMES)} and "
                             f"{', '.join(ALGORITHMS)}")
        for name in ("scenarios", "algorithms", "seeds", "alpha_grid", "selection_seeds", "selection_opponent_seeds",
                     "sensitivity_seeds"):
            values = getattr(self, name)
            if len(set(values)) != len(values) or (not values and name in ("scenarios", "algorithms", "seeds")):
                raise SettingsError(f"{name.replace('_', '-')} must list distinct values, got {values!r}")
        if not all(alpha > 0 for alpha in self.alpha_grid) or not 1 <= self.selection_configs <= SET_SIZE:
            raise SettingsError(f"alphas must be positive and selection-configs between 1 and {SET_SIZE}")
        if "m3ddpg" in self.algorithms and ("maddpg" not in self.algorithms or not self.alpha_grid
                                            or not self.selection_seeds):
            raise SettingsError("m3ddpg members need maddpg members, an alpha grid and selection seeds to choose alpha")
        if set(self.seeds) & set(self.selection_seeds) or set(self.sensitivity_seeds) & set(self.selection_seeds):
            raise SettingsError("selection seeds must differ from the zoo's seeds and the sensitivity seeds")
        if "m3ddpg" in self.algorithms and not set(self.selection_opponent_seeds) & set(self.seeds):
            raise SettingsError(f"no seed of selection-opponent-seeds {self.selection_opponent_seeds!r} is among the "
                             f"seeds {self.seeds!r}: the selection runs need MADDPG members to be scored against")
        if self.selection_first_config < SET_SIZE:  # the fixed sets are mpe2 seeds 0 .. SET_SIZE - 1
            raise SettingsError(f"held-out configurations must come from mpe2 seeds the fixed sets do not use "
                             f"(>= {SET_SIZE})")
        TrainConfig(self.scenarios[0], episodes=self.episodes, num_envs=self.num_envs, profile=self.profile)

    def as_dict(self) -> dict[str, object]:
        return {key: list(value) if isinstance(value, tuple) else value for key, value in asdict(self).items()}

    @classmethod
    def from_dict(cls, stored: dict[str, Any]) -> ZooPlan:
        """The plan a zoo's plan.json stores (`as_dict`). A field the stored plan predates has its value of then:
        no sensitivity seeds, the selection scored against all the plan's seeds."""
        unknown = sorted(set(stored) - {f.name for f in fields(cls)})
        if unknown:
            raise ZooError(f"a stored zoo plan with unknown fields {unknown}: written by another version of arena?")
        then = {"sensitivity_seeds": [], "selection_opponent_seeds": stored.get("seeds", []), **stored}
        values: dict[str, Any] = {key: tuple(value) if isinstance(value, list) else value
                                  for key, value in then.items()}
        return cls(**values)

    def extends(self, built: dict[str, Any]) -> bool:
        """Whether this plan is the plan a zoo was `built` from (its stored `as_dict`, read as `from_dict` reads
        it), or that plan with more seeds or sensitivity seeds."""
        old: dict[str, Any] = ZooPlan.from_dict(built).as_dict()
        new: dict[str, Any] = self.as_dict()
        grown = ("seeds", "sensitivity_seeds")
        return (all(old[key] == new[key] for key in new if key not in grown)
                and all(set(old[key]) <= set(new[key]) for key in grown))


@dataclass(frozen=True)
class MemberPlan:
    """One member to train: its zoo path, purpose and `arena train` settings."""

    scenario: str
    algo: str
    seed: int
    alpha: float | None
    purpose: str

    @property
    def path(self) -> str:
        if self.purpose in ("alpha-selection", "alpha-sensitivity"):
            return f"{self.purpose}/{self.scenario}/alpha-{self.alpha:g}/seed-{self.seed}"
        return f"{self.scenario}/{self.algo}/seed-{self.seed}"

    def config(self, plan: ZooPlan) -> TrainConfig:
        hp = Hyperparameters() if self.alpha is None else replace(Hyperparameters(), alpha=self.alpha)
        return TrainConfig(self.scenario, normal_algo=self.algo, adversary_algo=self.algo, seed=self.seed,
                           episodes=plan.episodes, num_envs=plan.num_envs, profile=plan.profile, hp=hp)

    def command(self, plan: ZooPlan) -> str:
        """The `arena train` command that trains this member alone, bit for bit."""
        alpha = "" if self.alpha is None else f" --alpha {self.alpha:g}"
        return (f"arena train --env {self.scenario} --algo {self.algo}{alpha} --seed {self.seed} "
                f"--episodes {plan.episodes} --num-envs {plan.num_envs} --profile {plan.profile}")


def zoo_members(plan: ZooPlan, algo: str) -> list[MemberPlan]:
    return [MemberPlan(s, algo, seed, None, "zoo") for s in plan.scenarios for seed in plan.seeds]


def first_stage(plan: ZooPlan) -> list[MemberPlan]:
    """MADDPG members first (the selection scores against them), then the selection runs, then the other
    algorithms' members."""
    maddpg = zoo_members(plan, "maddpg") if "maddpg" in plan.algorithms else []
    selection = [MemberPlan(s, "m3ddpg", seed, alpha, "alpha-selection") for s in plan.scenarios
                 for alpha in plan.alpha_grid for seed in plan.selection_seeds] if "m3ddpg" in plan.algorithms else []
    others = [m for algo in plan.algorithms if algo not in ("maddpg", "m3ddpg") for m in zoo_members(plan, algo)]
    return maddpg + selection + others


def second_stage(plan: ZooPlan, chosen: dict[str, float]) -> list[MemberPlan]:
    """The M3DDPG members of every scenario whose alpha has been chosen, then its alpha-sensitivity members."""
    if "m3ddpg" not in plan.algorithms:
        return []
    scenarios = [s for s in plan.scenarios if s in chosen]
    return ([MemberPlan(s, "m3ddpg", seed, chosen[s], "zoo") for s in scenarios for seed in plan.seeds]
            + [MemberPlan(s, "m3ddpg", seed, alpha, "alpha-sensitivity") for s in scenarios
               for alpha in plan.alpha_grid if alpha != chosen[s] for seed in plan.sensitivity_seeds])


def selection_needs(member: MemberPlan, plan: ZooPlan) -> bool:
    """Whether the alpha selection of the member's scenario waits for it: a selection run, or a MADDPG member the
    selection runs are scored against."""
    return member.purpose == "alpha-selection" or (
        member.purpose == "zoo" and member.algo == "maddpg" and member.seed in plan.selection_opponent_seeds)


def build_order(members: Sequence[MemberPlan], plan: ZooPlan) -> list[MemberPlan]:
    """The order members train in: what the alpha selection needs first (its runs and the MADDPG members they are
    scored against), then the zoo seed by seed over every scenario and algorithm, then the alpha-sensitivity
    members seed by seed; so a build stopped anywhere leaves every algorithm with the same seeds, give or take
    one. The order changes no member's numbers."""
    def key(member: MemberPlan) -> tuple[int, int, int]:
        stage = 0 if selection_needs(member, plan) else 2 if member.purpose == "alpha-sensitivity" else 1
        return stage, member.seed, plan.scenarios.index(member.scenario)
    return sorted(members, key=key)


def batches(members: Sequence[MemberPlan], plan: ZooPlan, size: int) -> list[list[MemberPlan]]:
    """The members in batches of at most `size` that can train as one, each member joining the first batch, in
    the order given, that it can share."""
    groups: list[list[MemberPlan]] = []
    for member in members:
        group = next((g for g in groups if len(g) < size and batch_problem(
            [m.config(plan) for m in (*g, member)], [m.path for m in (*g, member)]) is None), None)
        if group is None:
            groups.append([member])
        else:
            group.append(member)
    return groups


def finished(config: TrainConfig, work: Path) -> bool:
    """Whether `work` holds the finished run of `config` (its meta.json is written once, at the end); a run of
    other settings there is left to training, which refuses it."""
    try:
        training = json.loads((work / "meta.json").read_text())["training"]
    except (OSError, ValueError, KeyError):
        return False
    return {key: training.get(key) for key in config.as_dict()} == json.loads(json.dumps(config.as_dict()))


def train_members(configs: list[TrainConfig], works: list[Path]) -> tuple[list[Path], str | None]:
    """A worker's job: train (or finish) a batch of members in their work folders; the folders of those that
    finished and, if some diverged, why (the others finish all the same)."""
    try:
        return train_runs(configs, works, resume=True), None
    except Diverged as error:
        return [work for work in works if (work / "meta.json").exists()], str(error)


# ---- alpha selection -------------------------------------------------------------------------------------


def heldout_configs(scenario: str, plan: ZooPlan) -> ConfigSet:
    from arena.configs.reference import generate

    return generate(scenario, plan.selection_configs, start=plan.selection_first_config)


def selection_rows(scenario: str, plan: ZooPlan, entries: Sequence[Entry], zoo: Path) -> pd.DataFrame:
    """Every selection run of `scenario` against every MADDPG zoo member of the plan's selection-opponent seeds, in
    both roles, on the held-out set."""
    configs = heldout_configs(scenario, plan)
    settings = EvaluationSettings(count=len(configs), noise_seed=plan.selection_noise_seed, profile=plan.profile)
    opponents = [e for e in entries if e.env == scenario and e.algo == "maddpg" and e.purpose == "zoo"
                 and e.seed in plan.selection_opponent_seeds]
    runs = [e for e in entries if e.env == scenario and e.purpose == "alpha-selection"]
    rows = []
    for run in runs:
        candidate = load_checkpoint(member_dir(zoo, run.path))
        for opponent in opponents:
            maddpg = load_checkpoint(member_dir(zoo, opponent.path))
            for role, normal, adversary in (("normal", candidate, maddpg), ("adversary", maddpg, candidate)):
                returns = evaluate(scenario, TeamPolicy(normal, "normal"), TeamPolicy(adversary, "adversary"),
                                   settings, configs)
                rows.append({"env": scenario, "alpha": run.alpha, "selection_seed": run.seed,
                             "maddpg_seed": opponent.seed, "m3ddpg_role": role,
                             "normal_return": float(np.mean(returns.normal)), "configs": len(configs),
                             "m3ddpg_sha256": run.sha256, "maddpg_sha256": opponent.sha256})
    return pd.DataFrame(rows)


def select_alpha(rows: pd.DataFrame) -> tuple[float, dict[float, float]]:
    """The rule of the module docstring: (chosen alpha, every alpha's score)."""
    if not np.isfinite(rows["normal_return"].to_numpy()).all():
        bad = rows[~np.isfinite(rows["normal_return"].to_numpy())].iloc[0]
        raise ZooError(f"selection returns are not all finite (alpha {bad.alpha:g}, selection seed "
                       f"{bad.selection_seed}): a selection run diverged")
    per_run = rows.pivot_table(index=["alpha", "selection_seed"], columns="m3ddpg_role", values="normal_return",
                               aggfunc="mean")
    scores = (per_run["normal"] - per_run["adversary"]).groupby(level="alpha").mean()
    best = scores.max()
    chosen = min(alpha for alpha, score in scores.items() if score == best)
    return float(chosen), {float(alpha): float(score) for alpha, score in scores.items()}


def selections(zoo: Path = ZOO_DIR) -> dict[str, dict[str, Any]]:
    """The alpha chosen for each scenario so far, with the scores behind it."""
    path = zoo / SELECTION
    return json.loads(path.read_text()) if path.exists() else {}


def run_selection(scenario: str, plan: ZooPlan, zoo: Path = ZOO_DIR) -> float:
    """Score `scenario`'s selection runs, record the scores and the choice in the zoo, and return the alpha."""
    rows = selection_rows(scenario, plan, read_manifest(zoo), zoo)
    chosen, scores = select_alpha(rows)
    path = zoo / SELECTION_SCORES
    previous = pd.read_csv(path) if path.exists() else pd.DataFrame()
    kept = previous[previous["env"] != scenario] if len(previous) else previous
    write_csv(pd.concat([kept, rows], ignore_index=True), path)
    record = {**selections(zoo), scenario: {
        "alpha": chosen, "scores": {f"{alpha:g}": score for alpha, score in scores.items()},
        "heldout": {"first_seed": plan.selection_first_config, "configs": plan.selection_configs,
                    "sha256": heldout_configs(scenario, plan).sha256, "noise_seed": plan.selection_noise_seed}}}
    atomic_write_bytes(zoo / SELECTION, (json.dumps(record, indent=2, sort_keys=True) + "\n").encode())
    return chosen


# ---- the build ---------------------------------------------------------------------------------------------


def planned(plan: ZooPlan) -> int:
    """How many members `plan` has, M3DDPG's counted before their alpha is chosen."""
    later = len(plan.seeds) + (len(plan.alpha_grid) - 1) * len(plan.sensitivity_seeds)
    return len(first_stage(plan)) + len(plan.scenarios) * later * ("m3ddpg" in plan.algorithms)


def plan_progress(zoo: Path = ZOO_DIR) -> tuple[int, int, list[str]]:
    """The zoo against the plan it is built from (its plan.json): members there, members planned, and the paths
    still to train in build order (M3DDPG's only where the scenario's alpha is chosen)."""
    path = zoo / PLAN
    if not path.is_file():
        raise ZooError(f"{path}: no plan; a zoo gets one from its first `arena zoo train`")
    plan = ZooPlan.from_dict(json.loads(path.read_text()))
    done = {entry.path for entry in read_manifest(zoo)}
    chosen = {s: float(v["alpha"]) for s, v in selections(zoo).items()}
    todo = [m.path for m in build_order(first_stage(plan) + second_stage(plan, chosen), plan) if m.path not in done]
    return len(done), planned(plan), todo



@dataclass(frozen=True)
class BuildEvent:
    """What `build` reports: a member added to the zoo, or a scenario's alpha chosen."""

    kind: str  # "start", "member" (added to the zoo) or "alpha" (chosen for a scenario)
    scenario: str
    detail: str
    done: int
    total: int


def _train_all(members: Sequence[MemberPlan], plan: ZooPlan, work: Path, execution: Execution
               ) -> Iterator[tuple[MemberPlan, Path]]:
    """Every member trained (one whose training finished before a stop is taken as it is), yielded as its batch
    finishes; `Diverged` at the end names the members that diverged."""
    untrained = []
    for member in members:
        if finished(member.config(plan), work / member.path):
            yield member, work / member.path
        else:
            untrained.append(member)
    groups = batches(build_order(untrained, plan), plan, execution.batch)
    calls = [(train_members, ([m.config(plan) for m in group], [work / m.path for m in group])) for group in groups]
    diverged = []
    for index, (paths, why) in run_calls(calls, execution):
        by_folder = {work / m.path: m for m in groups[index]}
        for path in paths:
            yield by_folder[path], path
        if why is not None:
            diverged.append(why)
    if diverged:
        raise Diverged("; ".join(diverged))


def build(plan: ZooPlan, execution: Execution, zoo: Path = ZOO_DIR, work: Path = Path("runs/zoo"),
          progress: Callable[[BuildEvent], None] | None = None) -> list[Entry]:
    """Train what the zoo lacks of `plan` (skipping finished members, resuming interrupted ones) and return the
    manifest. The plan in effect is written to the zoo; a zoo built from another plan is refused."""
    plan_path = zoo / PLAN
    if plan_path.exists() and not plan.extends(json.loads(plan_path.read_text())):
        raise SettingsError(f"{plan_path}: the zoo was built from another plan; pass the same settings (more --seeds "
                         "or --sensitivity-seeds may be added), or build into another --zoo")
    zoo.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(plan_path, (json.dumps(plan.as_dict(), indent=2) + "\n").encode())
    chosen = {s: float(v["alpha"]) for s, v in selections(zoo).items()}
    done = {entry.path for entry in read_manifest(zoo)}
    total = planned(plan)
    count = len(done)

    def report(kind: str, scenario: str, detail: str) -> None:
        if progress is not None:
            progress(BuildEvent(kind, scenario, detail, count, total))

    def add(members: Sequence[MemberPlan]) -> None:
        nonlocal count
        for member, path in _train_all([m for m in members if m.path not in done], plan, work, execution):
            add_member(path, member.path, member.purpose, member.command(plan), zoo)
            for name in (STATE, STATE_META):  # a finished member's replay (up to ~0.6 GB) is no longer needed
                (path / name).unlink(missing_ok=True)
            done.add(member.path)
            count += 1
            report("member", member.scenario, member.path)

    report("start", "", f"{count} of {total} members already in {zoo}")
    add(first_stage(plan) + second_stage(plan, chosen))
    if "m3ddpg" in plan.algorithms:
        newly = {}
        for scenario in plan.scenarios:
            needed = [m.path for m in first_stage(plan) if m.scenario == scenario and selection_needs(m, plan)]
            if scenario not in chosen and all(path in done for path in needed):
                newly[scenario] = run_selection(scenario, plan, zoo)
                report("alpha", scenario, f"alpha {newly[scenario]:g}")
        add(second_stage(plan, newly))
    return read_manifest(zoo)
