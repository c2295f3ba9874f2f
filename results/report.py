"""`arena report`: the tables, figures and REPORT.md of one or more cross-play / disruption runs.

Works on whatever the runs hold: a cross-play of some scenarios gives the cross-play tables and Figure 2 for
those; a disruption run alone gives the robustness table and Figure 3; training curves are drawn where the
population's checkpoints have them.
"""

from __future__ import annotations

import platform
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from importlib import metadata
from pathlib import Path

import pandas as pd

from arena.errors import SettingsError
from arena.files import check_directory, relative_path, write_json, write_text
from arena.locks import output_folder
from arena.settings import setting
from results import alpha_sensitivity, claims, figures, tables
from results.aggregates import aggregates
from results.claims import check_margin
from results.labels import algorithm_label, scenario_label, scenario_order
from results.loading import ReportError, Results, load_crossplay, load_results, read_json
from results.ratings import RATINGS
from results.ratings.population import Ratings, RatingSettings, rate
from results.replays import best_and_worst
from results.runs import PAIRS, ScenarioRuns, by_scenario
from results.statistics import CONFIDENCE, CONFIG_BLOCKS, EQUIVALENCE_CONFIDENCE
from results.stress import FAMILY_ERROR, areas, robustness_curves
from tournaments.evaluation import EvaluationSettings
from tournaments.population import label_path
from tournaments.provenance import provenance
from tournaments.seating import cooperative_scenario

PACKAGES = ("arena", "torch", "numpy", "pandas", "scipy", "matplotlib", "joblib", "mpe2", "pettingzoo")

@dataclass(frozen=True)
class ReportSettings:
    """How the report turns results into verdicts; every field is an `arena report` flag, and the values used
    are written to the report's `run.json` and REPORT.md."""

    margin: float = setting(0.1, "Equivalence margin, as a fraction of each scenario's trained-versus-random gap "
                                 "(the trained normal teams' mean return minus the random team's, against the "
                                 "same trained adversaries). A comparison is 'equivalent' when its 90% interval "
                                 "lies inside plus or minus the margin.")
    pairs: str = setting("cross-run", f"Which (normal run, adversary run) pairs a cross-play cell holds: "
                                      f"{', '.join(PAIRS)}. 'cross-run' leaves out a run's normal team against "
                                      "its own adversary; 'all' is the first record's estimand.")

    def __post_init__(self) -> None:
        check_margin(self.margin)
        if self.pairs not in PAIRS:
            raise SettingsError(f"unknown --pairs {self.pairs!r}; choose from {', '.join(PAIRS)}")


def rules(settings: ReportSettings, margins: dict[str, float]) -> str:
    shown = ", ".join(f"{scenario_label(env)} {value:.3f}" for env, value in sorted(margins.items())) or \
        "none (no random team in the cross-play, so no comparison is called equivalent)"
    pairs = {"cross-run": "pairs of a normal team and an adversary from different training runs (a run's normal "
                          "team against its own adversary is left out; the self-play table shows those)",
             "co-trained": "co-trained pairs only (a run's normal team against its own adversary)",
             "all": "every pair, a run's normal team against its own adversary included"}[settings.pairs]
    return f"""\
- **Rewards.** A team's reward is the mean over its members of their per-step rewards; an episode return sums 25
  steps. In predator-prey the normal team is the three predators and the adversary is the prey.
- **Cells.** A cross-play cell is the mean over {pairs}, and over the configurations.
- **Confidence intervals.** {CONFIDENCE:.0%} t intervals. The independent units are the training runs: the
  variance comes from a jackknife that deletes each run in turn within its algorithm (its normal team and its
  adversary together, wherever the statistic uses them), plus a jackknife over {CONFIG_BLOCKS} blocks of
  configurations, with Satterthwaite's degrees of freedom. For a difference of per-run means this is Welch's
  t-test; for disruption, victims are deleted with their disruptor seeds. An estimate that rests on an
  algorithm with one run has no interval. The calibration (false decisions and coverage at 3, 5 and 10 runs
  per algorithm, under crossed random-effects nulls) is tested in `tests/test_calibration.py`.
- **Verdicts.** A comparison holds when its {CONFIDENCE:.0%} interval lies above zero and fails when it lies below;
  otherwise it is equivalent when its {EQUIVALENCE_CONFIDENCE:.0%} interval (two one-sided tests at 5%) lies inside
  plus or minus the margin, and undecided if not. A finding holds in a scenario when every one of its
  comparisons holds (intersection-union), fails when Holm's procedure over its comparisons' one-sided p-values
  rejects one at 2.5% (the smallest p at most 0.025 / k for k comparisons), is equivalent when every
  comparison is, and is undecided otherwise.
- **Margins.** {settings.margin:g} x the scenario's trained-versus-random gap: {shown}.
- **Power.** Per comparison, the between-run variance (the runs' part of the variance at one run per algorithm),
  the configurations' part, and the runs per algorithm that give 80% power to decide a difference of one margin
  (holds), or to show equivalence when there is no difference, with the variance parts as estimated.
- **Normalised scores (Figure 2).** Per scenario, each (normal algorithm, adversary algorithm) cell's mean normal
  reward x becomes (x - min) / (max - min), min and max over that scenario's cells, so every scenario spans
  exactly 0..1 and higher is better for the normal team. Every jackknife deletion recomputes every cell, the min
  and the max; intervals are clipped to [0, 1]. The lowest and highest cells are 0 and 1 by construction.
- **Head-to-head.** The probability of improvement (as in rliable): P(X > Y), over pairs of an X normal run and a
  Y normal run, against the same adversary on the same configuration, ties counting one half.
- **Actions.** Gumbel-softmax samples as in the original evaluation, from a noise stream fixed per configuration
  (every cell sees the same noise), unless the run says `deterministic`. A team imported with discrete actions
  (mpe2's default) plays argmax(logits + noise) on the same noise, a categorical sample (argmax(logits) when
  deterministic), as mpe2 moves that discrete action.
"""


