"""The model zoo: the shipped manifest verifies, tampering is caught, the plan and the alpha-selection rule, and a
small build end to end (skip finished members, pick up an already trained one, choose alpha, train M3DDPG)."""

from __future__ import annotations

import csv
import json
import shlex
import shutil
from dataclasses import replace
from pathlib import Path

import pandas as pd
import pytest
import torch
from typer.testing import CliRunner

from agents.checkpoint import save_tensors, sha256_file
from agents.learner import Hyperparameters
from agents.model_zoo import ZOO_DIR, ZooError, add_member, member_dir, read_manifest, verify, write_manifest
from agents.training import TrainConfig, train
from arena.cli import app
from results.training_time import training_time
from tournaments import crossplay
from tournaments.evaluation import EvaluationSettings
from tournaments.population import default_population, teams
from tournaments.scheduling import Execution
from tournaments.zoo_training import (
    ALPHA_GRID,
    MemberPlan,
    ZooPlan,
    build,
    build_order,
    first_stage,
    plan_progress,
    planned,
    second_stage,
    select_alpha,
    selections,
)

runner = CliRunner()
QUICK = Hyperparameters(batch_size=32, buffer_size=2_000, learning_starts=200)


def test_the_shipped_zoo_verifies_and_follows_its_plan() -> None:
    assert verify(ZOO_DIR) == []
    chosen = selections(ZOO_DIR)
    plan = ZooPlan.from_dict(json.loads((ZOO_DIR / "plan.json").read_text()))
    members = {m.path: m for m in first_stage(plan) + second_stage(plan, {e: v["alpha"] for e, v in chosen.items()})}
    for entry in read_manifest(ZOO_DIR):  # a member of the plan, trained by its command
        member = members[entry.path]
        assert (entry.env, entry.algo, entry.seed, entry.alpha, entry.purpose) == (
            member.scenario, member.algo, member.seed, member.alpha, member.purpose)
        assert entry.command == member.command(plan) and entry.episodes == 60_000 and entry.profile == "mpe2"
        if entry.purpose == "alpha-sensitivity":  # M3DDPG at the alphas the selection did not choose
            assert entry.alpha != chosen[entry.env]["alpha"] and entry.seed in plan.sensitivity_seeds


def small_run(tmp_path, name: str = "run", algo: str = "maddpg"):
    config = TrainConfig("keep-away", normal_algo=algo, adversary_algo=algo, episodes=40, num_envs=20, hp=QUICK)
    return train(config, tmp_path / name)


def test_members_are_listed_and_tampering_is_caught(tmp_path) -> None:
    zoo = tmp_path / "zoo"
    entry = add_member(small_run(tmp_path), "keep-away/maddpg/seed-0", "zoo", "arena train ...", zoo)
    assert read_manifest(zoo) == [entry] and verify(zoo) == []
    assert sorted(p.name for p in member_dir(zoo, entry.path).iterdir()) == ["curve.csv", "meta.json",
                                                                              "weights.safetensors"]
    assert (entry.env, entry.algo, entry.seed, entry.alpha, entry.episodes) == ("keep-away", "maddpg", 0, None, 40)
    (tmp_path / "plain").mkdir()  # a member folder is as readable as any folder made here, not private to its writer
    assert member_dir(zoo, entry.path).stat().st_mode == (tmp_path / "plain").stat().st_mode

    write_manifest([replace(entry, seed=3)], zoo)  # a row that disagrees with meta.json
    assert any("seed disagree" in problem for problem in verify(zoo))
    write_manifest([replace(entry, sha256="0" * 64)], zoo)
    assert any("sha256" in problem for problem in verify(zoo))
    write_manifest([entry], zoo)
    weights = member_dir(zoo, entry.path) / "weights.safetensors"
    weights.write_bytes(weights.read_bytes()[:-4] + b"oops")
    assert any("corrupt" in problem for problem in verify(zoo))


