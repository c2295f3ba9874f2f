"""M3DDPG as a function of its MAAL rate alpha: the decisive record's alpha figure.

A population whose M3DDPG teams were trained with more than one alpha in a scenario (the zoo with its
alpha-sensitivity members, `--population zoo --population zoo-alpha`) is reported per alpha: `by_alpha` labels
those teams `m3ddpg@<alpha>` in every table, so no table or claim silently pools alphas. `sweep` then gives, per
scenario and alpha (MADDPG standing for alpha = 0), the two measures fixed in `results/reference/PLAN.md`
(2026-12-17, (c)):

- Figure 2's gap: M3DDPG normal teams against MADDPG adversaries minus MADDPG normal teams against M3DDPG
  adversaries (cross-run pairs), zero at alpha = 0 by construction;
- Figure 3's end: the victims' final normal return under disruption, one disruptor seed.

Both use the M3DDPG runs of the same seeds at every alpha, so each alpha has the same sample size, with the
report's jackknife t intervals. A checkpoint's alpha and seed come from its meta.json.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from results.loading import ReportError, Results, read_json
from results.runs import ScenarioRuns, victim_cells
from results.statistics import CONFIDENCE, Estimate, no_interval, run_difference, run_mean
from tournaments.population import label_path

MINIMAX, MA = "m3ddpg", "maddpg"
SIDES = (("normal_checkpoint", "normal_algo"), ("adversary_checkpoint", "adversary_algo"))
VICTIM = (("victim_checkpoint", "victim_algo"),)


def alpha_label(alpha: float) -> str:
    return f"{MINIMAX}@{alpha:g}"


def label_alpha(label: str) -> float | None:
    """The alpha in an `alpha_label`, or None for any other algorithm name."""
    name, _, alpha = label.partition("@")
    return float(alpha) if name == MINIMAX and alpha else None


def checkpoint_facts(label: str) -> tuple[float | None, int] | None:
    """(alpha, seed) of the checkpoint a result label names, from its meta.json (alpha None without MAAL); None
    where the checkpoint is not found where the label says (moved, or a run from elsewhere)."""
    path = Path(label_path(label)) / "meta.json"
    try:
        meta = read_json(path)
        return meta["hyperparameters"].get("alpha"), int(meta["seed"])
    except (ReportError, KeyError, TypeError, ValueError, AttributeError):
        return None


def _facts(key: tuple[str, str]) -> tuple[float | None, int]:
    found = checkpoint_facts(key[1])
    if found is None:
        raise ReportError(f"{label_path(key[1])}/meta.json: not found or without hyperparameters and seed; the "
                          f"M3DDPG teams of {key[0]} have several alphas, and this checkpoint's alpha and seed "
                          "are needed to tell them apart")
    return found


def _labels(frame: pd.DataFrame | None, columns: Sequence[tuple[str, str]], algo: str) -> set[tuple[str, str]]:
    """(scenario, checkpoint label) of every team of `algo` in `frame`."""
    if frame is None:
        return set()
    found = set()
    for checkpoint, algo_column in columns:
        rows = frame.loc[frame[algo_column] == algo, ["env", checkpoint]].drop_duplicates()
        found |= {(str(env), str(label)) for env, label in rows.itertuples(index=False)}
    return found


def _relabel(frame: pd.DataFrame | None, columns: Sequence[tuple[str, str]],
             labels: dict[tuple[str, str], str]) -> pd.DataFrame | None:
    if frame is None or not labels:
        return frame
    frame = frame.copy()
    for checkpoint, algo in columns:
        # per team, not per row: a cross-play has millions of rows and a few hundred teams
        teams = frame.groupby(["env", checkpoint], observed=True, sort=False, dropna=False)
        names = [labels.get((str(env), str(label)), str(name)) for (env, label), name in teams[algo].first().items()]
        frame[algo] = np.array(names, dtype=object)[teams.ngroup().to_numpy()]
    return frame


def by_alpha(results: Results) -> tuple[Results, dict[tuple[str, str], int]]:
    """`results` with the M3DDPG teams of every scenario that has several alphas labelled by alpha
    (`alpha_label`), and the training seed of every M3DDPG and MADDPG checkpoint of those scenarios."""
    found: set[tuple[str, str]] = set()
    for frame, columns in ((results.episodes, SIDES), (results.final, VICTIM), (results.curves, VICTIM)):
        found |= _labels(frame, columns, MINIMAX)
    known = {key: checkpoint_facts(key[1]) for key in sorted(found)}
    alphas: dict[str, set[float]] = {}
    for (env, _), found_facts in known.items():
        if found_facts is not None and found_facts[0] is not None:
            alphas.setdefault(env, set()).add(float(found_facts[0]))
    swept = {env for env, grid in alphas.items() if len(grid) > 1}
    facts = {key: _facts(key) for key in known if key[0] in swept}
    labels = {key: alpha_label(float(alpha)) for key, (alpha, _) in facts.items() if alpha is not None}
    seeds = {key: seed for key, (_, seed) in facts.items()}
    for frame, columns in ((results.episodes, SIDES), (results.final, VICTIM)):
        seeds |= {key: _facts(key)[1] for key in _labels(frame, columns, MA) if key[0] in swept}
    relabelled = replace(results, episodes=_relabel(results.episodes, SIDES, labels),
                         final=_relabel(results.final, VICTIM, labels), curves=_relabel(results.curves, VICTIM, labels))
    return relabelled, seeds


def _with_seeds(frame: pd.DataFrame, env: str, columns: Sequence[tuple[str, str]], algos: Iterable[str],
                seeds: dict[tuple[str, str], int], wanted: set[int]) -> pd.DataFrame:
    """`env`'s rows without any team of `algos` whose training seed is not in `wanted`."""
    frame = frame[frame["env"] == env]
    dropped = {label for (e, label), seed in seeds.items() if e == env and seed not in wanted}
    keep = np.ones(len(frame), dtype=bool)
    for checkpoint, algo in columns:
        keep &= ~(frame[checkpoint].isin(dropped) & frame[algo].isin(set(algos))).to_numpy()
    return frame[keep]