@dataclass
class Report:
    out: Path
    settings: ReportSettings = field(default_factory=lambda: ReportSettings())
    margins: dict[str, float] = field(default_factory=dict)  # per scenario, in normal-team return
    sections: list[str] = field(default_factory=list)
    files: list[Path] = field(default_factory=list)

    def table(self, name: str, title: str, shown: pd.DataFrame, numbers: pd.DataFrame, note: str = "",
              linked: bool = False) -> None:
        """A table in REPORT.md and beside it as CSV, Markdown and LaTeX; `linked`: the files only, for a table
        of a row per team and rating, which at a 10-seed zoo would be a thousand lines of the report."""
        self.files += tables.write_table(shown, numbers, self.out / name, title)
        body = (f"{len(shown)} rows: [Markdown]({name}.md), [CSV]({name}.csv), [LaTeX]({name}.tex)\n" if linked
                else f"{shown.to_markdown(index=False)}\n\n([CSV]({name}.csv), [LaTeX]({name}.tex))\n")
        self.sections.append(f"### {title}\n\n{note + chr(10) + chr(10) if note else ''}{body}")

    def figure(self, paths: list[Path], title: str, caption: str) -> None:
        self.files += paths
        png = next(path for path in paths if path.suffix == ".png")
        pdf = next(path for path in paths if path.suffix == ".pdf")
        self.sections.append(f"### {title}\n\n![{title}]({png.name})\n\n{caption} ([PDF]({pdf.name}))\n")


