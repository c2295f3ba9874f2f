"""`results.report`: what REPORT.md and the files beside it hold, on whole and partial runs, and bad input."""

from __future__ import annotations

import json
import re

import pandas as pd
import pytest
from typer.testing import CliRunner

from arena.cli import app
from arena.files import write_parquet
from results.loading import ReportError, load_results
from results.report import write_report
from tests.test_tables import PAPER, synthetic_episodes


def crossplay_run(directory, effects=PAPER, **settings):
    directory.mkdir(parents=True)
    synthetic_episodes(effects, noise=1.0).to_csv(directory / "episodes.csv", index=False)
    run = {"command": ["arena", "crossplay"], "code_version": "test",
           "settings": {"deterministic": False, "noise_seed": 0, "profile": "mpe2", **settings},
           "configuration_sets": {"keep-away": "abc"}, "population": []}
    (directory / "run.json").write_text(json.dumps(run))
    return directory


def disrupt_run(directory):
    directory.mkdir(parents=True)
    curves, final = [], []
    for algo, drop in (("m3ddpg", 1.0), ("maddpg", 3.0)):
        for v in range(2):
            for s in range(2):
                ids = {"env": "predator-prey", "victim_checkpoint": f"{algo}-{v}", "victim_algo": algo,
                       "disruptor_seed": s, "victim_sha256": f"{algo}{v}"}
                curves += [{**ids, "episode": e, "normal_reward": 20 - drop * e / 100} for e in (0, 50, 100)]
                final.append({**ids, "episodes": 100, "initial_normal_reward": 20.0, "final_normal_reward": 20 - drop,
                              "gap": drop})
    pd.DataFrame(curves).to_csv(directory / "curves.csv", index=False)
    pd.DataFrame(final).to_csv(directory / "final.csv", index=False)
    (directory / "run.json").write_text(json.dumps({"command": ["arena", "disrupt"], "seeds": [0, 1]}))
    return directory


def test_a_full_report(tmp_path) -> None:
    files = write_report([crossplay_run(tmp_path / "x"), disrupt_run(tmp_path / "d")], tmp_path / "report")
    names = {path.name for path in files}
    for stem in ("crossplay_matrix", "normalised_scores", "head_to_head", "disruption"):
        assert {f"{stem}.csv", f"{stem}.md", f"{stem}.tex"} <= names
    for stem in ("figure2", "figure3", "heatmap_keep-away", "heatmap_predator-prey"):
        assert {f"{stem}.png", f"{stem}.pdf"} <= names
    assert all(path.is_file() and path.stat().st_size > 0 for path in files)
    report = (tmp_path / "report" / "REPORT.md").read_text()
    for needed in ("![Figure 2: cross-play](figure2.png)", "figure3.png", "Minimax", "Keep-away",
                   "(x - min) / (max - min)", "jackknife", "arena crossplay", "Disruptor seeds: 0, 1"):
        assert needed in report
    scores = pd.read_csv(tmp_path / "report" / "normalised_scores.csv")
    assert set(scores.groupby("env").score.min()) == {0.0} and set(scores.groupby("env").score.max()) == {1.0}
    # the synthetic results follow the paper's pattern: its Figure 2 and Figure 3 findings hold, claim by claim
    assert "## The paper's findings, claim by claim" in report
    verdicts = pd.read_csv(tmp_path / "report" / "claims.csv")
    assert set(verdicts.finding.str[:8]) == {"Figure 2", "Figure 3"} and set(verdicts.verdict) == {"holds"}
    assert {"claim_comparisons.csv", "claims.tex"} <= names


def test_reports_are_deterministic_and_work_on_partial_runs(tmp_path) -> None:
    partial = {k: v for k, v in PAPER.items() if k[0] == "keep-away"}
    run = crossplay_run(tmp_path / "x", partial)
    first = write_report([run], tmp_path / "a")
    second = write_report([run], tmp_path / "b")
    for a, b in zip(first, second, strict=True):
        if a.suffix in (".csv", ".tex", ".png", ".pdf"):
            assert a.read_bytes() == b.read_bytes(), a.name
    assert not (tmp_path / "a" / "figure3.png").exists()  # no disruption run, no Figure 3
    only_disruption = write_report([disrupt_run(tmp_path / "d")], tmp_path / "c")
    assert {p.name for p in only_disruption} >= {"figure3.png", "disruption.csv", "REPORT.md"}
    assert "Cross-play" not in (tmp_path / "c" / "REPORT.md").read_text()


