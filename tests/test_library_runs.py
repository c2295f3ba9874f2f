"""A tournament run from Python writes the same files, with the same provenance, as the command line does."""

from __future__ import annotations

import json
from dataclasses import replace

import pandas as pd
import pytest
from typer.testing import CliRunner

from agents.learner import Hyperparameters
from agents.training import untrained_checkpoint
from arena.cli import app
from tournaments import crossplay, disruption
from tournaments.disruption import DisruptSettings
from tournaments.evaluation import EvaluationSettings
from tournaments.scheduling import Execution

# what differs between any two runs: when and how they were started, how long they took, what was cached
VOLATILE = {"command", "finished", "wall_time_s", "cache", "cached", "computed"}


@pytest.fixture(scope="module")
def zoo(tmp_path_factory):
    root = tmp_path_factory.mktemp("zoo")
    untrained_checkpoint(root / "ka-maddpg", "keep-away", "maddpg", seed=0)
    untrained_checkpoint(root / "ka-m3ddpg", "keep-away", "m3ddpg", seed=1)
    return root


def cli(*args: str) -> None:
    done = CliRunner().invoke(app, [*args, "--jobs", "1", "--no-report"])
    assert done.exit_code == 0, done.output


def same_provenance(a, b) -> None:
    first, second = (json.loads((out / "run.json").read_text()) for out in (a, b))
    assert {k: v for k, v in first.items() if k not in VOLATILE} == {k: v for k, v in second.items()
                                                                     if k not in VOLATILE}


def test_crossplay_from_python_equals_the_command(zoo, tmp_path) -> None:
    cli("crossplay", "--envs", "keep-away", "--population", str(zoo), "--configs", "30", "--out",
        str(tmp_path / "cli"), "--cache", str(tmp_path / "cache-cli"))
    seen = []
    outcome = crossplay.run(["keep-away"], [zoo], EvaluationSettings(count=30), tmp_path / "py",
                            Execution(jobs=1, cache=tmp_path / "cache-py"), progress=seen.append)
    assert outcome.cells == 4 and outcome.cached == 0 and len(outcome.table) == 4
    assert [p.finished for p in seen] == [0, 1, 2, 3, 4] and seen[-1].last is not None
    for name in ("episodes.parquet", "matrix.csv"):
        assert (tmp_path / "py" / name).read_bytes() == (tmp_path / "cli" / name).read_bytes()
    same_provenance(tmp_path / "py", tmp_path / "cli")


def test_disruption_from_python_equals_the_command(zoo, tmp_path) -> None:
    tiny = {"episodes": 50, "eval_every": 50, "num_envs": 50, "configs": 20}
    hp = {"learning_starts": 500, "batch_size": 64, "buffer_size": 5000}
    cli("disrupt", "--victim", "m3ddpg", "--envs", "keep-away", "--population", str(zoo), "--seeds", "0", "--out",
        str(tmp_path / "cli"),
        "--cache", str(tmp_path / "cache-cli"), *(f"--{k.replace('_', '-')}={v}" for k, v in {**tiny, **hp}.items()))
    settings = replace(DisruptSettings(**tiny), hp=replace(Hyperparameters(), **hp))
    updates, done = [], []
    outcome = disruption.run("m3ddpg", [zoo], [0], settings, tmp_path / "py", ["keep-away"],
                             Execution(jobs=1, cache=tmp_path / "cache-py"), done.append, updates.append)
    assert outcome.runs == 1 and [d.finished for d in done] == [0, 1]
    py, by_cli = tmp_path / "py", tmp_path / "cli"
    assert (py / "final_episodes.csv").read_bytes() == (by_cli / "final_episodes.csv").read_bytes()
    curves = [pd.read_csv(out / "curves.csv").drop(columns="wall_time_s") for out in (py, by_cli)]
    pd.testing.assert_frame_equal(*curves, check_exact=True)
    weights = [next((out / "disruptors" / "keep-away").glob("m3ddpg-*/seed-0")) / "weights.safetensors"
               for out in (py, by_cli)]
    assert weights[0].read_bytes() == weights[1].read_bytes()
    same_provenance(tmp_path / "py", tmp_path / "cli")