def crossplay_section(report: Report, episodes: pd.DataFrame, scenarios: Mapping[str, ScenarioRuns]) -> None:
    report.sections.append("## Cross-play (Figure 2)\n")
    pairs = report.settings.pairs
    matrix = tables.crossplay_matrix(scenarios)
    counts = ["normal_seeds", "adversary_seeds", "pairs", "configs", "episodes"]
    report.table("crossplay_matrix", "Mean normal-team return per algorithm pair",
                 tables.display(matrix, {"normal_reward": "Normal return [95% CI]"}, counts), matrix,
                 f"Over {pairs} pairs of a normal and an adversary run; see the rules below.")
    teamwork = [env for env in scenario_order(episodes["env"].unique()) if cooperative_scenario(env)]
    if teamwork:
        report.sections.append(
            f"{', '.join(map(scenario_label, teamwork))}: cooperative (no adversary), so its cross-play is partner "
            "cross-play. A cell's \"normal\" checkpoint A is the team and its \"adversary\" checkpoint B the "
            "partner: B's agent takes one seat and A's agents the others, each seat in turn, and the cell scores "
            "the team's mean return over those seatings (both labelled by their normal team's algorithm; there "
            "is no adversary return). A co-trained pair is a team as it trained, so the self-play table's "
            "difference is what a partner from another run costs the team; the normalised scores are the same "
            "min-max as the other scenarios' (1: the best pairing of algorithms, 0: the worst).\n")
    played = tables.self_play(scenarios)
    if len(played):
        report.table("self_play", "Self-play: co-trained pairs against cross-run pairs",
                     tables.display(played, {"co_trained": "Co-trained [95% CI]", "cross_run": "Cross-run [95% CI]",
                                             "difference": "Difference [95% CI]"}, ["runs"]), played,
                     "Per algorithm, a run's normal team against its own adversary (trained together) beside "
                     "its normal teams against the adversaries of its other runs.")
    scores = tables.normalised_scores(scenarios)
    if scores.empty:
        report.sections.append(f"No normalised scores or Figure 2: no cell has {pairs} pairs of trained teams "
                               "(every team here met only its own training partner).\n")
    else:
        report.table("normalised_scores", "Normalised scores (0-1 per scenario)",
                     tables.display(scores, {"score": "Score [95% CI]"}, []), scores,
                     "Min-max over each scenario's algorithm-level cells; see the rules below.")
        report.figure(figures.figure2(scores, report.out / "figure2"), "Figure 2: cross-play",
                      "Normalised score of the normal team, per scenario and (normal vs adversary) algorithms, "
                      f"with {CONFIDENCE:.0%} CIs.")
    duel = tables.head_to_head(scenarios)
    if len(duel):
        report.table("head_to_head", "Head-to-head: probability that X's normal team beats Y's",
                     tables.display(duel, {"probability": "P(X > Y) [95% CI]"},
                                    ["x_seeds", "y_seeds", "adversaries", "configs"]), duel,
                     "Against the same adversary checkpoint on the same configuration; 0.5 means no difference.")
    keys = ["env", "normal_checkpoint", "normal_algo", "adversary_checkpoint", "adversary_algo"]
    per_checkpoint = (episodes.groupby(keys, as_index=False, observed=True)["normal_reward"].mean()
                      .astype(dict.fromkeys(keys, str)))
    for env in scenario_order(per_checkpoint["env"].unique()):
        report.figure(figures.heatmap(per_checkpoint, env, report.out / f"heatmap_{env}"),
                      f"Cross-play heat map: {scenario_label(env)}",
                      "Mean normal-team return of every normal checkpoint (rows) against every adversary "
                      "checkpoint (columns).")