def _row(env: str, alpha: float, measure: str, estimate: Estimate, runs: int) -> dict[str, object]:
    low, high = estimate.interval(CONFIDENCE)
    return {"env": env, "alpha": alpha, "measure": measure, "value": estimate.value, "value_low": low,
            "value_high": high, "runs": runs}


def sweep(results: Results, seeds: dict[tuple[str, str], int], wanted: Iterable[int] = range(5),
          disruptor_seed: int = 0, pairs: str = "cross-run") -> pd.DataFrame:
    """Per scenario labelled by alpha (`by_alpha`'s results and seeds) and per alpha, MADDPG standing for 0:
    Figure 2's gap and Figure 3's end (module docstring), the M3DDPG runs of every alpha and the MADDPG victims
    restricted to the training seeds `wanted`."""
    wanted = set(wanted)
    rows: list[dict[str, object]] = []
    for env in sorted({env for env, _ in seeds}):
        if results.episodes is not None:
            games = _with_seeds(results.episodes, env, SIDES, _alpha_labels(results.episodes, SIDES, env), seeds,
                                wanted)
            runs = ScenarioRuns(games, pairs)
            grid = sorted(a for a in map(label_alpha, runs.algorithms("normal")) if a is not None)
            if grid and MA in runs.algorithms("normal") and MA in runs.algorithms("adversary"):
                rows.append(_row(env, 0.0, "figure2_gap", no_interval(0.0), len(runs.teams("normal", MA))))
                for alpha in grid:
                    first, second = runs.cell(alpha_label(alpha), MA), runs.cell(MA, alpha_label(alpha))
                    estimate = (run_difference(first, second, runs.design)
                                if runs.has_pairs(first) and runs.has_pairs(second) else no_interval(float("nan")))
                    rows.append(_row(env, alpha, "figure2_gap", estimate,
                                     len(runs.teams("normal", alpha_label(alpha)))))
        if results.final is not None:
            final = results.final[results.final["disruptor_seed"] == disruptor_seed]
            swept = _alpha_labels(final, VICTIM, env)
            final = _with_seeds(final, env, VICTIM, {*swept, MA}, seeds, wanted)
            final = final[final["victim_algo"].astype(str).isin({*swept, MA})]
            if len(final):
                cells, design = victim_cells(final, "final_normal_reward")
                for label, cell in sorted(cells.items(), key=lambda item: label_alpha(item[0]) or 0.0):
                    rows.append(_row(env, label_alpha(label) or 0.0, "figure3_end", run_mean(cell, design),
                                     cell.values.shape[0]))
    return pd.DataFrame(rows, columns=["env", "alpha", "measure", "value", "value_low", "value_high", "runs"])


def _alpha_labels(frame: pd.DataFrame, columns: Sequence[tuple[str, str]], env: str) -> set[str]:
    rows = frame[frame["env"] == env]
    return {str(a) for _, algo in columns for a in rows[algo].unique() if label_alpha(str(a)) is not None}
