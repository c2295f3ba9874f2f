"""Disruptive adversaries (section 5, Figure 3): a new adversary trained from scratch against a frozen normal team.

As the paper builds them: (1) the victim's normal agents are fixed; (2) the disruptor's reward is minus the
normal team's reward, so the game is zero-sum; (3) the disruptor learns with DDPG (a local critic
Q(o_adv, a_adv)), with the paper's training configuration unless told otherwise. The victim acts as in
evaluation, with Gumbel-softmax samples (softmax of its logits under `deterministic`).

The learning curve is the frozen team's mean return on the first `configs` fixed configurations, measured with
the cross-play evaluator (same noise streams, so every point is comparable with a cross-play cell) before any
training (episode 0) and every `eval_every` disruptor episodes; the final point uses all 2500.

Stopping: at `episodes`, or earlier by this convergence rule when `patience` > 0: stop at an evaluation point
once `patience` consecutive points have not brought the normal reward below its lowest value so far by more
than `tolerance` (return units). The disruptor is a minimiser, so "no new low" is what convergence means here.

A disruptor is a training run (`agents.rollout`, its seeding included) whose normal team is frozen: the victim's
actors act, and only the disruptor's agents are stored and updated. `run` is a whole `arena disrupt`: every
victim against every seed, as cached jobs, and the tables, checkpoints and run.json it writes. The jobs not in
the cache train as batches (`Disruptors`: every disruptor of a scenario and network size, up to
`Execution.batch` per process, the victims stacked one per run), each disruptor's results its lone run's.

Which agents a disruptor plays is `tournaments.seating.disrupted_seats`: the adversary team in a mixed scenario;
in a cooperative one (no adversary) one member of the team, each seat in turn, a disruptor run per seat, against
the victim's other members, frozen. Its reward is minus the team's reward, the mean over every seat, its own
included, as the evaluation scores the team.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, NamedTuple, Protocol

import pandas as pd
import torch
from torch import Tensor
from torch.nn import functional

from agents.checkpoint import Checkpoint, checkpoint_meta, write_checkpoint
from agents.learner import Hyperparameters, Learner
from agents.rollout import Rollout
from agents.teams import TeamPolicy
from arena.configs import SET_SIZE, load
from arena.devices import device_setting
from arena.envs import BatchedEnv
from arena.errors import SettingsError
from arena.files import check_directory, relative_path, write_csv, write_json
from arena.locks import output_folder
from arena.profiles import profile_setting
from arena.settings import setting
from tournaments import population
from tournaments.caching import cached, code_version
from tournaments.evaluation import EpisodeReturns, EvaluationSettings, evaluate
from tournaments.population import Member
from tournaments.provenance import provenance
from tournaments.scheduling import Execution, Job, ProgressWatch, run_job_batches
from tournaments.seating import disrupted_seats, disruption_teams, seat_folder

CURVE_COLUMNS = ["episode", "normal_reward", "adversary_reward", "configs", "update_rounds", "wall_time_s"]


@dataclass(frozen=True)
class DisruptSettings:
    """Everything besides the victim and the seed that determines a disruptor run."""

    episodes: int = setting(20_000, "Disruptor training episodes.")
    eval_every: int = setting(1000, "Disruptor episodes between learning-curve points.")
    configs: int = setting(SET_SIZE, f"Fixed configurations behind each curve point (the final point always uses "
                                     f"all {SET_SIZE}).")
    num_envs: int = setting(100, "Parallel training worlds.")
    patience: int = setting(0, "Stop once this many curve points bring no new low of the normal reward (beyond "
                               "--tolerance); 0 trains for --episodes.")
    tolerance: float = setting(0.0, "Improvement in return units that counts as a new low.")
    deterministic: bool = setting(False, "The victim acts with softmax(logits), not samples.")
    noise_seed: int = setting(0, "Seed of the evaluation's Gumbel noise streams.")
    profile: str = profile_setting()
    device: str = device_setting()
    hp: Hyperparameters = field(default_factory=Hyperparameters)

    def __post_init__(self) -> None:
        for name in ("episodes", "eval_every", "num_envs"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise SettingsError(f"{name.replace('_', '-')} must be a positive integer, got {value!r}")
        if self.patience < 0 or self.tolerance < 0:
            raise SettingsError("patience and tolerance must be zero or positive")
        self.evaluation(self.configs)  # validates configs, profile, device

    def evaluation(self, count: int) -> EvaluationSettings:
        return EvaluationSettings(count=count, deterministic=self.deterministic, noise_seed=self.noise_seed,
                                  profile=self.profile, device=self.device)

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "hp": self.hp.as_dict()}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> DisruptSettings:
        hp = dict(values["hp"])
        return cls(**{**values, "hp": Hyperparameters(**{**hp, "hidden": tuple(hp["hidden"])})})


class LearnerTeam:
    """Run `run`'s live disruptor actors as an evaluator team: that run's rows of the stacked actors, evaluated
    as its lone run evaluates them."""

    outputs_actions = False

    def __init__(self, learner: Learner, run: int = 0, width: int | None = None) -> None:
        """`width`: the scenario's action width, where it is wider than the learned agents' (the evaluator masks
        every agent's padding)."""
        self.learner = learner
        self.agents = list(learner.spec.agents)
        self.discrete_agents: list[str] = []  # learners act with Box actions
        n = learner.spec.num_agents
        self.actors = learner.actors.members(slice(run * n, (run + 1) * n))
        self.extra = 0 if width is None else width - learner.spec.action_width

    def logits(self, obs: dict[str, Tensor]) -> Tensor:
        logits = self.actors(self.learner.pad_observations(obs)[None].transpose(1, 2).flatten(0, 1))
        return functional.pad(logits, (0, self.extra)) if self.extra else logits


def zero_sum(env: BatchedEnv, rewards: Mapping[str, Tensor], learners: int) -> Tensor:
    """Every disruptor agent's reward: minus the normal team's, (B, learners)."""
    return (-env.team_reward(rewards))[:, None].expand(-1, learners)


class Disruptors(Rollout):
    """K disruptor runs as one batch (`agents.rollout.Rollout`): each a rollout of the disruptor's `agents`
    (default: the scenario's first `disrupted_seats`, in a mixed scenario its adversary team) with DDPG against
    its own frozen victim's other normal agents, the victims stacked one per run. The victims must share the
    scenario and network size."""

    def __init__(self, victims: Sequence[Checkpoint], seeds: Sequence[int], settings: DisruptSettings,
                 agents: Sequence[str] | None = None) -> None:
        spec = victims[0].spec
        agents = tuple(agents) if agents is not None else disrupted_seats(spec)[0]
        learners = len(agents)
        frozen = [agent for agent in spec.normal_team if agent not in agents]
        self.victims = [TeamPolicy(victim, "normal", device=settings.device, only=frozen) for victim in victims]
        super().__init__(spec, [dict.fromkeys(agents, "ddpg")] * len(victims),
                         [replace(settings.hp, hidden=victim.hidden) for victim in victims],  # one size per victim
                         list(seeds), settings.num_envs, settings.profile, settings.device, frozen=self.victims,
                         deterministic_frozen=settings.deterministic,
                         objective=lambda env, rewards: zero_sum(env, rewards, learners))
        self.victim_checkpoints, self.seeds, self.settings = list(victims), list(seeds), settings
        self.teams = [LearnerTeam(self.learner, run, spec.action_width) for run in range(len(victims))]

    def evaluate(self, run: int, count: int) -> EpisodeReturns:
        return evaluate(self.spec.name, *disruption_teams(self.spec, self.victims[run], self.teams[run]),
                        self.settings.evaluation(count))

    def checkpoint_meta(self, run: int, wall_time: float) -> dict[str, Any]:
        victim = self.victim_checkpoints[run]
        algorithms = {agent.name: agent.algorithm for agent in victim.agents}
        algorithms.update(dict.fromkeys(self.learned, "ddpg"))
        origin = {"disruptor": {"victim_sha256": victim.sha256, "victim_checkpoint": str(victim.path),
                                "victim_algo": victim.algorithm("normal"), "agents": self.learned,
                                "settings": self.settings.as_dict()}}
        meta = checkpoint_meta(self.spec, self.settings.profile, algorithms, victim.hidden,
                               self.learner.hps[run].as_dict(), origin, self.episodes, self.seeds[run], wall_time)
        imported = {agent: record for agent, record in victim.meta.get("imported", {}).items()
                    if agent in self.victims[run].agents}  # an imported victim's labels and outputs stay with it
        return {**meta, "imported": imported} if imported else meta

    def actor_tensors(self, run: int) -> dict[str, Tensor]:
        """A complete checkpoint: the victim's normal actors as they were and the disruptor's actors."""
        tensors = {name: tensor for name, tensor in self.victim_checkpoints[run].tensors.items()
                   if name.split(".")[1] in self.victims[run].agents}
        return {**tensors, **self.learner.actor_tensors(run)}


def converged(points: list[float], patience: int, tolerance: float) -> bool:
    """The convergence rule of the module docstring, on the normal rewards of the curve so far."""
    if patience < 1 or len(points) <= patience:
        return False
    best_before = min(points[:-patience])
    return min(points[-patience:]) >= best_before - tolerance


def train_disruptor(key: dict[str, Any], victim: Checkpoint,
                    progress: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """The cached job: one disruptor run against `victim`, its learning curve, final evaluation and weights."""
    return train_disruptors([key], [victim], [progress])[0]


def train_disruptor_batch(kwargs: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """A batch of `train_disruptor` jobs (their keyword arguments) trained as one; their results, in order."""
    return train_disruptors([k["key"] for k in kwargs], [k["victim"] for k in kwargs],
                            [k["progress"] for k in kwargs])


def train_disruptors(keys: Sequence[dict[str, Any]], victims: Sequence[Checkpoint],
                     progress: Sequence[Callable[[dict[str, Any]], None] | None]) -> list[dict[str, Any]]:
    """Disruptor runs of one scenario, settings and network size trained as one batch (`Disruptors`), each
    run's result that of `train_disruptor` alone."""
    settings = DisruptSettings.from_dict(keys[0]["settings"])
    runs = Disruptors(victims, [key["seed"] for key in keys], settings, keys[0]["agents"])
    return train_frozen_runs(runs, settings, progress)


class FrozenRuns(Protocol):
    """A batch of runs that learn against frozen teams (disruptors, `tournaments.traitors`), as
    `train_frozen_runs` trains them: a `Rollout` that can evaluate each run's frozen team against its learners
    and give each run's complete checkpoint."""

    runs: int
    episodes: int
    update_rounds: int

    def run_batch(self, episodes: int) -> Tensor: ...

    def evaluate(self, run: int, count: int) -> EpisodeReturns: ...

    def checkpoint_meta(self, run: int, wall_time: float) -> dict[str, Any]: ...

    def actor_tensors(self, run: int) -> dict[str, Tensor]: ...


def train_frozen_runs(runs: FrozenRuns, settings: DisruptSettings,
                      progress: Sequence[Callable[[dict[str, Any]], None] | None]) -> list[dict[str, Any]]:
    """Train every run of the batch with its learning curve (the module docstring's), each run's result that of
    the run alone: a run that stops early (the convergence rule) keeps the result it had then, while its rows go
    on computing with the others'."""
    started = time.perf_counter()
    curves: list[dict[str, list[float]]] = [{column: [] for column in CURVE_COLUMNS} for _ in range(runs.runs)]
    results: list[dict[str, Any] | None] = [None] * runs.runs

    def report_progress(run: int) -> None:  # the episodes so far and the latest curve point
        if (report := progress[run]) is not None:
            report({"episode": runs.episodes, "total": settings.episodes,
                    "normal_reward": curves[run]["normal_reward"][-1]})

    def record(run: int, returns: EpisodeReturns) -> None:
        row = {"episode": runs.episodes, "normal_reward": float(returns.normal.mean()),
               "adversary_reward": float(returns.adversary.mean()), "configs": len(returns.config),
               "update_rounds": runs.update_rounds, "wall_time_s": round(time.perf_counter() - started, 3)}
        for column in CURVE_COLUMNS:
            curves[run][column].append(row[column])
        report_progress(run)

    def result(run: int, returns: EpisodeReturns, stopped_early: bool) -> dict[str, Any]:
        wall_time = time.perf_counter() - started
        return {
            "curve": curves[run],
            "final": {"config": returns.config, "normal_reward": returns.normal,
                      "adversary_reward": returns.adversary},
            "episodes": runs.episodes,
            "converged": stopped_early,
            "update_rounds": runs.update_rounds,
            "wall_time_s": wall_time,
            # copies: the stacked weights they view go on training while other runs of the batch continue
            "tensors": {name: tensor.cpu().numpy().copy() for name, tensor in runs.actor_tensors(run).items()},
            "meta": runs.checkpoint_meta(run, wall_time),
        }

    for run in range(runs.runs):  # episode 0: the victim against an untrained disruptor
        record(run, runs.evaluate(run, settings.configs))
    while any(done is None for done in results):
        live = [run for run, done in enumerate(results) if done is None]
        next_point = min((runs.episodes // settings.eval_every + 1) * settings.eval_every, settings.episodes)
        while runs.episodes < next_point:
            runs.run_batch(min(settings.num_envs, next_point - runs.episodes))
            for run in live:
                report_progress(run)
        end = runs.episodes >= settings.episodes
        for run in live:
            returns = runs.evaluate(run, settings.configs)
            early = not end and converged([*curves[run]["normal_reward"], float(returns.normal.mean())],
                                          settings.patience, settings.tolerance)
            if (end or early) and len(returns.config) < SET_SIZE:  # the final point always uses every config
                returns = runs.evaluate(run, SET_SIZE)
            record(run, returns)
            if end or early:
                results[run] = result(run, returns, early)
    return [done for done in results if done is not None]


# ---- runs over a population -------------------------------------------------------------------------------


def run_key(victim: Member, seed: int, settings: DisruptSettings, agents: Sequence[str] | None = None
            ) -> dict[str, Any]:
    """What determines a disruptor run, and so its cache entry; `agents`: the disruptor's (default: the
    scenario's first `disrupted_seats`)."""
    agents = agents if agents is not None else disrupted_seats(victim.checkpoint.spec)[0]
    return {"job": "disruptor", "scenario": victim.scenario, "victim_sha256": victim.sha256, "seed": seed,
            "agents": list(agents), "configs_sha256": load(victim.scenario).sha256, "settings": settings.as_dict(),
            "code_version": code_version()}


class RunId(NamedTuple):
    scenario: str
    victim: str  # the label of the victim's checkpoint in the population
    seed: int  # the disruptor's seed
    agents: tuple[str, ...]  # the disruptor's agents (`tournaments.seating.disrupted_seats`)


def disruptor_jobs(victims: list[Member], seeds: Sequence[int], settings: DisruptSettings, cache: str | Path,
                   progress: Callable[[RunId], Any] | None = None) -> list[Job[RunId]]:
    """One job per victim and disruptor seed; `progress(run id)` gives each job its progress callback."""
    function = cached(train_disruptor, cache, ignore=["victim", "progress"])
    jobs = []
    for victim in victims:
        for agents in disrupted_seats(victim.checkpoint.spec):
            for seed in seeds:
                run_id = RunId(victim.scenario, victim.label, seed, agents)
                jobs.append(Job(run_id, function, {"key": run_key(victim, seed, settings, agents),
                                                   "victim": victim.checkpoint,
                                                   "progress": progress(run_id) if progress else None}))
    return jobs


def batch_group(job: Job[RunId]) -> tuple[str, tuple[str, ...], tuple[int, ...]]:
    """The disruptors that can train as one batch: those of a scenario and seat against victims of one network
    size."""
    return job.id.scenario, job.id.agents, tuple(job.kwargs["victim"].hidden)


def curves_table(victims: Mapping[RunId, Member], results: Mapping[RunId, Any]) -> pd.DataFrame:
    frames = []
    for run_id, result in results.items():
        victim = victims[run_id]
        frame = pd.DataFrame(result["curve"])
        frame.insert(0, "env", victim.scenario)
        frame.insert(1, "victim_checkpoint", victim.label)
        frame.insert(2, "victim_algo", victim.algorithm("normal"))
        frame.insert(3, "disruptor_seed", run_id.seed)
        frame.insert(4, "victim_sha256", victim.sha256)
        frame.insert(5, "disruptor_agents", "+".join(run_id.agents))
        frames.append(frame)
    return pd.concat(frames, ignore_index=True)


def final_tables(victims: Mapping[RunId, Member], results: Mapping[RunId, Any]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(one row per run: the normal reward before and after disruption and the gap; one row per run and
    final configuration)."""
    summary, episodes = [], []
    for run_id, result in results.items():
        victim = victims[run_id]
        ids = {"env": victim.scenario, "victim_checkpoint": victim.label, "victim_algo": victim.algorithm("normal"),
               "disruptor_seed": run_id.seed, "disruptor_agents": "+".join(run_id.agents)}
        curve, final = result["curve"], result["final"]
        summary.append({**ids, "victim_sha256": victim.sha256, "episodes": result["episodes"],
                        "converged_early": result["converged"], "initial_normal_reward": curve["normal_reward"][0],
                        "final_normal_reward": float(final["normal_reward"].mean()),
                        "gap": curve["normal_reward"][0] - float(final["normal_reward"].mean()),
                        "final_configs": len(final["config"]), "wall_time_s": round(result["wall_time_s"], 3)})
        episodes.append(pd.DataFrame({**ids, "config": final["config"], "normal_reward": final["normal_reward"],
                                      "adversary_reward": final["adversary_reward"]}))
    return pd.DataFrame(summary), pd.concat(episodes, ignore_index=True)


def write_disruptor(directory: Path, result: dict[str, Any]) -> None:
    write_checkpoint(directory, {name: torch.from_numpy(array) for name, array in result["tensors"].items()},
                     result["meta"])


def disruptor_folder(victim: Member, run_id: RunId) -> Path:
    """Where a disruptor's checkpoint goes below the output folder."""
    return (Path("disruptors") / victim.scenario / f"{victim.algorithm('normal')}-{victim.sha256[:12]}"
            / seat_folder(victim.checkpoint.spec, run_id.agents) / f"seed-{run_id.seed}")


@dataclass(frozen=True)
class RunUpdate:
    """A disruptor run on its way: `episode` of `total` episodes, the latest curve point's normal reward."""

    run: RunId
    victim_algo: str
    episode: int
    total: int
    normal_reward: float


@dataclass(frozen=True)
class RunsDone:
    """`finished` of `total` runs, `cached` of them from the cache; `last` the run just finished (None in the
    first report) and its final normal reward."""

    finished: int
    total: int
    cached: int
    last: RunId | None
    final_normal_reward: float | None


@dataclass(frozen=True)
class Outcome:
    out: Path
    final: pd.DataFrame  # final.csv
    table: pd.DataFrame  # `victim_table`: per scenario and victim algorithm
    runs: int
    cached: int


def victim_table(final: pd.DataFrame) -> pd.DataFrame:
    """Per scenario and victim algorithm: victims, runs, and the mean normal reward before, after and the gap."""
    grouped = final.groupby(["env", "victim_algo"], sort=False)
    return grouped.agg(victims=("victim_sha256", "nunique"), runs=("victim_sha256", "size"),
                       before=("initial_normal_reward", "mean"), after=("final_normal_reward", "mean"),
                       gap=("gap", "mean")).reset_index()


def run(victim: str, paths: Sequence[str | Path], seeds: Sequence[int], settings: DisruptSettings, out: str | Path,
        scenarios: Sequence[str] | None = None, execution: Execution | None = None,
        progress: Callable[[RunsDone], None] | None = None,
        run_progress: Callable[[RunUpdate], None] | None = None) -> Outcome:
    """`arena disrupt`: a disruptor per victim (see `population.victims`) and seed; curves.csv, final.csv,
    final_episodes.csv, run.json and every disruptor's checkpoint in `out`.

    Bad input raises before any work; an interrupted run keeps its finished runs in the cache, and the same
    call continues from them. `progress` hears of every finished run, `run_progress` of the runs on their way
    (from a thread that watches the workers)."""
    out, execution = Path(out), execution or Execution()
    if not seeds or min(seeds) < 0:
        raise SettingsError(f"disruptor seeds must be zero or positive, got {list(seeds)}")
    check_directory(out)
    victims = population.victims(victim, paths, scenarios)
    for member in victims:
        if member.checkpoint.models:
            raise SettingsError(f"{member.label}: its normal team runs as ONNX graphs in onnxruntime; a disruptor "
                             "trains against stacked weights, which `arena import onnx` makes of plain MLPs")
    by_label = {m.label: m for m in victims}
    started = time.perf_counter()

    def relay(run_id: RunId, update: dict[str, Any]) -> None:
        if run_progress is not None:
            run_progress(RunUpdate(run_id, by_label[run_id.victim].algorithm("normal"), **update))

    results: dict[RunId, Any] = {}
    with output_folder(out), ProgressWatch(relay) as watch:  # another run writing to `out` is refused at once
        jobs = disruptor_jobs(victims, seeds, settings, execution.cache, watch.callback if run_progress else None)
        done = RunsDone(0, len(jobs), 0, None, None)
        if progress is not None:
            progress(done)
        for run_id, result, computed in run_job_batches(jobs, execution, batch_group, train_disruptor_batch):
            results[run_id] = result
            done = RunsDone(done.finished + 1, done.total, done.cached + (not computed), run_id,
                            float(result["final"]["normal_reward"].mean()))
            if progress is not None:
                progress(done)
        by_id = {run_id: by_label[run_id.victim] for run_id in results}
        write_csv(curves_table(by_id, results), out / "curves.csv")
        summary, final_episodes = final_tables(by_id, results)
        write_csv(summary, out / "final.csv")
        write_csv(final_episodes, out / "final_episodes.csv")
        for run_id, result in results.items():
            write_disruptor(out / disruptor_folder(by_id[run_id], run_id), result)
        write_json(provenance(sorted({m.scenario for m in victims}), settings=settings.as_dict(), runs=len(results),
                              cached=done.cached, wall_time_s=round(time.perf_counter() - started, 3),
                              cache=relative_path(execution.cache),
                              victims=[{"checkpoint": m.label, "scenario": m.scenario, "sha256": m.sha256,
                                        "algo": m.algorithm("normal")} for m in victims], seeds=list(seeds)),
                   out / "run.json")
    return Outcome(out, summary, victim_table(summary), len(results), done.cached)