def ratings_section(report: Report, results: Results, scenarios: Mapping[str, ScenarioRuns],
                    settings: RatingSettings | None = None) -> Ratings:
    """Population ratings of each scenario's two-role game (`results.ratings`), their agreement with the
    head-to-head comparisons, and rliable's aggregates across scenarios (`results.aggregates`)."""
    assert results.episodes is not None
    settings = settings or RatingSettings()
    rated = rate(results.episodes, settings, report.settings.pairs, results.final)
    report.sections.append("## Ratings\n\nEach scenario's empirical two-role game: every normal team against every "
                           "adversary team, each side scored by its own return (the adversary's own reward, not "
                           "minus the normal team's: the scenarios are not zero-sum). Higher is better in both "
                           "roles; rank 1 is the best of its role. " + "; ".join(
                               f"**{r.title}**: {r.meaning}" for r in RATINGS.values()) + ".\n\n" + rating_rules(
                               settings) + "\n")
    titles = {name: r.title for name, r in RATINGS.items()}
    table = rated.table.assign(rating=rated.table["rating"].map(lambda n: titles.get(n, n)))
    counts = ["rank", "rank_stability"] + (["exploitability"] if results.final is not None else [])
    for level, name, title, note, linked in (
            ("algorithm", "ratings", "Ratings per algorithm", "An algorithm's teams taken together (its runs' "
             "results averaged over the report's pairs). Rank stability: the share of bootstrap draws in which it "
             "keeps its rank." + (" Exploitability: the drop a disruptor inflicts on its normal team (the "
                                  "disruption table's gap)." if results.final is not None else ""), False),
            ("team", "ratings_teams", "Ratings per team (checkpoint)", "Every checkpoint's teams; intervals and "
             "rank stability from the configuration blocks alone (a checkpoint is a fixed object).", True)):
        part = table[table["level"] == level].drop(columns="level").reset_index(drop=True)
        shown = tables.display(part, {"value": "Rating [95% CI]"}, counts).assign(
            Rating=part["rating"], Role=part["role"], Note=part["note"],
            Team=part["entity"].astype(object).fillna("").map(algorithm_label) if level == "algorithm"
            else part["entity"])
        shown = shown[["Scenario", "Rating", "Role", "Team", "Rating [95% CI]", *counts[:1],
                       *[c.replace("_", " ") for c in counts[1:]], "Note"]].rename(columns={"rank": "Rank"})
        report.table(name, title, shown, part, note, linked)
    numbers = table[(table["level"] == "algorithm") & table["value"].notna()]
    if len(numbers):
        report.figure(figures.ratings_figure(numbers, {r.title: r.title for r in RATINGS.values()},
                                             report.out / "ratings"), "Ratings per algorithm",
                      f"Each rating per scenario, normal and adversary roles, with {CONFIDENCE:.0%} CIs (jackknife "
                      "over runs and configuration blocks).")
    sweep = rated.sweep[rated.sweep["level"] == "algorithm"]
    if len(sweep):
        report.figure(figures.alpharank_sweep(sweep, report.out / "alpharank_sweep"), "alpha-Rank sweep",
                      "Each algorithm's stationary mass against the selection intensity alpha (finite-alpha "
                      "chains); the ranking uses the infinite-alpha limit.")
    agreement = rated.agreement
    if len(agreement):
        shown = tables.display(agreement.assign(rating=agreement["rating"].map(lambda n: titles.get(n, n))), {},
                               ["rating", "decided", "contradicted", "which"])
        report.table("ratings_agreement", "Ratings against the head-to-head comparisons", shown, agreement,
                     "Decided: head-to-head comparisons of normal algorithms whose 95% interval excludes 0.5; "
                     "contradicted: those the rating's algorithm-level order reverses.")
    # a mixed scenario's score is against opponents, a cooperative one's with partners: never pooled as tasks
    for cooperative, stem, against in ((False, "", "against the trained adversaries"),
                                       (True, "_cooperative", "with the trained partners (partner cross-play)")):
        kind = " (cooperative scenarios)" if cooperative else ""
        found = aggregates({env: runs for env, runs in scenarios.items() if cooperative_scenario(env) == cooperative},
                           settings.seed)
        if len(found.metrics):
            report.table(f"aggregates{stem}", f"Aggregates across scenarios{kind} (rliable's metrics)",
                         tables.display(found.metrics.assign(algo=found.metrics["algo"]),
                                        {"value": "Value [95% CI]"}, ["metric", "runs", "tasks"]), found.metrics,
                         f"On each normal run's normalised score (Figure 2's scale, {against}); stratified "
                         "bootstrap intervals. Optimality gap: lower is better.")
        if len(found.improvement):
            report.table(f"aggregate_improvement{stem}", f"Probability of improvement across scenarios{kind}",
                         tables.display(found.improvement, {"probability": "P(X > Y) [95% CI]"}, ["tasks"]),
                         found.improvement, "rliable's P(X > Y) over runs' normalised scores, averaged over "
                         "scenarios.")
        if len(found.profiles):
            report.figure(figures.performance_profiles(found.profiles, report.out / f"performance_profiles{stem}"),
                          f"Performance profiles{kind}", f"The share of each algorithm's runs (over all "
                          f"scenarios{kind}) whose normalised score exceeds tau, with {CONFIDENCE:.0%} "
                          "stratified-bootstrap bands.")
    return rated


def rating_rules(settings: RatingSettings) -> str:
    return (f"Intervals: {CONFIDENCE:.0%} jackknife t intervals (the report's machinery): each training run deleted "
            f"in turn within its algorithm, and each of {settings.blocks} configuration blocks; at the team level "
            "only the blocks (clipped to a rating's range). Rank stability: "
            f"{settings.resamples} bootstrap draws of runs within algorithm and of configuration blocks "
            f"(seed {settings.seed}). A game made of cell means (a cross-play's matrix.csv) has one configuration "
            "block: nothing to resample at the team level.")


