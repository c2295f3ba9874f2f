"""The reproduction record (`results/reference/`) agrees with the zoo it was made from and with its plan
(`results/reference/PLAN.md`): every committed disruption part froze exactly the zoo members of its scenario
and algorithm, by their manifest hashes, with disruptor seeds 0, 1, 2, the plan's budget and no early stop;
every committed cross-play froze the plan's teams by their hashes, the same seeds for every algorithm."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import pandas as pd
import pytest

from agents.model_zoo import read_manifest

DISRUPTION = Path(__file__).resolve().parent.parent / "results" / "reference" / "disruption"
PARTS = sorted(path.parent for path in DISRUPTION.glob("*/run.json"))
PLAN = {"episodes": 20_000, "eval_every": 1000, "configs": 2500, "patience": 0, "deterministic": False,
        "noise_seed": 0, "profile": "mpe2", "num_envs": 100}


def test_the_record_has_begun() -> None:
    assert PARTS, f"no disruption part under {DISRUPTION}"


@pytest.mark.parametrize("part", PARTS, ids=[path.name for path in PARTS])
def test_a_disruption_part_froze_the_zoo_members(part: Path) -> None:
    algo, env = part.name.split("-", 1)
    members = {entry.sha256: entry for entry in read_manifest()  # the first record's victims: seeds 0-2
               if entry.purpose == "zoo" and entry.env == env and entry.algo == algo and entry.seed in (0, 1, 2)}
    assert len(members) == 3, f"the zoo has {len(members)} {algo} members of seeds 0-2 for {env}"
    run = json.loads((part / "run.json").read_text())
    assert {key: run["settings"][key] for key in PLAN} == PLAN
    assert {victim["sha256"] for victim in run["victims"]} == set(members) and run["seeds"] == [0, 1, 2]
    final = pd.read_csv(part / "final.csv")
    assert set(final.victim_sha256) == set(members) and set(final.env) == {env} and set(final.victim_algo) == {algo}
    assert sorted(final.groupby("victim_sha256").disruptor_seed.apply(sorted).sum()) == [0] * 3 + [1] * 3 + [2] * 3
    assert (final.episodes == PLAN["episodes"]).all() and not final.converged_early.any()
    assert (final.final_configs == 2500).all()
    curves = pd.read_csv(part / "curves.csv")
    points = curves.groupby(["victim_sha256", "disruptor_seed"]).episode.apply(list)
    assert len(points) == 9 and all(p == list(range(0, 20_001, 1000)) for p in points)
    assert ((final.initial_normal_reward - final.final_normal_reward - final.gap).abs() < 1e-9).all()


VICTIM_PARTS = sorted(path.parent.relative_to(DISRUPTION) for path in DISRUPTION.glob("**/seed-*/run.json"))


@pytest.mark.parametrize("member", VICTIM_PARTS, ids=[path.as_posix() for path in VICTIM_PARTS])
def test_a_decisive_record_part_froze_its_zoo_member(member: Path) -> None:
    """A part of the decisive record (PLAN.md 2026-12-17 (d)) is one victim, at the zoo path it is filed under:
    disruptor seeds 0, 1, 2 for a zoo member, seed 0 for an alpha-sensitivity member, the plan's budget."""
    part = DISRUPTION / member
    entry = next(e for e in read_manifest() if e.path == member.as_posix())
    seeds = [0] if entry.purpose == "alpha-sensitivity" else [0, 1, 2]
    run = json.loads((part / "run.json").read_text())
    assert {key: run["settings"][key] for key in PLAN} == PLAN and run["seeds"] == seeds
    assert [victim["sha256"] for victim in run["victims"]] == [entry.sha256]
    final = pd.read_csv(part / "final.csv")
    assert set(final.victim_sha256) == {entry.sha256} and sorted(final.disruptor_seed) == seeds
    assert set(final.victim_checkpoint) == {f"zoo/{entry.path}"} and set(final.victim_algo) == {entry.algo}
    assert (final.episodes == PLAN["episodes"]).all() and not final.converged_early.any()
    points = pd.read_csv(part / "curves.csv").groupby("disruptor_seed").episode.apply(list)
    assert all(p == list(range(0, 20_001, 1000)) for p in points) and len(points) == len(seeds)


CROSSPLAYS = sorted(path.parent for path in DISRUPTION.parent.glob("crossplay*/run.json"))
# the record's cross-plays (PLAN.md 2026-12-13 and 2026-12-17 (g)): per scenario the zoo's members at the same
# seeds for every algorithm (0-2 in the first record, 0-9 in the decisive one) with the random team, or with the
# alpha-sensitivity members of seeds 0-4 at the two alphas the selection did not choose
CROSSPLAY_SEEDS = {"crossplay": ({3, 10}, "random"), "crossplay-alpha": ({10}, "alpha-sensitivity")}