def test_manifest_paths_cannot_leave_the_zoo(tmp_path) -> None:
    zoo = tmp_path / "zoo"
    entry = add_member(small_run(tmp_path), "keep-away/maddpg/seed-0", "zoo", "arena train ...", zoo)
    for bad in ("../outside", "/etc", "keep-away/../../x", ""):
        with pytest.raises(ZooError, match="plain relative path"):
            member_dir(zoo, bad)
    shutil.copytree(member_dir(zoo, entry.path), tmp_path / "elsewhere")
    (zoo / "linked").symlink_to(tmp_path / "elsewhere")
    write_manifest([entry, replace(entry, path="linked")], zoo)
    assert any("symlink" in problem for problem in verify(zoo))
    write_manifest([entry], zoo)
    shutil.copytree(member_dir(zoo, entry.path), zoo / "keep-away" / "maddpg" / "seed-9")
    assert any("does not list" in problem for problem in verify(zoo))  # an orphan checkpoint
    with (zoo / "manifest.csv").open("a") as handle:
        handle.write("keep-away,td3,0,,40,mpe2,zoo,x,y,z,1.0,m\n")
    assert any("unknown" in problem for problem in verify(zoo))
    write_manifest([entry], zoo)
    with (zoo / "manifest.csv").open("a") as handle:
        handle.write("keep-away,maddpg,1,,40\n")  # a row cut short
    assert any("fields" in problem for problem in verify(zoo))


def test_the_plan() -> None:
    plan = ZooPlan()
    first = first_stage(plan)
    assert [m.algo for m in first[:40]] == ["maddpg"] * 40  # MADDPG first: the selection scores against it
    assert len(first) == 40 + 4 * 3 * 2 + 40  # MADDPG (10 seeds), selection (3 alphas x 2 seeds), DDPG
    assert {m.alpha for m in first if m.purpose == "alpha-selection"} == set(ALPHA_GRID) == {0.1, 0.01, 0.001}
    assert not {m.seed for m in first if m.purpose == "alpha-selection"} & set(plan.seeds)
    later = second_stage(plan, {"keep-away": 0.01})  # M3DDPG at the chosen alpha, then at the other two
    assert [(m.purpose, m.alpha) for m in later] == [("zoo", 0.01)] * 10 + [("alpha-sensitivity", 0.1)] * 5 + [
        ("alpha-sensitivity", 0.001)] * 5
    assert later[-1].path == "alpha-sensitivity/keep-away/alpha-0.001/seed-4"
    # the selection's needs first, then the zoo seed by seed (every algorithm and scenario), sensitivity runs last
    order = build_order(first + second_stage(plan, dict.fromkeys(plan.scenarios, 0.01)), plan)
    assert len(order) == len(first) + 4 * (10 + 2 * 5)
    assert {(m.algo, m.purpose) for m in order[:36]} == {("maddpg", "zoo"), ("m3ddpg", "alpha-selection")}
    zoo_part = order[36:36 + 4 * 3 * 10 - 12]
    assert [m.seed for m in zoo_part] == sorted(m.seed for m in zoo_part) and zoo_part[0].seed == 0
    assert {m.purpose for m in order[36 + len(zoo_part):]} == {"alpha-sensitivity"}
    # the shipped zoo's first plan (3 seeds, no sensitivity runs) grows into this one, and no other way
    first_plan = {key: value for key, value in replace(plan, seeds=(0, 1, 2), sensitivity_seeds=()).as_dict().items()
                  if key not in ("sensitivity_seeds", "selection_opponent_seeds")}
    assert plan.extends(first_plan) and plan.extends(plan.as_dict())
    assert ZooPlan.from_dict(first_plan).sensitivity_seeds == () and planned(ZooPlan.from_dict(first_plan)) == 60
    with pytest.raises(ZooError, match="unknown fields"):
        ZooPlan.from_dict({**first_plan, "mystery": 1})
    assert not replace(plan, seeds=(0, 1)).extends(first_plan)
    assert not replace(plan, episodes=30_000).extends(first_plan)
    assert not replace(plan, selection_opponent_seeds=(0, 1)).extends(first_plan)
    member = MemberPlan("keep-away", "m3ddpg", 1, 0.01, "zoo")
    assert member.command(plan) == ("arena train --env keep-away --algo m3ddpg --alpha 0.01 --seed 1 "
                                    "--episodes 60000 --num-envs 100 --profile mpe2")
    assert member.config(plan).hp.alpha == 0.01 and member.config(plan).episodes == 60_000
    with pytest.raises(ValueError, match="selection seeds"):
        ZooPlan(selection_seeds=(0,))
    with pytest.raises(ValueError, match="selection seeds"):
        ZooPlan(sensitivity_seeds=(100,))
    with pytest.raises(ValueError, match="selection-opponent-seeds"):
        ZooPlan(seeds=(5,))
    with pytest.raises(ValueError, match="held-out"):
        ZooPlan(selection_first_config=100)
    for bad in ({"seeds": (0, 0)}, {"alpha_grid": (0.1, 0.1)}, {"seeds": ()}, {"algorithms": ("td3",)}):
        with pytest.raises(ValueError):
            ZooPlan(**bad)
    with pytest.raises(ValueError, match="selection-configs"):
        ZooPlan(selection_configs=5000)