def write_ratings(paths: list[Path], out: Path, settings: RatingSettings | None = None,
                  allow_mixed: bool = False, report_settings: ReportSettings | None = None
                  ) -> tuple[Ratings, list[Path]]:
    """`arena rate`: the ratings section alone (tables, figures and RATINGS.md) of the cross-play runs at
    `paths` (a folder with only a cross-play's matrix.csv counts, as cell means), with disruption runs among
    them for exploitability; ReportError before anything is written for runs without cross-play results."""
    results = load_crossplay(paths, allow_mixed)
    check_directory(out)
    report_settings = report_settings or ReportSettings()
    assert results.episodes is not None
    with output_folder(out):
        report = Report(out, report_settings)
        rated = ratings_section(report, results, by_scenario(results.episodes, report_settings.pairs), settings)
        write_text(out / "RATINGS.md", "# Ratings\n\n" + "\n".join(report.sections))
    return rated, [*report.files, out / "RATINGS.md"]


def disruption_section(report: Report, curves: pd.DataFrame | None, final: pd.DataFrame | None) -> None:
    report.sections.append("## Disruptive adversaries (Figure 3)\n")
    if final is not None:
        robustness, by_seat = tables.disruption_robustness(final), tables.disruption_by_seat(final)
        seats = (" A cooperative team's victims had a disruptor per seat; each victim and disruptor seed counts "
                 "the mean over its seats." if len(by_seat) else "")
        report.table("disruption", "Normal-team return under disruption",
                     tables.display(robustness, {"initial": "Episode 0 [95% CI]", "final": "Final [95% CI]",
                                                 "gap": "Gap [95% CI]"},
                                    ["victim_seeds", "disruptor_seeds", "episodes"]), robustness,
                     "Before disruptor training, at its end (all 2500 configurations), and the drop between." + seats)
        if len(by_seat):
            shown = tables.display(by_seat, {"initial": "Episode 0 [95% CI]", "final": "Final [95% CI]",
                                             "gap": "Gap [95% CI]"}, ["victim_seeds", "disruptor_seeds", "episodes"])
            shown.insert(1, "Replaced seat", by_seat["seat"])
            report.table("disruption_by_seat", "Cooperative teams: one member replaced by a disruptor, per seat",
                         shown, by_seat, "The disruptor takes the seat's agent and learns on minus the team's "
                         "reward against the victim's other members, frozen; the lowest final return is the "
                         "team's weakest seat.")
    if curves is not None:
        bands = tables.curve_bands(curves)
        report.figure(figures.figure3(bands, report.out / "figure3"), "Figure 3: against disruptive adversaries",
                      "The frozen normal team's return against disruptor training episodes; bands are "
                      f"{CONFIDENCE:.0%} CIs from deleting victims (with their disruptor seeds).")


def stress_section(report: Report, episodes: pd.DataFrame) -> None:
    """Robustness curves, areas and comparisons of `arena stress` runs (`results.stress`)."""
    report.sections.append("## Robustness beyond opponents (arena stress)\n")
    curves = robustness_curves(episodes)
    if not len(curves):  # e.g. one team per scenario: a curve point needs a team and another run's opponent
        report.sections.append("No robustness curve: each point is a mean over cross-run pairs (a team and a "
                               "trained opponent, or partner, from another run), and these runs have none.\n")
        return
    table, comparisons = areas(episodes)
    shown = tables.display(curves, {"mean": "Return [95% CI]"}, ["teams", "opponents", "configs"])
    shown.insert(1, "Threat", curves["threat"])
    shown.insert(2, "Side", curves["side"])
    shown.insert(4, "Strength", curves["strength"])
    report.table("robustness_curves", "Robustness curves: the perturbed team's return at each strength", shown,
                 curves, "Mean over cross-run pairs with every trained team of the other side and the "
                 "configurations; strength 0 is the cross-play. Intervals as in the rules below.")
    shown = tables.display(table, {"area": "Area [95% CI]", "drop": "Drop [95% CI]"}, ["strengths"])
    shown.insert(1, "Threat", table["threat"])
    shown.insert(2, "Side", table["side"])
    report.table("robustness_areas", "Area under each robustness curve, and the drop from strength 0", shown,
                 table, "Area: the trapezoid area over the strengths divided by their range (a mean return); "
                 "drop: the strength-0 return minus the area.")
    if len(comparisons):
        shown = tables.display(comparisons, {"area_difference": "Area difference [95% CI]",
                                             "drop_difference": "Drop difference [95% CI]"}, [])
        shown.insert(1, "Threat", comparisons["threat"])
        shown.insert(2, "Side", comparisons["side"])
        shown["Holm p"] = comparisons["drop_holm_p"].map(lambda p: f"{p:.3g}")
        shown["First algorithm"] = comparisons["drop_verdict"]
        report.table("robustness_comparisons", "Comparisons: first algorithm minus second", shown, comparisons,
                     "A negative drop difference: the first algorithm degrades more slowly. Runs and "
                     "configurations both sides share are deleted once for both. Verdicts on the drops: "
                     "Holm's procedure over every scenario and threat of the same two algorithms and side, "
                     f"two-sided, {FAMILY_ERROR:.0%} family-wise; the others are undecided at this sample size.")
    for env in scenario_order(curves["env"].unique()):
        report.figure(figures.robustness(curves, env, report.out / f"robustness_{env}"),
                      f"Robustness: {scenario_label(env)}",
                      f"The perturbed team's return against each threat's strength, with {CONFIDENCE:.0%} CIs.")


