"""The paper's findings as comparisons with intervals, and their verdicts: holds, fails, equivalent, undecided.

Each comparison is a difference of two mean normal-team returns that the finding says is positive. Cross-play
comparisons are over cross-run pairs (`results.runs`) with the run jackknife of `results.statistics`: a run's
two teams are deleted together, and whatever the two sides share is deleted once for both. Disruption
comparisons delete victims (with their disruptor seeds) within each victim algorithm, which for Figure 3 is
Welch's t-test on per-victim means.

A comparison, from its t interval (Satterthwaite's degrees of freedom):
- *holds* when its CONFIDENCE interval lies above zero, *fails* when it lies below (each a one-sided test at
  2.5%);
- otherwise *equivalent* when its EQUIVALENCE_CONFIDENCE (90%) interval lies inside plus or minus the margin (two
  one-sided tests at 5%), and *undecided* if not;
- *no interval* when nothing measures its spread (an algorithm with one run, a cell with no cross-run pairs).

A finding, in one scenario, from its k comparisons: it *holds* when every comparison holds (an intersection-union
test, at the comparisons' own level, no correction needed); it *fails* when Holm's procedure over the k
one-sided "fails" p-values rejects at least one at 2.5% (which is: the smallest p <= 0.025 / k); it is
*equivalent* when every comparison is equivalent (intersection-union again); otherwise undecided.

The margin (`margins`) is a fraction of the scenario's trained-versus-random gap: how much higher the trained
normal teams score than the random team against the same trained adversaries. Without the random population
in the cross-play there is no margin and no comparison is called equivalent.

Room (`room`): how far a team's algorithm can move the normal return at all, measured per scenario and role:
the normal side's is that same gap; the adversary side's, the trained normal teams' return against the random
adversary minus against the trained ones; the victims', their return before disruption minus the random
normal team's against the trained adversaries. A comparison's room is that of the roles it varies (summed
when it varies both); one whose room is under two margins, the width of the equivalence band, is flagged:
there "equivalent" says the scenario leaves no room, not that the algorithms behave alike.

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

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd

from arena.errors import SettingsError
from results.power import per_run_variance, runs_needed
from results.runs import ScenarioRuns, victim_cells
from results.statistics import (
    CONFIDENCE,
    EQUIVALENCE_CONFIDENCE,
    Cell,
    Estimate,
    RunDesign,
    no_interval,
    run_difference,
)

MA, MINIMAX, DDPG, RANDOM = "maddpg", "m3ddpg", "ddpg", "random"
VERDICTS = ("holds", "fails", "equivalent", "undecided", "no interval")
ONE_SIDED = (1 - CONFIDENCE) / 2


def check_margin(fraction: float) -> float:
    if not np.isfinite(fraction) or fraction <= 0:
        raise SettingsError(f"the equivalence margin must be a positive fraction of the trained-versus-random gap, "
                         f"got {fraction}")
    return fraction


def _mean(games: ScenarioRuns, cell: Cell) -> float:
    return float(np.nanmean(cell.values)) if games.has_pairs(cell) else float("nan")


def room(scenarios: Mapping[str, ScenarioRuns], final: pd.DataFrame | None = None) -> dict[str, dict[str, float]]:
    """Per scenario with the random team: how far each role's algorithm can move the normal return (module
    docstring), keyed "normal", "adversary" and (with disruption results) "victims"."""
    found: dict[str, dict[str, float]] = {}
    for env, games in scenarios.items():
        trained = _mean(games, games.cell(None, None))
        random_normal = _mean(games, games.cell(RANDOM, None)) if RANDOM in games.algorithms("normal") else np.nan
        random_adversary = (_mean(games, games.cell(None, RANDOM)) if RANDOM in games.algorithms("adversary")
                            else np.nan)
        rooms = {"normal": abs(trained - random_normal), "adversary": abs(random_adversary - trained)}
        if final is not None and (victims := final[final["env"] == env]).size:
            rooms["victims"] = abs(float(victims["initial_normal_reward"].mean()) - random_normal)
        found[str(env)] = {role: value for role, value in rooms.items() if np.isfinite(value)}
    return {env: rooms for env, rooms in found.items() if rooms}


def margins(scenarios: Mapping[str, ScenarioRuns], fraction: float) -> dict[str, float]:
    """Per scenario: `fraction` x (mean return of the trained normal teams against the trained adversaries -
    that of the random normal team against the same adversaries), the normal side's `room`; scenarios without
    the random team are left out."""
    check_margin(fraction)
    return {env: fraction * rooms["normal"] for env, rooms in room(scenarios).items() if "normal" in rooms}


@dataclass(frozen=True)
class Comparison:
    finding: str
    env: str
    what: str  # the difference, in words: "<first> minus <second>"
    estimate: Estimate
    margin: float = float("nan")
    varies: tuple[str, ...] = ()  # the roles whose algorithm differs between the two cells (see `room`)

    def room(self, rooms: Mapping[str, Mapping[str, float]]) -> float:
        found = rooms.get(self.env, {})
        return sum(found[r] for r in self.varies) if self.varies and all(r in found for r in self.varies) \
            else float("nan")

    @property
    def verdict(self) -> str:
        if not self.estimate.has_interval:
            return "no interval"
        low, high = self.estimate.interval(CONFIDENCE)
        if low > 0:
            return "holds"
        if high < 0:
            return "fails"
        if np.isfinite(self.margin):
            low, high = self.estimate.interval(EQUIVALENCE_CONFIDENCE)
            if -self.margin < low and high < self.margin:
                return "equivalent"
        return "undecided"


def _difference(games: ScenarioRuns, first: Cell, second: Cell, design: RunDesign | None = None) -> Estimate:
    if not games.has_pairs(first) or not games.has_pairs(second):
        return no_interval(float("nan"))
    return run_difference(first, second, design or games.design)


def figure2(scenarios: Mapping[str, ScenarioRuns], margin: Mapping[str, float] | None = None) -> list[Comparison]:
    comparisons = []
    for env, games in scenarios.items():
        if not {MA, MINIMAX} <= games.algorithms("normal") or not {MA, MINIMAX} <= games.algorithms("adversary"):
            continue
        cases = [  # (finding, the cell claimed higher, the cell claimed lower)
            ("Figure 2: Minimax vs MA is the highest", (MINIMAX, MA), (MA, MA)),
            ("Figure 2: Minimax vs MA is the highest", (MINIMAX, MA), (MINIMAX, MINIMAX)),
            ("Figure 2: Minimax vs MA is the highest", (MINIMAX, MA), (MA, MINIMAX)),
            ("Figure 2: MA vs Minimax is the lowest", (MA, MA), (MA, MINIMAX)),
            ("Figure 2: MA vs Minimax is the lowest", (MINIMAX, MINIMAX), (MA, MINIMAX)),
            ("Figure 2: MA vs Minimax is the lowest", (MINIMAX, MA), (MA, MINIMAX)),
        ]
        for finding, first, second in cases:
            estimate = _difference(games, games.cell(*first), games.cell(*second))
            varies = tuple(role for role, a, b in zip(("normal", "adversary"), first, second, strict=True)
                           if a != b)
            comparisons.append(Comparison(finding, str(env), f"{first[0]} vs {first[1]} minus {second[0]} vs "
                                                             f"{second[1]}", estimate,
                                          (margin or {}).get(str(env), float("nan")), varies))
    return comparisons


def maddpg_over_ddpg(scenarios: Mapping[str, ScenarioRuns], margin: Mapping[str, float] | None = None
                     ) -> list[Comparison]:
    comparisons = []
    finding = "MADDPG beats DDPG head to head"
    for env, games in scenarios.items():
        found = (margin or {}).get(str(env), float("nan"))
        if {MA, DDPG} <= games.algorithms("normal"):
            estimate = _difference(games, games.cell(MA, None), games.cell(DDPG, None))
            comparisons.append(Comparison(finding, str(env), "MADDPG normal minus DDPG normal, same adversaries",
                                          estimate, found, ("normal",)))
        if {MA, DDPG} <= games.algorithms("adversary"):
            estimate = _difference(games, games.cell(None, DDPG), games.cell(None, MA))
            comparisons.append(Comparison(finding, str(env), "normal return against DDPG minus against MADDPG "
                                                             "adversaries, same normal teams", estimate, found,
                                          ("adversary",)))
    return comparisons


def beats_random(scenarios: Mapping[str, ScenarioRuns], margin: Mapping[str, float] | None = None
                 ) -> list[Comparison]:
    """Per trained checkpoint and role: the checkpoint is fixed (the comparison is about it), its partners are
    the random factor."""
    comparisons = []
    finding = "Sanity: every team beats random actions"
    for env, games in scenarios.items():
        if RANDOM not in games.algorithms("normal") or RANDOM not in games.algorithms("adversary"):
            continue
        found = (margin or {}).get(str(env), float("nan"))
        random_normal, random_adversary = games.teams("normal", RANDOM), games.teams("adversary", RANDOM)
        for checkpoint in sorted({str(c) for r, c in enumerate(games.normal["checkpoint"])
                                  if c and r not in games.design.fixed}):
            named = games.teams("normal", checkpoint, "checkpoint")
            partners = np.setdiff1d(games.teams("adversary", None), named)  # its own adversary is not a partner
            estimate = _difference(games, games.cell_of(named, partners), games.cell_of(random_normal, partners),
                                   games.design.fixing(named))
            comparisons.append(Comparison(finding, str(env), f"{checkpoint} normal minus random normal, same "
                                                             "adversaries", estimate, found, ("normal",)))
        for checkpoint in sorted({str(c) for r, c in enumerate(games.adversary["checkpoint"])
                                  if c and r not in games.design.fixed}):
            named = games.teams("adversary", checkpoint, "checkpoint")
            partners = np.setdiff1d(games.teams("normal", None), named)
            estimate = _difference(games, games.cell_of(partners, random_adversary),
                                   games.cell_of(partners, named), games.design.fixing(named))
            comparisons.append(Comparison(finding, str(env), f"normal return against a random adversary minus "
                                                             f"against {checkpoint}, same normal teams", estimate,
                                          found, ("adversary",)))
    return comparisons


def figure3(final: pd.DataFrame, curves: pd.DataFrame, margin: Mapping[str, float] | None = None
            ) -> list[Comparison]:
    comparisons = []
    averaged = curves.groupby(["env", "victim_sha256", "victim_algo", "disruptor_seed"], as_index=False)[
        "normal_reward"].mean()
    finding = "Figure 3: Minimax keeps a higher return against disruptive adversaries"
    for env in sorted(set(final.env)):
        for what, runs, value in (("at the end", final[final.env == env], "final_normal_reward"),
                                  ("averaged over the curve", averaged[averaged.env == env], "normal_reward")):
            cells, design = victim_cells(runs, value)
            if {MA, MINIMAX} <= set(cells):
                estimate = run_difference(cells[MINIMAX], cells[MA], design)
                comparisons.append(Comparison(finding, env, f"Minimax minus MA victims, {what}", estimate,
                                              (margin or {}).get(env, float("nan")), ("victims",)))
    return comparisons


def comparison_table(comparisons: list[Comparison], rooms: Mapping[str, Mapping[str, float]] | None = None
                     ) -> pd.DataFrame:
    """Every comparison with its interval, test, room (`room`; `cannot_discriminate` when under two margins)
    and power analysis (`results.power`)."""
    rows = []
    for c in comparisons:
        e = c.estimate
        low, high = e.interval(CONFIDENCE)
        space = c.room(rooms or {})
        rows.append({"finding": c.finding, "env": c.env, "comparison": c.what, "difference": e.value,
                     "difference_low": low, "difference_high": high, "se": e.se, "df": e.df,
                     "p_holds": e.p_above(), "p_fails": e.p_below(), "margin": c.margin, "verdict": c.verdict,
                     "room": space, "cannot_discriminate": bool(space < 2 * c.margin),
                     "runs": min((n for n, _ in e.parts), default=0), "var_between_runs": per_run_variance(e),
                     "var_configs": e.var_configs,
                     "runs_for_difference": runs_needed(e, c.margin, "difference"),
                     "runs_for_equivalence": runs_needed(e, c.margin, "equivalence")})
    return pd.DataFrame(rows, columns=["finding", "env", "comparison", "difference", "difference_low",
                                       "difference_high", "se", "df", "p_holds", "p_fails", "margin", "verdict",
                                       "room", "cannot_discriminate", "runs", "var_between_runs", "var_configs",
                                       "runs_for_difference", "runs_for_equivalence"])


def finding_verdict(verdicts: list[str], p_fails: list[float]) -> str:
    """One finding in one scenario from its comparisons (module docstring)."""
    if all(v == "no interval" for v in verdicts):
        return "no interval"
    valid = [p for p in p_fails if np.isfinite(p)]
    if valid and min(valid) <= ONE_SIDED / len(verdicts):
        return "fails"
    if all(v == "holds" for v in verdicts):
        return "holds"
    if all(v == "equivalent" for v in verdicts):
        return "equivalent"
    return "undecided"


def verdicts(comparisons: list[Comparison]) -> pd.DataFrame:
    """Per finding and scenario, the finding's verdict and how many of its comparisons hold, fail, ... ."""
    table = comparison_table(comparisons)
    if table.empty:
        return pd.DataFrame(columns=["finding", "env", "verdict", "comparisons"])
    rows = []
    for (finding, env), group in table.groupby(["finding", "env"], sort=False):
        counts = group["verdict"].value_counts()
        rows.append({"finding": finding, "env": env,
                     "verdict": finding_verdict(list(group["verdict"]), list(group["p_fails"])),
                     "comparisons": ", ".join(f"{counts[v]} {v}" for v in VERDICTS if v in counts)})
    return pd.DataFrame(rows)
