"""The paper's findings as comparisons with intervals, decided by the rule of `results/reference/PLAN.md`.

Each comparison is a difference of two mean normal-team returns that the finding says is positive, with a 95%
interval. Cross-play comparisons use `statistics.run_difference`: a resample draws training runs with replacement
within each algorithm, and configurations, once for both sides of the difference, and a run's count weights both
of the teams it produced (a zoo member's normal team and its adversary come from one run, so they are one draw).
Disruption comparisons use `statistics.crossed_difference` over victims and disruptor seeds. A comparison *holds*
when its interval lies above zero, *fails* when it lies below, and is *undecided* otherwise; a finding holds in a
scenario when all its comparisons hold, fails when one fails, and is undecided otherwise. A comparison with no
interval (nothing observed at two levels: NaN bounds) is undecided.

- Figure 2 (M3DDPG paper): among the four cells of M3DDPG / MADDPG normal teams x adversaries, the highest is
  M3DDPG normal vs MADDPG adversary, the lowest MADDPG normal vs M3DDPG adversary.
- Figure 3: M3DDPG normal teams keep a higher return than MADDPG ones against disruptive adversaries, at the end
  of disruption and averaged over the learning curve (per disruptor run, then over runs).
- The MADDPG paper: MADDPG teams beat DDPG teams against the same opponents, as normal team (a higher return
  against the same adversaries) and as adversary (a lower return for the same normal teams).
- Sanity: every trained checkpoint's normal team beats a team of random actions (zero logits) against the same
  trained adversaries, and its adversary holds the same trained normal teams lower than a random adversary
  does (when the cross-play includes the `random` population).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from results.runs import ScenarioRuns
from results.statistics import Estimate, crossed_difference
from results.tables import factor_array

MA, MINIMAX, DDPG, RANDOM = "maddpg", "m3ddpg", "ddpg", "random"


@dataclass(frozen=True)
class Comparison:
    finding: str
    env: str
    what: str  # the difference, in words: "<first> minus <second>"
    estimate: Estimate

    @property
    def verdict(self) -> str:
        if self.estimate.low > 0:
            return "holds"
        return "fails" if self.estimate.high < 0 else "undecided"


def figure2(episodes: pd.DataFrame) -> list[Comparison]:
    comparisons = []
    for env, frame in episodes.groupby("env"):
        if not {MA, MINIMAX} <= set(frame.normal_algo) or not {MA, MINIMAX} <= set(frame.adversary_algo):
            continue
        games = ScenarioRuns(frame)
        pairs = [  # (finding, the cell claimed higher, the cell claimed lower)
            ("Figure 2: Minimax vs MA is the highest", (MINIMAX, MA), (MA, MA)),
            ("Figure 2: Minimax vs MA is the highest", (MINIMAX, MA), (MINIMAX, MINIMAX)),
            ("Figure 2: Minimax vs MA is the highest", (MINIMAX, MA), (MA, MINIMAX)),
            ("Figure 2: MA vs Minimax is the lowest", (MA, MA), (MA, MINIMAX)),
            ("Figure 2: MA vs Minimax is the lowest", (MINIMAX, MINIMAX), (MA, MINIMAX)),
            ("Figure 2: MA vs Minimax is the lowest", (MINIMAX, MA), (MA, MINIMAX)),
        ]
        for finding, first, second in pairs:
            estimate = games.difference(games.cell(*first), games.cell(*second))
            comparisons.append(Comparison(finding, str(env), f"{first[0]} vs {first[1]} minus {second[0]} vs "
                                                             f"{second[1]}", estimate))
    return comparisons


def maddpg_over_ddpg(episodes: pd.DataFrame) -> list[Comparison]:
    comparisons = []
    finding = "MADDPG beats DDPG head to head"
    for env, frame in episodes.groupby("env"):
        games = ScenarioRuns(frame)
        if {MA, DDPG} <= set(frame.normal_algo):
            estimate = games.difference(games.cell(MA, None), games.cell(DDPG, None))
            comparisons.append(Comparison(finding, str(env), "MADDPG normal minus DDPG normal, same adversaries",
                                          estimate))
        if {MA, DDPG} <= set(frame.adversary_algo):
            estimate = games.difference(games.cell(None, DDPG), games.cell(None, MA))
            comparisons.append(Comparison(finding, str(env), "normal return against DDPG minus against MADDPG "
                                                             "adversaries, same normal teams", estimate))
    return comparisons


def beats_random(episodes: pd.DataFrame) -> list[Comparison]:
    comparisons = []
    finding = "Sanity: every team beats random actions"
    for env, frame in episodes.groupby("env"):
        if RANDOM not in set(frame.normal_algo) or RANDOM not in set(frame.adversary_algo):
            continue
        games = ScenarioRuns(frame)
        for checkpoint in sorted(set(frame[frame.normal_algo != RANDOM].normal_checkpoint)):
            estimate = games.difference(games.cell(checkpoint, None, column="checkpoint"), games.cell(RANDOM, None))
            comparisons.append(Comparison(finding, str(env), f"{checkpoint} normal minus random normal, same "
                                                             "adversaries", estimate))
        for checkpoint in sorted(set(frame[frame.adversary_algo != RANDOM].adversary_checkpoint)):
            estimate = games.difference(games.cell(None, RANDOM),
                                        games.cell(None, checkpoint, column="checkpoint"))
            comparisons.append(Comparison(finding, str(env), f"normal return against a random adversary minus "
                                                             f"against {checkpoint}, same normal teams", estimate))
    return comparisons


def _per_run(frame: pd.DataFrame, value: str) -> dict[str, np.ndarray]:
    """Per victim algorithm: (victim checkpoints, disruptor seeds) of `value`."""
    return {algo: factor_array(runs, ["victim_sha256", "disruptor_seed"], value)
            for algo, runs in frame.groupby("victim_algo")}


def figure3(final: pd.DataFrame, curves: pd.DataFrame) -> list[Comparison]:
    comparisons = []
    averaged = curves.groupby(["env", "victim_sha256", "victim_algo", "disruptor_seed"], as_index=False)[
        "normal_reward"].mean()
    finding = "Figure 3: Minimax keeps a higher return against disruptive adversaries"
    for env in sorted(set(final.env)):
        for what, runs, value in (("at the end", final[final.env == env], "final_normal_reward"),
                                  ("averaged over the curve", averaged[averaged.env == env], "normal_reward")):
            per_run = _per_run(runs, value)
            if {MA, MINIMAX} <= set(per_run):
                estimate = crossed_difference(per_run[MINIMAX], per_run[MA], own_axes=2)
                comparisons.append(Comparison(finding, env, f"Minimax minus MA victims, {what}", estimate))
    return comparisons


def comparison_table(comparisons: list[Comparison]) -> pd.DataFrame:
    return pd.DataFrame([{"finding": c.finding, "env": c.env, "comparison": c.what, "difference": c.estimate.value,
                          "difference_low": c.estimate.low, "difference_high": c.estimate.high,
                          "verdict": c.verdict} for c in comparisons])


def verdicts(comparisons: list[Comparison]) -> pd.DataFrame:
    """Per finding and scenario: holds if all its comparisons hold, fails if one fails, else undecided."""
    table = comparison_table(comparisons)
    if table.empty:
        return pd.DataFrame(columns=["finding", "env", "verdict"])

    def decide(group: pd.Series) -> str:
        return "fails" if (group == "fails").any() else "holds" if (group == "holds").all() else "undecided"

    return table.groupby(["finding", "env"], sort=False)["verdict"].agg(decide).reset_index()