def claims_section(report: Report, results: Results, scenarios: Mapping[str, ScenarioRuns]) -> None:
    """The paper's findings, comparison by comparison, with their verdicts and power (`results.claims`), on the
    scenarios they are about: the paper's mixed ones, not the cooperative ones (a partner is no opponent)."""
    comparisons = []
    margins = report.margins
    scenarios = {env: games for env, games in scenarios.items() if not cooperative_scenario(env)}
    final, curves = ([None if frame is None else frame[~frame["env"].astype(str).map(cooperative_scenario)]
                      for frame in (results.final, results.curves)])
    if scenarios:
        comparisons += (claims.figure2(scenarios, margins) + claims.maddpg_over_ddpg(scenarios, margins)
                        + claims.beats_random(scenarios, margins))
    if final is not None and curves is not None and len(final) and len(curves):
        comparisons += claims.figure3(final, curves, margins)
    if not comparisons:
        return
    report.sections.append("## The paper's findings, claim by claim\n")
    decided = claims.verdicts(comparisons)
    shown = decided.assign(env=decided["env"].map(scenario_label)).rename(
        columns={"finding": "Finding", "env": "Scenario", "verdict": "Verdict", "comparisons": "Comparisons"})
    report.table("claims", "Verdicts", shown, decided,
                 "Holds: every comparison holds. Fails: Holm's procedure over the comparisons rejects one. "
                 "Equivalent: every comparison is. See the rules below.")
    rooms = claims.room(scenarios, final)
    table = claims.comparison_table(comparisons, rooms)
    shown = tables.display(table, {"difference": "Difference [95% CI]"}, []).assign(
        Finding=table["finding"], Comparison=table["comparison"], Margin=table["margin"].round(3),
        Verdict=table["verdict"], Room=table["room"].round(3),
        Flag=table["cannot_discriminate"].map({True: "no room", False: ""}))
    report.table("claim_comparisons", "Comparisons behind the verdicts", shown, table,
                 "Differences of mean normal-team return; the runs (within each algorithm) and the "
                 "configurations that both sides share are deleted once for both. Room: how far the roles the "
                 "comparison varies can move the normal return at all; 'no room' where that is under two "
                 "margins, so that 'equivalent' there says the scenario leaves no room, not that the "
                 "algorithms behave alike.")
    if rooms:
        room = pd.DataFrame([{"env": env, **{f"{role}_room": rooms[env].get(role, float("nan"))
                                             for role in ("normal", "adversary", "victims")},
                              "two_margins": 2 * margins.get(env, float("nan"))} for env in sorted(rooms)])
        shown = room.assign(env=room["env"].map(scenario_label)).round(3).rename(columns={
            "env": "Scenario", "normal_room": "Normal side", "adversary_room": "Adversary side",
            "victims_room": "Victims", "two_margins": "Two margins"})
        report.table("room", "Room: how far each role can move the normal return", shown, room,
                     "Normal side: trained normal teams minus the random one, against trained adversaries. "
                     "Adversary side: trained normal teams against the random adversary minus against trained "
                     "ones. Victims: their return before disruption minus the random normal team's against "
                     "trained adversaries.")
    power = table.drop_duplicates(["env", "comparison"])
    shown = tables.display(power, {}, []).assign(
        Comparison=power["comparison"], SE=power["se"].round(3), Runs=power["runs"],
        **{"Between-run var.": power["var_between_runs"].round(3), "Config. var.": power["var_configs"].round(5),
           "Runs for a margin's difference": power["runs_for_difference"],
           "Runs for equivalence": power["runs_for_equivalence"]})
    report.table("power", "Power: runs per algorithm each comparison needs", shown, power,
                 "80% power: to decide 'holds' when the true difference is one margin, or 'equivalent' when it "
                 "is zero, from the variance parts as estimated (between-run: at one run per algorithm; "
                 "configurations: at the current set). inf: more than 10,000 runs, or the configurations' part "
                 "alone is too large.")