def test_a_folder_of_runs_is_searched(tmp_path) -> None:
    crossplay_run(tmp_path / "all" / "x1")
    disrupt_run(tmp_path / "all" / "d1")
    results = load_results([tmp_path / "all"])
    assert results.episodes is not None and results.curves is not None and len(results.runs) == 2


@pytest.mark.parametrize("damage", ["missing-column", "not-csv", "text-rewards", "mixed-settings", "empty"])
def test_bad_runs_name_the_problem(damage, tmp_path) -> None:
    run = crossplay_run(tmp_path / "x")
    paths = [run]
    if damage == "missing-column":
        pd.read_csv(run / "episodes.csv").drop(columns="normal_reward").to_csv(run / "episodes.csv", index=False)
        match = "episodes.csv: missing columns normal_reward"
    elif damage == "not-csv":
        (run / "episodes.csv").write_bytes(b"\x00\xff garbage \"unterminated")
        match = "episodes.csv"
    elif damage == "text-rewards":
        frame = pd.read_csv(run / "episodes.csv")
        frame["normal_reward"] = "high"
        frame.to_csv(run / "episodes.csv", index=False)
        match = "non-numeric values in normal_reward"
    elif damage == "mixed-settings":
        paths.append(crossplay_run(tmp_path / "y", deterministic=True))
        match = "different settings"
    else:
        (tmp_path / "empty").mkdir()
        paths = [tmp_path / "empty"]
        match = "no cross-play, disruption, stress or training results"
    with pytest.raises(ReportError, match=match):
        write_report(paths, tmp_path / "report")


def test_runs_of_other_code_or_configuration_sets_are_not_mixed_unless_asked(tmp_path) -> None:
    same = [crossplay_run(tmp_path / "a"), crossplay_run(tmp_path / "b")]
    assert load_results(same).mixed == []
    for name, change, problem in (("other-code", {"code_version": "other"},
                                   "made by different code versions (test, other)"),
                                  ("other-set", {"configuration_sets": {"keep-away": "def"}},
                                   "evaluated on different keep-away configuration sets")):
        run = crossplay_run(tmp_path / name)
        (run / "run.json").write_text(json.dumps({**json.loads((run / "run.json").read_text()), **change}))
        with pytest.raises(ReportError, match=re.escape(f"{same[0]} and {run} were {problem}") + ".*--allow-mixed"):
            load_results([same[0], run])
        assert load_results([same[0], run], allow_mixed=True).mixed == [f"{same[0]} and {run} were {problem}"]
        done = CliRunner().invoke(app, ["report", str(same[0]), str(run), "--out", str(tmp_path / "report")])
        assert done.exit_code == 1 and done.stderr.count("\n") == 1 and problem in done.stderr
        assert not (tmp_path / "report").exists()
    other_scenario = crossplay_run(tmp_path / "pp")
    (other_scenario / "run.json").write_text(json.dumps({**json.loads((other_scenario / "run.json").read_text()),
                                                         "configuration_sets": {"predator-prey": "xyz"}}))
    assert load_results([same[0], other_scenario]).mixed == []  # sets of different scenarios do not clash


@pytest.mark.parametrize(("flag", "value", "message"), [("--margin", "-0.1", "positive fraction"),
                                                         ("--margin", "nan", "positive fraction"),
                                                         ("--pairs", "some", "unknown --pairs")])
def test_bad_report_settings_are_one_line_errors(flag: str, value: str, message: str, tmp_path) -> None:
    run = crossplay_run(tmp_path / "x")
    done = CliRunner().invoke(app, ["report", str(run), "--out", str(tmp_path / "report"), flag, value])
    assert done.exit_code == 1 and done.stderr.count("\n") == 1 and message in done.stderr
    assert not (tmp_path / "report").exists()