def test_the_selection_rule() -> None:
    """Score = normal return as the normal team minus the MADDPG normal team's return against it; highest wins;
    a tie goes to the smaller alpha."""
    rows = []
    table = {0.1: (-5.0, -4.0), 0.01: (-3.0, -6.0), 0.001: (-4.0, -7.0)}  # (as normal, against it)
    for alpha, (as_normal, against) in table.items():
        for seed in (100, 101):
            rows += [{"alpha": alpha, "selection_seed": seed, "maddpg_seed": 0, "m3ddpg_role": "normal",
                      "normal_return": as_normal + seed - 100},
                     {"alpha": alpha, "selection_seed": seed, "maddpg_seed": 0, "m3ddpg_role": "adversary",
                      "normal_return": against}]
    chosen, scores = select_alpha(pd.DataFrame(rows))
    assert scores == {0.1: -0.5, 0.01: 3.5, 0.001: 3.5} and chosen == 0.001
    rows[0]["normal_return"] = float("nan")  # a diverged selection run is an error, not a skipped alpha
    with pytest.raises(ZooError, match="not all finite"):
        select_alpha(pd.DataFrame(rows))


def test_a_small_build_end_to_end(tmp_path) -> None:
    zoo, work = tmp_path / "zoo", tmp_path / "work"
    plan = ZooPlan(scenarios=("keep-away",), seeds=(0,), alpha_grid=(0.1, 0.01), selection_seeds=(5,),
                   sensitivity_seeds=(), selection_configs=16, episodes=40, num_envs=20)
    ddpg = MemberPlan("keep-away", "ddpg", 0, None, "zoo")
    # as a stopped build leaves a member that finished training but was not yet copied into the zoo
    trained = json.loads((train(ddpg.config(plan), work / ddpg.path) / "meta.json").read_text())
    events = []
    entries = build(plan, Execution(jobs=1), zoo, work, events.append)
    assert sorted((e.purpose, e.algo, e.alpha) for e in entries) == [
        ("alpha-selection", "m3ddpg", 0.01), ("alpha-selection", "m3ddpg", 0.1), ("zoo", "ddpg", None),
        ("zoo", "m3ddpg", selections(zoo)["keep-away"]["alpha"]), ("zoo", "maddpg", None)]
    assert verify(zoo) == []
    assert not list(work.rglob("training_state.*"))  # finished members keep no replay
    assert [e.kind for e in events] == ["start", "member", "member", "member", "member", "alpha", "member"]
    assert (events[0].done, events[-1].done, events[-1].total) == (0, 5, 5)
    taken = next(e for e in entries if e.algo == "ddpg")  # taken over, not trained again (same wall time)
    assert (taken.sha256, taken.wall_time_s) == (trained["weights_sha256"], trained["wall_time_s"])
    with (zoo / "alpha_selection.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 2 * 1 * 2  # two selection runs x one MADDPG member x two roles
    assert plan_progress(zoo) == (5, 5, [])
    stamps = {e.path: (zoo / e.path / "weights.safetensors").stat().st_mtime_ns for e in entries}
    assert build(plan, Execution(jobs=1), zoo, work) == entries  # nothing left to train
    assert stamps == {e.path: (zoo / e.path / "weights.safetensors").stat().st_mtime_ns for e in entries}
    with pytest.raises(ValueError, match="another plan"):
        build(replace(plan, seeds=(1,)), Execution(jobs=1), zoo, work)
    # the plan grows by a seed and a sensitivity seed: the alpha stays chosen (no selection is rerun), and the new
    # M3DDPG members train beside the first stage's, at the chosen alpha and at the other one
    alpha = selections(zoo)["keep-away"]["alpha"]
    (zoo / "plan.json").write_text(json.dumps(replace(plan, seeds=(0, 1), sensitivity_seeds=(0,)).as_dict()))
    assert plan_progress(zoo)[:2] == (5, 9) and plan_progress(zoo)[2][-1].startswith("alpha-sensitivity/")
    grown = build(replace(plan, seeds=(0, 1), sensitivity_seeds=(0,)), Execution(jobs=1, batch=5), zoo, work)
    assert sorted(e.path for e in grown if e not in entries) == [
        f"alpha-sensitivity/keep-away/alpha-{0.1 if alpha == 0.01 else 0.01:g}/seed-0", "keep-away/ddpg/seed-1",
        "keep-away/m3ddpg/seed-1", "keep-away/maddpg/seed-1"]
    assert {e.alpha for e in grown if e.algo == "m3ddpg" and e.purpose == "zoo"} == {alpha}
    assert verify(zoo) == [] and selections(zoo)["keep-away"]["alpha"] == alpha
    with (zoo / "alpha_selection.csv").open() as handle:
        assert len(list(csv.DictReader(handle))) == len(rows)
    # a population from the zoo is its members, never the alpha-selection or alpha-sensitivity runs
    assert sorted(p.relative_to(zoo).as_posix() for p in default_population(zoo=zoo)) == [
        f"keep-away/{algo}/seed-{seed}" for algo in ("ddpg", "m3ddpg", "maddpg") for seed in (0, 1)]
    assert [p.relative_to(zoo).parts[0] for p in default_population(("alpha-sensitivity",), zoo)] == [
        "alpha-sensitivity"]


def test_members_trained_as_one_batch_equal_their_manifest_commands(tmp_path) -> None:
    """Two members of different algorithms train as one batch (they share the batch's wall time), and each one's
    weights are, to the bit, those its manifest command gives alone (1,100 episodes: 19 update rounds)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # bit identity is a claim about one thread count
    try:
        plan = ZooPlan(scenarios=("keep-away",), algorithms=("maddpg", "ddpg"), seeds=(3,), episodes=1_100)
        entries = build(plan, Execution(jobs=1, batch=2), tmp_path / "zoo", tmp_path / "work")
        assert sorted(e.algo for e in entries) == ["ddpg", "maddpg"] and len({e.wall_time_s for e in entries}) == 1
        for entry in entries:
            lone = tmp_path / "lone" / entry.algo
            words = shlex.split(entry.command)
            result = runner.invoke(app, [*words[1:], "--out", str(lone)])
            assert result.exit_code == 0, result.output
            assert sha256_file(lone / "weights.safetensors") == entry.sha256, entry.command
    finally:
        torch.set_num_threads(threads)


def test_named_populations_zoo_and_random(tmp_path) -> None:
    """`--population zoo` is the shipped zoo's members (what no --population means), `random` a team of
    uniformly random actions per scenario: zero weights, so zero logits, under the algorithm name `random`."""
    members = teams(["zoo", "random"], ["keep-away"])["keep-away"]
    listed = [e for e in read_manifest(ZOO_DIR) if e.purpose == "zoo" and e.env == "keep-away"]
    assert [m.label for m in members[:-1]] == [f"zoo/{e.path}" for e in listed]
    assert [m.label for m in teams([], ["keep-away"])["keep-away"]] == [m.label for m in members[:-1]]
    baseline = members[-1]
    assert (baseline.label, baseline.algorithm("normal"), baseline.algorithm("adversary")) == (
        "random/keep-away", "random", "random")
    obs = {agent: torch.randn(7, dim) for agent, dim in zip(baseline.checkpoint.spec.agents,
                                                            baseline.checkpoint.spec.obs_dims, strict=True)}
    assert torch.equal(baseline.team("normal").logits(obs), torch.zeros(1, 7, 5))
    save_tensors(Path(tmp_path) / "weights.safetensors", baseline.checkpoint.tensors)  # the hash of the weights
    assert sha256_file(Path(tmp_path) / "weights.safetensors") == baseline.sha256  # it would write


def test_the_shipped_zoo_plays_a_few_configurations(tmp_path) -> None:
    """`arena crossplay` on members of the shipped zoo (two per scenario, to keep the suite fast: a cell always
    steps the full block of worlds), on four configurations per cell."""
    entries = [e for e in read_manifest(ZOO_DIR) if e.purpose == "zoo"]
    assert entries, "the shipped zoo lists no members"
    scenarios = sorted({e.env for e in entries})
    chosen = [e for s in scenarios for e in [x for x in entries if x.env == s][:2]]
    outcome = crossplay.run(scenarios, [member_dir(ZOO_DIR, e.path) for e in chosen], EvaluationSettings(count=4),
                            tmp_path / "xp", Execution(jobs=1, cache=tmp_path / "cache"))
    per_scenario = pd.Series([e.env for e in chosen]).value_counts()
    assert outcome.cells == sum(count**2 for count in per_scenario)  # every normal team x every adversary
    episodes = pd.read_parquet(tmp_path / "xp" / "episodes.parquet")
    assert len(episodes) == 4 * outcome.cells and episodes.normal_reward.notna().all()


def test_the_zoo_commands(tmp_path) -> None:
    """`arena zoo verify` and `arena zoo list` on the shipped zoo, and a damaged copy refused in one line."""
    verified = runner.invoke(app, ["zoo", "verify"])
    assert verified.exit_code == 0 and verified.output.startswith("ok: "), verified.output
    listed = runner.invoke(app, ["zoo", "list"])
    assert listed.exit_code == 0 and f"({len(read_manifest(ZOO_DIR))} members)" in listed.output
    done, total, todo = plan_progress(ZOO_DIR)
    assert done == len(read_manifest(ZOO_DIR)) and total - done == len(todo)  # every alpha is chosen
    assert f"{done} of the plan's {total} members in the zoo" in listed.output
    shutil.copytree(ZOO_DIR, tmp_path / "zoo")
    entry = read_manifest(tmp_path / "zoo")[0]
    (tmp_path / "zoo" / entry.path / "curve.csv").unlink()
    damaged = runner.invoke(app, ["zoo", "verify", "--zoo", str(tmp_path / "zoo")])
    assert damaged.exit_code == 1 and "holds" in damaged.output and "1 problem(s)" in damaged.output
    missing = runner.invoke(app, ["zoo", "verify", "--zoo", str(tmp_path / "typo")])
    assert missing.exit_code == 1 and "no manifest" in missing.output


def test_training_time_counts_a_batch_once_and_shares_its_wall_time() -> None:
    """Members of one scenario and machine with the same wall time are one batch (their rows carry the batch's
    time): its process-seconds count once and each member is charged its share; `arena zoo time` shows the
    shipped zoo's."""
    entry = read_manifest(ZOO_DIR)[0]
    batch = [replace(entry, env="keep-away", seed=seed, wall_time_s=900.0) for seed in (3, 4, 5)]
    lone = [replace(entry, env="keep-away", seed=6, wall_time_s=100.0),
            replace(entry, env="keep-away", seed=7, wall_time_s=900.0, machine="another machine"),
            replace(entry, env="predator-prey", seed=3, wall_time_s=900.0)]
    table = training_time(batch + lone).set_index(["purpose", "env"])
    keep_away, everything = table.loc[(entry.purpose, "keep-away")], table.loc[("all", "all")]
    assert (keep_away.members, keep_away.batches, keep_away.process_s) == (5, 3, 900.0 + 100.0 + 900.0)
    assert (keep_away.median_s, keep_away.least_s, keep_away.most_s) == (300.0, 100.0, 900.0)
    assert (everything.members, everything.batches, everything.process_s) == (6, 4, 2800.0)
    with pytest.raises(ZooError, match="no members"):
        training_time([])
    shown = runner.invoke(app, ["zoo", "time"])
    assert shown.exit_code == 0, shown.output
    total = training_time(read_manifest(ZOO_DIR)).iloc[-1]
    assert f"{total.process_s:.3f}" in shown.output and f"{len(read_manifest(ZOO_DIR))}" in shown.output