def alpha_section(report: Report, results: Results, seeds: dict[tuple[str, str], int]) -> None:
    """The alpha figure (`results.alpha_sensitivity`) where a scenario's M3DDPG teams have several alphas."""
    if not seeds:
        return
    sweep = alpha_sensitivity.sweep(results, seeds, pairs=report.settings.pairs)
    if sweep.empty:
        return
    report.sections.append("## M3DDPG's alpha\n\nThe M3DDPG teams of these scenarios were trained with several "
                           "MAAL rates, so every table above shows them per alpha (Minimax@alpha).\n")
    shown = tables.display(sweep, {"value": "Value [95% CI]"}, ["runs"])
    shown.insert(1, "Measure", sweep["measure"].map(figures.ALPHA_MEASURES))
    shown.insert(2, "Alpha", ["MA (0)" if alpha == 0 else f"{alpha:g}" for alpha in sweep["alpha"]])
    report.table("alpha_sweep", "Figure 2's gap and Figure 3's end against alpha", shown, sweep,
                 "Gap: Minimax@alpha normal teams against MA adversaries minus MA normal teams against "
                 "Minimax@alpha adversaries (zero at alpha = 0 by construction). End: the victims' final normal "
                 "return under disruption, one disruptor seed. The M3DDPG runs of the same seeds at every alpha.")
    report.figure(figures.alpha_sweep(sweep, report.out / "alpha_sweep"), "The alpha figure",
                  f"Both measures against M3DDPG's alpha, MADDPG at alpha = 0; bars are {CONFIDENCE:.0%} CIs.")


def replays_section(report: Report, results: Results) -> None:
    """Strips and GIFs of each scenario's best and worst cells, replayed with the cross-play's own settings."""
    run = next(run["run"] for run in results.runs if run["kind"] == "crossplay")
    known = {f.name for f in fields(EvaluationSettings)}
    settings = EvaluationSettings(**{k: v for k, v in run.get("settings", {}).items() if k in known})
    assert results.episodes is not None
    written = best_and_worst(results.episodes, settings, report.out)
    report.files += written
    report.sections.append("## Replays\n\nEach scenario's best and worst cell of trained teams (by mean normal "
                           "return), shown by its typical match: the episode whose return is nearest the cell's "
                           "mean, replayed exactly as the cross-play played it.\n")
    for path in (p for p in written if p.suffix == ".png"):
        env = path.stem.removeprefix("replays_")
        gifs = ", ".join(f"[{p.stem.rsplit('_', 1)[1]}]({p.name})" for p in written
                         if p.suffix == ".gif" and p.stem.startswith(f"replay_{env}_"))
        report.sections.append(f"### {scenario_label(env)}\n\n![Replays: {scenario_label(env)}]({path.name})\n\n"
                               f"Animated: {gifs}.\n")


def checkpoint_meta(directory: Path) -> dict[str, object]:
    """A checkpoint's meta.json for its seed and episodes, or nothing if it moved or is unreadable."""
    try:
        return read_json(directory / "meta.json")
    except ReportError:
        return {}