def test_the_report_records_its_settings_and_margins(tmp_path) -> None:
    """The margin is a fraction of the trained-versus-random gap; it and the pairs rule land in run.json and
    REPORT.md."""
    effects = {**PAPER, **{(env, a, b): -20.0 for env in ("keep-away", "predator-prey")
                           for a, b in (("random", "maddpg"), ("random", "m3ddpg"), ("maddpg", "random"),
                                        ("m3ddpg", "random"), ("random", "random"))}}
    run = tmp_path / "x"
    run.mkdir()
    synthetic_episodes(effects, noise=1.0).to_csv(run / "episodes.csv", index=False)
    (run / "run.json").write_text(json.dumps({"command": ["arena", "crossplay"], "settings": {}}))
    done = CliRunner().invoke(app, ["report", str(run), "--out", str(tmp_path / "report"), "--margin", "0.2"])
    assert done.exit_code == 0, done.stderr
    recorded = json.loads((tmp_path / "report" / "run.json").read_text())
    assert recorded["settings"] == {"margin": 0.2, "pairs": "cross-run"}
    trained = {"keep-away": (-5 - 6 - 7 - 9) / 4, "predator-prey": (10 + 30 + 5 + 20) / 4}
    for env, mean in trained.items():  # cross-run means of synthetic teams that play exactly their effects
        assert recorded["margins"][env] == pytest.approx(0.2 * abs(mean + 20.0), abs=0.1)
    assert "0.2 x the scenario's trained-versus-random gap" in (tmp_path / "report" / "REPORT.md").read_text()


def test_episodes_export_to_csv(tmp_path) -> None:
    """A cross-play's episodes.parquet comes back as the CSV users know, row for row; a folder that is not a
    cross-play run is a one-line error."""
    run = tmp_path / "x"
    run.mkdir()
    episodes = synthetic_episodes(PAPER, noise=1.0)
    write_parquet(episodes, run / "episodes.parquet")
    done = CliRunner().invoke(app, ["export-episodes", str(run)])
    assert done.exit_code == 0, done.stderr
    pd.testing.assert_frame_equal(pd.read_csv(run / "episodes.csv"), episodes, check_dtype=False)
    (tmp_path / "empty").mkdir()
    refused = CliRunner().invoke(app, ["export-episodes", str(tmp_path / "empty")])
    assert refused.exit_code == 1 and "not a cross-play run" in refused.stderr


def test_stress_runs_combine_as_categories_and_count_a_repeated_result_once(tmp_path) -> None:
    """Two stress runs with different teams and threats load as one table whose labels stay categorical (as
    strings a record's tens of millions of rows would not fit in memory), each label read back as written, and
    a result both runs hold is counted once."""
    base = synthetic_episodes(PAPER, noise=1.0)
    base = base[base["env"] == "keep-away"].assign(threat="obs-noise", variant="obs-noise", side="normal",
                                                 strength=0.1)
    other = base[base["normal_algo"] == "maddpg"].assign(threat="mass-shift", variant="mass-shift")
    for name, frame in (("a", base), ("b", pd.concat([other, base.head(7)]))):  # b repeats 7 of a's results
        (tmp_path / name).mkdir()
        write_parquet(frame, tmp_path / name / "stress_episodes.parquet")
        (tmp_path / name / "run.json").write_text(json.dumps({"command": ["arena", "stress"], "settings": {}}))
    stress = load_results([tmp_path / "a", tmp_path / "b"]).stress
    assert stress is not None and len(stress) == len(base) + len(other)
    labels = ["env", "normal_checkpoint", "adversary_sha256", "threat", "variant", "side"]
    assert all(isinstance(stress[c].dtype, pd.CategoricalDtype) for c in labels)
    expected = pd.concat([base, other], ignore_index=True)
    for column in labels:
        assert list(stress[column].astype(str)) == list(expected[column].astype(str)), column