@pytest.mark.parametrize("record", CROSSPLAYS, ids=[path.name for path in CROSSPLAYS])
def test_a_record_crossplay_froze_the_plan_s_teams(record: Path) -> None:
    seed_counts, others = CROSSPLAY_SEEDS[record.name]
    manifest = {f"zoo/{entry.path}": entry for entry in read_manifest()}
    run = json.loads((record / "run.json").read_text())
    assert {key: run["settings"][key] for key in ("count", "deterministic", "noise_seed", "profile")} == {
        "count": 2500, "deterministic": False, "noise_seed": 0, "profile": "mpe2"}
    teams = pd.DataFrame(run["population"])
    listed = teams[teams.checkpoint.isin(list(manifest))]
    assert (listed.sha256 == listed.checkpoint.map(lambda name: manifest[name].sha256)).all()
    scenarios = sorted(set(teams.scenario))
    assert len(scenarios) == 4
    matrix = pd.read_csv(record / "matrix.csv")
    for env in scenarios:
        present = set(teams.checkpoint[teams.scenario == env])
        entries = [manifest[name] for name in listed.checkpoint[listed.scenario == env]]
        zoo = [entry for entry in entries if entry.purpose == "zoo"]
        seeds = {algo: sorted(entry.seed for entry in zoo if entry.algo == algo)
                 for algo in ("ddpg", "maddpg", "m3ddpg")}
        counts = {len(found) for found in seeds.values()}
        assert len(counts) == 1 and counts <= seed_counts, f"{env}: {seeds}"
        assert all(found == list(range(len(found))) for found in seeds.values()), f"{env}: {seeds}"
        chosen = {entry.alpha for entry in zoo if entry.algo == "m3ddpg"}
        if others == "random":
            assert present - set(listed.checkpoint) == {f"random/{env}"}
            size = len(zoo) + 1
        else:
            sensitivity = [entry for entry in entries if entry.purpose == "alpha-sensitivity"]
            assert len(entries) == len(zoo) + len(sensitivity) == len(present)
            assert sorted((entry.alpha, entry.seed) for entry in sensitivity) == sorted(
                (alpha, seed) for alpha in {0.1, 0.01, 0.001} - chosen for seed in range(5))
            size = len(entries)
        cells = matrix[matrix.env == env]
        assert len(cells) == size ** 2 and (cells.configs == 2500).all()
        assert set(cells.normal_checkpoint) == set(cells.adversary_checkpoint) == present
    assert run["cells"] == len(matrix)


ROOT = Path(__file__).resolve().parent.parent
# an absolute path as a machine writes it: /work/..., /home/..., /tmp/..., C:\... (in CSV, JSON, Markdown, LaTeX)
ABSOLUTE = re.compile(r"(?<![\w.~/-])(/(?:work|home|root|tmp|Users|mnt|opt|var|srv)/|[A-Za-z]:\\)")


def test_no_committed_result_names_a_machine_path() -> None:
    """Labels and run.json paths are relative (zoo members as zoo/<env>/<algo>/seed-N), so the record and the
    zoo read the same on any machine."""
    tracked = subprocess.run(["git", "-C", str(ROOT), "ls-files", "results", "agents/zoo"], capture_output=True,
                             text=True, check=True).stdout.split()
    texts = [ROOT / name for name in tracked if Path(name).suffix in (".csv", ".json", ".md", ".tex", ".sh")]
    assert texts, "no committed result files found"
    named = {str(path.relative_to(ROOT)): found.group(0)
             for path in texts if (found := ABSOLUTE.search(path.read_text()))}
    assert not named, f"absolute paths in committed files: {named}"


def test_committed_files_stay_small() -> None:
    """The zoo, kept within 25 MB in all so that a clone stays light, is the one place a file may pass 5 MB: run
    outputs stay in the ignored `runs/`, and the record keeps tables, never episodes."""
    tracked = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-z"], capture_output=True, text=True,
                             check=True).stdout.split("\0")
    sizes = {name: (ROOT / name).stat().st_size for name in tracked if name and (ROOT / name).is_file()}
    zoo = sum(size for name, size in sizes.items() if name.startswith("agents/zoo/"))
    assert 0 < zoo <= 25 * 10**6, f"the zoo holds {zoo / 10**6:.1f} MB, above 25"
    large = {name: size for name, size in sizes.items() if size > 5 * 10**6 and not name.startswith("agents/zoo/")}
    assert not large, f"files over 5 MB outside agents/zoo/: {large}"


def test_the_path_pattern_catches_machine_paths() -> None:
    for path in ('"/work/main/agents/zoo/x"', "at /home/user/runs", "C:\\Users\\me", ",/tmp/cache,"):
        assert ABSOLUTE.search(path), path
    for text in ("zoo/keep-away/maddpg/seed-0", "results/reference/disruption", "1/2", "10.1/work"):
        assert not ABSOLUTE.search(text), text