def provenance_section(results: Results) -> str:
    lines = ["## Provenance\n"]
    if results.mixed:
        lines.append("These runs are not all comparable (reported together with --allow-mixed): "
                     + "; ".join(results.mixed) + ".\n")
    for run in results.runs:
        info = run["run"]
        lines.append(f"- `{run['path']}` ({run['kind']})" + (f": `{' '.join(map(str, info['command']))}`"
                                                             if info.get("command") else ""))
        for key in ("finished", "code_version", "machine", "processor", "wall_time_s"):
            if key in info:
                lines.append(f"  - {key.replace('_', ' ')}: {info[key]}")
        if info.get("settings"):
            lines.append(f"  - settings: `{info['settings']}`")
        for name, digest in info.get("configuration_sets", {}).items():
            lines.append(f"  - configurations {name}: sha256 `{digest}`")
    members = {(m["checkpoint"], m["sha256"], m.get("normal_algo"), m.get("adversary_algo"))
               for run in results.runs for m in run["run"].get("population", [])}
    victims = {(m["checkpoint"], m["sha256"], m.get("algo"), None)
               for run in results.runs for m in run["run"].get("victims", [])}
    if members or victims:
        lines.append("\n| checkpoint | sha256 | normal | adversary | seed | episodes trained |\n"
                     "|---|---|---|---|---|---|")
        for label, digest, normal, adversary in sorted(members | victims, key=str):
            meta = checkpoint_meta(Path(label_path(label)))
            lines.append(f"| `{label}` | `{digest[:16]}` | {algorithm_label(normal) if normal else ''} | "
                         f"{algorithm_label(adversary) if adversary else ''} | {meta.get('seed', '')} | "
                         f"{meta.get('episodes', '')} |")
    seeds = sorted({seed for run in results.runs for seed in run["run"].get("seeds", [])})
    if seeds:
        lines.append(f"\nDisruptor seeds: {', '.join(map(str, seeds))}.")
    versions = []
    for package in PACKAGES:
        try:
            versions.append(f"{package} {metadata.version(package)}")
        except metadata.PackageNotFoundError:
            continue
    lines.append(f"\nReport made {time.strftime('%Y-%m-%d %H:%M:%S %Z')} on {platform.platform()} with Python "
                 f"{platform.python_version()}; {', '.join(versions)}.")
    return "\n".join(lines) + "\n"


def write_report(paths: list[Path], out: Path, allow_mixed: bool = False, replays: bool = False,
                 settings: ReportSettings | None = None) -> list[Path]:
    """Read the runs at `paths` and write every table, figure, REPORT.md and the report's run.json (its
    settings, margins and provenance) that they support into `out`, with `replays` strips and GIFs of each
    scenario's best and worst cross-play cells (which need the checkpoints where the cross-play found them);
    ReportError or OutputError, before anything is written, for a run folder that is not one, runs made by
    other code versions or on other configuration sets (unless `allow_mixed`), or an unusable `out`."""
    for path in paths:
        if not Path(path).is_dir():
            raise ReportError(f"{path} does not exist" if not Path(path).exists() else
                              f"{path} is a file, not a run directory")
    results, alpha_seeds = alpha_sensitivity.by_alpha(load_results(paths, allow_mixed))
    check_directory(out)
    settings = settings or ReportSettings()
    with output_folder(out):
        scenarios = by_scenario(results.episodes, settings.pairs) if results.episodes is not None else {}
        report = Report(out, settings, claims.margins(scenarios, settings.margin))
        files = _write(results, report, scenarios, replays, alpha_seeds)
        envs = sorted({str(e) for frame in (results.episodes, results.final, results.stress) if frame is not None
                       for e in frame["env"].unique()})
        write_json(provenance(envs, settings=asdict(settings), margins=report.margins,
                              inputs=[relative_path(Path(p)) for p in paths]), out / "run.json")
    return [*files, out / "run.json"]


def _write(results: Results, report: Report, scenarios: Mapping[str, ScenarioRuns], replays: bool,
           alpha_seeds: dict[tuple[str, str], int]) -> list[Path]:
    out, settings = report.out, report.settings
    if results.episodes is not None:
        crossplay_section(report, results.episodes, scenarios)
        ratings_section(report, results, scenarios)
    if results.curves is not None or results.final is not None:
        disruption_section(report, results.curves, results.final)
    if results.stress is not None:
        stress_section(report, results.stress)
    if replays and results.episodes is not None:
        replays_section(report, results)
    claims_section(report, results, scenarios)
    alpha_section(report, results, alpha_seeds)
    if results.training is not None:
        report.sections.append("## Training\n")
        report.figure(figures.training_curves(results.training, out / "training_curves"), "Training curves",
                      "Mean episode reward of each checkpoint's normal team during `arena train`.")
    intro = ("# Robustness report\n\nResults of `arena` (robustness evaluation of multi-agent RL on the particle "
             "worlds, after M3DDPG, Li et al. 2019): cross-play of trained teams in both roles over fixed start "
             "configurations, and frozen normal teams against adversaries trained to disrupt them. Higher normal "
             "returns are better for the normal team. 'Minimax' is M3DDPG, 'MA' is MADDPG.\n")
    text = "\n".join([intro, *report.sections, "## How the numbers are made\n", rules(settings, report.margins),
                      provenance_section(results)])
    write_text(out / "REPORT.md", text)
    return [*report.files, out / "REPORT.md"]
