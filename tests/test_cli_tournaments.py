"""`arena crossplay` and `arena disrupt` as a user drives them: outputs, the cache, and bad input refused in one
line with results already in --out untouched (kills, concurrent runs and a dask cluster: tests/test_faults.py)."""

from __future__ import annotations

import json
import subprocess
import sys

import pandas as pd
import pytest

from agents.training import untrained_checkpoint
from arena.files import relative_path
from tests.command_line import Done, in_process

TINY_DISRUPT = ["--episodes", "300", "--eval-every", "100", "--num-envs", "50", "--learning-starts", "2000",
                "--batch-size", "128", "--buffer-size", "20000"]


def arena(*args: str, timeout: int = 300, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "arena.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd)


def assert_one_line_error(done: subprocess.CompletedProcess | Done, *fragments: str) -> None:
    assert done.returncode != 0
    assert "Traceback" not in done.stderr and "Traceback" not in done.stdout
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), done.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


@pytest.fixture(scope="module")
def zoo(tmp_path_factory):
    root = tmp_path_factory.mktemp("zoo")
    for scenario in ("keep-away", "physical-deception"):
        untrained_checkpoint(root / f"{scenario}-maddpg", scenario, "maddpg", seed=0)
        untrained_checkpoint(root / f"{scenario}-m3ddpg", scenario, "m3ddpg", seed=1)
    return root


def test_crossplay_writes_tables_and_a_rerun_comes_from_the_cache(zoo, tmp_path) -> None:
    out, cache = tmp_path / "out", tmp_path / "cache"
    args = ["crossplay", "--envs", "simple_push,physical-deception", "--population", str(zoo), "--configs", "60",
            "--jobs", "2", "--out", str(out), "--cache", str(cache)]
    done = arena(*args)
    assert done.returncode == 0, done.stderr
    assert "8 cells (0 from the cache)" in done.stdout and "keep-away" in done.stdout
    episodes = pd.read_parquet(out / "episodes.parquet")
    matrix = pd.read_csv(out / "matrix.csv")
    assert len(episodes) == 8 * 60 and len(matrix) == 8
    assert set(episodes.normal_algo) == set(episodes.adversary_algo) == {"maddpg", "m3ddpg"}
    run = json.loads((out / "run.json").read_text())
    assert run["settings"]["count"] == 60 and len(run["population"]) == 4
    assert set(run["configuration_sets"]) == {"keep-away", "physical-deception"}
    assert (out / "report" / "REPORT.md").is_file() and (out / "report" / "figure2.png").is_file()
    again = in_process(*args, "--no-report")
    assert again.returncode == 0, again.stderr
    assert "8 cells (8 from the cache)" in again.stdout
    pd.testing.assert_frame_equal(pd.read_parquet(out / "episodes.parquet"), episodes)


def test_disrupt_trains_against_frozen_teams_and_writes_curves(zoo, tmp_path) -> None:
    out = tmp_path / "out"
    done = arena("disrupt", "--victim", "m3ddpg", "--population", str(zoo), "--envs", "keep-away", "--seeds",
                 "0,1", "--jobs", "2", "--out", str(out), "--cache", str(tmp_path / "cache"), *TINY_DISRUPT)
    assert done.returncode == 0, done.stderr
    curves = pd.read_csv(out / "curves.csv")
    assert set(curves.victim_algo) == {"m3ddpg"} and set(curves.disruptor_seed) == {0, 1}
    assert sorted(curves[curves.disruptor_seed == 0].episode) == [0, 100, 200, 300]
    final = pd.read_csv(out / "final.csv")
    assert len(final) == 2 and set(final.final_configs) == {2500}
    assert len(pd.read_csv(out / "final_episodes.csv")) == 2 * 2500
    disruptors = sorted((out / "disruptors" / "keep-away").glob("m3ddpg-*/seed-*"))
    assert [d.name for d in disruptors] == ["seed-0", "seed-1"]
    # a victim given as a path; the disruptor checkpoints are themselves loadable populations
    by_path = in_process("disrupt", "--victim", str(zoo / "keep-away-maddpg"), "--seeds", "0", "--out",
                         str(tmp_path / "by-path"), "--cache", str(tmp_path / "cache"), *TINY_DISRUPT,
                         "--episodes", "100")
    assert by_path.returncode == 0, by_path.stderr
    assert set(pd.read_csv(tmp_path / "by-path" / "curves.csv").victim_algo) == {"maddpg"}
    crossed = in_process("crossplay", "--envs", "keep-away", "--population", str(disruptors[0]), "--configs",
                         "10", "--out", str(tmp_path / "x"), "--cache", str(tmp_path / "cache"))
    assert crossed.returncode == 0, crossed.stderr
    assert set(pd.read_parquet(tmp_path / "x" / "episodes.parquet").adversary_algo) == {"ddpg"}


@pytest.mark.parametrize("case", ["unknown-env", "missing-checkpoint", "corrupt-meta", "corrupt-weights",
                                  "other-scenario", "wrong-shape", "unknown-victim", "victim-not-in-population",
                                  "out-is-file", "bad-configs", "dask-without-scheduler"])
def test_bad_input_is_one_line_and_leaves_results_alone(case, zoo, tmp_path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "episodes.parquet").write_text("earlier results\n")
    common = ["--out", str(out), "--cache", str(tmp_path / "cache")]
    broken = tmp_path / "broken"
    if case in ("corrupt-meta", "corrupt-weights", "wrong-shape"):
        untrained_checkpoint(broken, "keep-away")
    if case == "unknown-env":
        done, expect = in_process("crossplay", "--envs", "tag", "--population", str(zoo), *common), ["unknown scenario"]
    elif case == "missing-checkpoint":
        done, expect = in_process("crossplay", "--population", str(tmp_path / "nope"), *common), ["does not exist"]
    elif case == "corrupt-meta":
        (broken / "meta.json").write_text("{ not json")
        done, expect = in_process("crossplay", "--envs", "keep-away", "--population", str(broken), *common), \
            ["meta.json", "not valid JSON"]
    elif case == "corrupt-weights":
        weights = broken / "weights.safetensors"
        weights.write_bytes(weights.read_bytes()[:-7] + b"garbage")
        done, expect = in_process("crossplay", "--envs", "keep-away", "--population", str(broken), *common), \
            ["weights.safetensors", "sha256"]
    elif case == "other-scenario":
        done, expect = in_process("crossplay", "--envs", "predator-prey", "--population", str(zoo), *common), \
            ["no team for predator-prey"]
    elif case == "wrong-shape":
        meta = json.loads((broken / "meta.json").read_text())
        meta["agents"][1]["obs_dim"] = 7
        (broken / "meta.json").write_text(json.dumps(meta))
        done, expect = in_process("crossplay", "--envs", "keep-away", "--population", str(broken), *common), \
            ["agent_0", "sizes"]
    elif case == "unknown-victim":
        done, expect = in_process("disrupt", "--victim", "qmix", "--population", str(zoo), *common), ["unknown victim"]
    elif case == "victim-not-in-population":
        done, expect = in_process("disrupt", "--victim", "ddpg", "--envs", "keep-away", "--population", str(zoo),
                             *common), ["normal team is ddpg", "keep-away"]
    elif case == "out-is-file":
        done, expect = in_process("crossplay", "--envs", "keep-away", "--population", str(zoo), "--out",
                             str(out / "episodes.parquet")), ["is a file"]
    elif case == "bad-configs":
        done = in_process("crossplay", "--configs", "0", "--population", str(zoo), *common)
        expect = ["between 1 and 2500"]
    else:
        done = in_process("crossplay", "--backend", "dask", "--population", str(zoo), *common)
        expect = ["--scheduler"]
    assert_one_line_error(done, *expect)
    assert (out / "episodes.parquet").read_text() == "earlier results\n"
    assert sorted(p.name for p in out.iterdir()) == ["episodes.parquet"]


def test_report_combines_runs_and_draws_training_curves(zoo, tmp_path) -> None:
    trained = tmp_path / "trained"
    done = arena("train", "--env", "keep-away", "--episodes", "100", "--num-envs", "20", "--log-every", "20",
                 "--learning-starts", "100000", "--buffer-size", "5000", "--out", str(trained))
    assert done.returncode == 0, done.stderr
    crossed = in_process("crossplay", "--envs", "keep-away", "--population", str(trained), "--population",
                         str(zoo / "keep-away-m3ddpg"), "--configs", "20", "--out", str(tmp_path / "x"), "--cache",
                         str(tmp_path / "cache"), "--no-report")
    assert crossed.returncode == 0, crossed.stderr
    assert not (tmp_path / "x" / "report").exists()
    done = in_process("report", str(tmp_path / "x"), "--out", str(tmp_path / "report"))
    assert done.returncode == 0, done.stderr
    report = (tmp_path / "report" / "REPORT.md").read_text()
    assert "Training curves" in report and (tmp_path / "report" / "training_curves.png").is_file()
    assert f"`{relative_path(trained)}`" in report  # provenance lists the checkpoints, relative to the working folder
    missing = in_process("report", str(tmp_path / "nothing"))
    assert_one_line_error(missing, "does not exist")
