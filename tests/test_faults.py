"""Faults, with the real command line in subprocesses: Ctrl-C and SIGKILL part-way through `train`, `crossplay` and
`disrupt`, two runs on one output folder or one cache, a dask worker killed mid-run, and a full disk or a denied
write. After each, nothing half-written is visible, and the same command finishes, reusing the finished work,
with results identical to the bit to an uninterrupted run."""

from __future__ import annotations

import errno
import hashlib
import json
import os
import resource
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from typer.testing import CliRunner

from agents import training
from agents.checkpoint import load_checkpoint
from agents.learner import Hyperparameters
from agents.training import STATE, TrainConfig, read_state, saved_episodes, train, untrained_checkpoint
from arena.array_files import read_npz
from arena.cli import app
from arena.files import TEMPORARY, OutputError
from arena.locks import FOLDER_LOCK, output_folder
from tournaments import crossplay, disruption
from tournaments.caching import canonical
from tournaments.disruption import DisruptSettings
from tournaments.evaluation import EvaluationSettings
from tournaments.scheduling import Execution, run_calls

# one thread per process: the numbers do not depend on it, and busy machines run far faster so
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONDONTWRITEBYTECODE": "1"}
CELLS = 9  # three checkpoints: every normal team against every adversary team
TINY_TRAIN = ["--env", "keep-away", "--episodes", "300", "--num-envs", "20", "--log-every", "20", "--save-every",
              "100", "--learning-starts", "500", "--batch-size", "64", "--buffer-size", "20000", "--resume"]
TRAIN_CONFIG = TrainConfig("keep-away", episodes=300, num_envs=20, log_every=20, save_every=100,
                           hp=replace(Hyperparameters(), learning_starts=500, batch_size=64, buffer_size=20000))
TINY_DISRUPT = {"episodes": 100, "eval_every": 50, "num_envs": 50, "configs": 10}
TINY_DISRUPT_HP = {"learning_starts": 1000, "batch_size": 64, "buffer_size": 5000}


@contextmanager
def one_thread() -> Iterator[None]:
    """This process computes as the subprocesses do, with one thread (and fast on a busy machine)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def command(*args: str) -> list[str]:
    return [sys.executable, "-m", "arena.cli", *args]


def arena(*args: str, **options) -> subprocess.CompletedProcess:
    return subprocess.run(command(*args), capture_output=True, text=True, timeout=300, env=ENV, **options)


def once_more(*args: str) -> str:
    """The same command once more, run in this process (its start-up is what costs seconds), to completion;
    its output."""
    with one_thread():
        done = CliRunner().invoke(app, list(args))
    assert done.exit_code == 0, done.output
    return done.stdout


def interrupted(args: list[str], sig: signal.Signals, ready, timeout: float = 200) -> subprocess.CompletedProcess:
    """Run the command, and once `ready()` send `sig` to its process group, as a terminal's Ctrl-C does (its
    worker processes get it too)."""
    process = subprocess.Popen(command(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
                               start_new_session=True)
    deadline = time.monotonic() + timeout
    while not ready() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert process.poll() is None, f"the run ended before it could be interrupted: {process.stderr.read()}"
    os.killpg(process.pid, sig)
    stdout, stderr = process.communicate(timeout=60)
    return subprocess.CompletedProcess(process.args, process.returncode, stdout, stderr)


def one_line_error(done: subprocess.CompletedProcess, *fragments: str) -> str:
    assert done.returncode != 0 and "Traceback" not in done.stderr + done.stdout, done.stderr
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), done.stderr
    assert all(fragment in lines[0] for fragment in fragments), lines[0]
    return lines[0]


def entries(cache: Path) -> list[Path]:
    return sorted(p for p in cache.rglob("*.npz") if not p.name.startswith("."))


def assert_nothing_half_written(*folders: Path) -> None:
    """Every file under `folders` that goes by a result's name is complete: tables parse, checkpoints load,
    cache entries hold the key their name hashes, training states read; files being written go by hidden
    temporary names (which no reader opens) or are gone."""
    for folder in folders:
        for path in folder.rglob("*"):
            hidden = any(part.startswith(".") and part.endswith(TEMPORARY) for part in path.relative_to(folder).parts)
            if path.is_dir() or hidden or path.name == FOLDER_LOCK or path.suffix == ".lock":
                continue
            if path.suffix == ".csv":
                assert len(pd.read_csv(path).columns) > 1, path
            elif path.name == "meta.json":
                load_checkpoint(path.parent)
            elif path.name == "weights.safetensors":
                assert (path.parent / "meta.json").is_file(), f"{path}: weights without their meta.json"
            elif path.suffix == ".npz":
                arrays = read_npz(path, 1 << 30)
                document = json.loads(arrays["document"].tobytes())
                assert hashlib.sha256(canonical(document["key"]).encode()).hexdigest() == path.stem
            elif path.name == STATE:
                read_state(path.parent)
            elif path.suffix == ".json":
                json.loads(path.read_text())


@pytest.fixture(scope="module")
def teams(tmp_path_factory):
    """Three predator-prey checkpoints (9 cells of about 0.3 s each) and three keep-away victims."""
    root = tmp_path_factory.mktemp("teams")
    with one_thread():
        for seed in range(3):
            untrained_checkpoint(root / "pp" / f"pp-{seed}", "predator-prey", "maddpg", seed=seed)
        untrained_checkpoint(root / "ka" / "ka-0", "keep-away", "m3ddpg", seed=0)
    return root


def crossplay_args(teams: Path, out: Path, cache: Path, *more: str) -> list[str]:
    return ["crossplay", "--envs", "predator-prey", "--population", str(teams / "pp"), "--configs", "40", "--out",
            str(out), "--cache", str(cache), "--no-report", *more]


@pytest.fixture(scope="module")
def crossplay_reference(teams, tmp_path_factory):
    """An uninterrupted cross-play, run in one process from the library."""
    folder = tmp_path_factory.mktemp("reference")
    with one_thread():
        crossplay.run(["predator-prey"], [teams / "pp"], EvaluationSettings(count=40), folder / "out",
                      Execution(jobs=1, cache=folder / "cache"))
    return folder


def assert_same_crossplay(out: Path, reference: Path) -> None:
    for name in ("episodes.parquet", "matrix.csv"):
        assert (out / name).read_bytes() == (reference / "out" / name).read_bytes(), name


def test_crossplay_survives_ctrl_c_and_sigkill(teams, crossplay_reference, tmp_path) -> None:
    out, cache = tmp_path / "out", tmp_path / "cache"
    first = interrupted(crossplay_args(teams, out, cache, "--jobs", "2"), signal.SIGINT,
                        lambda: len(entries(cache)) >= 2)
    one_line_error(first, "interrupted", "run the same command again")
    assert_nothing_half_written(out, cache)
    after_ctrl_c = len(entries(cache))
    second = interrupted(crossplay_args(teams, out, cache, "--jobs", "1"), signal.SIGKILL,
                         lambda: len(entries(cache)) > after_ctrl_c)
    assert second.returncode == -signal.SIGKILL
    assert_nothing_half_written(out, cache)
    killed = len(entries(cache))
    assert 2 <= after_ctrl_c < killed < CELLS and not (out / "episodes.parquet").exists()
    assert f"{CELLS} cells ({killed} from the cache)" in once_more(*crossplay_args(teams, out, cache, "--jobs", "1"))
    assert_same_crossplay(out, crossplay_reference)
    # run.json holds what it takes to make the result again
    run = json.loads((out / "run.json").read_text())
    assert run["settings"] == EvaluationSettings(count=40).as_dict() and run["code_version"]
    assert set(run["packages"]) >= {"torch", "numpy", "safetensors"} and run["configuration_sets"]["predator-prey"]
    remade = crossplay.run(list(run["configuration_sets"]), [m["checkpoint"] for m in run["population"]],
                          EvaluationSettings(**{k: v for k, v in run["settings"].items() if k != "block"}),
                          tmp_path / "remade", Execution(jobs=1, cache=crossplay_reference / "cache"))
    assert (tmp_path / "remade" / "episodes.parquet").read_bytes() == (out / "episodes.parquet").read_bytes()
    assert {m["sha256"] for m in run["population"]} == set(remade.matrix.normal_checkpoint.map(
        lambda label: load_checkpoint(label).sha256))


def test_local_workers_leave_ctrl_c_to_their_parent() -> None:
    """A worker that took SIGINT between two jobs would print its own traceback under the one-line message (the
    test above catches that only when the signal lands there); so every local worker ignores it from its start,
    and the parent, which handles it, keeps its handler."""
    calls = [(signal.getsignal, [signal.SIGINT])] * 4
    assert [handler for _, handler in run_calls(calls, Execution(jobs=2))] == [signal.SIG_IGN] * 4
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_two_runs_on_one_output_folder_or_one_cache(teams, crossplay_reference, tmp_path) -> None:
    cache = tmp_path / "cache"
    first = subprocess.Popen(command(*crossplay_args(teams, tmp_path / "a", cache, "--jobs", "1")),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    deadline = time.monotonic() + 120
    while not (tmp_path / "a" / FOLDER_LOCK).exists() and time.monotonic() < deadline:
        time.sleep(0.01)
    # a second run into its folder is refused at once, in one line naming the holder
    refused = CliRunner().invoke(app, crossplay_args(teams, tmp_path / "a", tmp_path / "other-cache"))
    assert refused.exit_code == 1 and f"pid {first.pid}" in refused.stderr, refused.output
    assert "is in use by another arena run" in refused.stderr and len(refused.stderr.strip().splitlines()) == 1
    # a second run on its cache, meanwhile, shares it: an entry in the making is waited for, never computed twice
    with one_thread():
        second = crossplay.run(["predator-prey"], [teams / "pp"], EvaluationSettings(count=40), tmp_path / "b",
                               Execution(jobs=1, cache=cache))
    _, stderr = first.communicate(timeout=300)
    assert first.returncode == 0, stderr
    computed = json.loads((tmp_path / "a" / "run.json").read_text())["computed"]
    assert computed + second.cells - second.cached == CELLS, (computed, second)
    assert not (tmp_path / "other-cache").exists()
    for name in ("a", "b"):
        assert_same_crossplay(tmp_path / name, crossplay_reference)
    assert_nothing_half_written(cache)


def test_train_and_disrupt_refuse_a_folder_another_run_holds(teams, tmp_path) -> None:
    with output_folder(tmp_path / "held"):
        with pytest.raises(OutputError, match="in use by another arena run"):
            train(TRAIN_CONFIG, tmp_path / "held")
        with pytest.raises(OutputError, match="in use by another arena run"):
            disruption.run("m3ddpg", [teams / "ka"], [0], DisruptSettings(), tmp_path / "held", ["keep-away"])
    assert sorted(p.name for p in (tmp_path / "held").iterdir()) == []  # nothing written, the lock gone


def test_a_dask_run_with_a_worker_killed_equals_local_processes(teams, crossplay_reference, tmp_path) -> None:
    import distributed

    cache = tmp_path / "cache"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  protocol="tcp", env={"OMP_NUM_THREADS": "1"}) as cluster, \
            distributed.Client(cluster) as client:
        workers = list(client.run(os.getpid).values())
        process = subprocess.Popen(command(*crossplay_args(teams, tmp_path / "out", cache, "--backend", "dask",
                                                           "--scheduler", cluster.scheduler_address)),
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
        deadline = time.monotonic() + 200
        while not entries(cache) and time.monotonic() < deadline and process.poll() is None:
            time.sleep(0.01)
        os.kill(workers[0], signal.SIGKILL)  # its cells are lost with it, and dask runs them again elsewhere
        assert len(entries(cache)) < CELLS, "the worker should have died mid-run"
        stdout, stderr = process.communicate(timeout=300)
    assert process.returncode == 0, stderr
    assert f"{CELLS} cells (" in stdout
    assert_same_crossplay(tmp_path / "out", crossplay_reference)


def test_a_full_disk_is_one_line_and_keeps_the_finished_cells(teams, crossplay_reference, tmp_path) -> None:
    cache, out = tmp_path / "cache", tmp_path / "out"
    reference_entries = entries(crossplay_reference / "cache")
    for entry in reference_entries[3:]:  # six cells done before, three to compute now
        target = cache / entry.relative_to(crossplay_reference / "cache")
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(entry.read_bytes())
    out.mkdir()
    (out / "episodes.parquet").write_text("a,b\n1,2\n")  # an earlier result, which the failed run must not damage

    def small_disk() -> None:  # files may grow to 6 kB: each cell's entry (about 1.3 kB) fits, the episodes do not
        resource.setrlimit(resource.RLIMIT_FSIZE, (6_000, 6_000))

    full = arena(*crossplay_args(teams, out, cache, "--jobs", "1"), preexec_fn=small_disk)
    one_line_error(full, "cannot write", "episodes.parquet", "File too large")
    assert (out / "episodes.parquet").read_text() == "a,b\n1,2\n" and len(entries(cache)) == CELLS
    assert_nothing_half_written(out, cache)
    assert f"{CELLS} cells ({CELLS} from the cache)" in once_more(*crossplay_args(teams, out, cache, "--jobs", "1"))
    assert_same_crossplay(out, crossplay_reference)


# ---- training ------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def train_reference(tmp_path_factory):
    """An uninterrupted `arena train` of TINY_TRAIN, from the library, with the subprocesses' one thread."""
    with one_thread():
        return train(TRAIN_CONFIG, tmp_path_factory.mktemp("train") / "out")


def curve_without_times(path: Path) -> pd.DataFrame:
    return pd.read_csv(path / "curve.csv").drop(columns="wall_time_s")


def assert_same_training(out: Path, reference: Path) -> None:
    for relative in ("weights.safetensors", "intermediate/episode-0000100/weights.safetensors",
                     "intermediate/episode-0000200/weights.safetensors"):
        assert (out / relative).read_bytes() == (reference / relative).read_bytes(), relative
    pd.testing.assert_frame_equal(curve_without_times(out), curve_without_times(reference), check_exact=True)


def state_episodes(out: Path) -> int:
    """The episodes of the last saved training state, from its small JSON copy (polled cheaply)."""
    try:
        return json.loads((out / "training_state.json").read_text())["episodes"]
    except (OSError, ValueError):
        return 0


def test_train_survives_ctrl_c_and_sigkill(train_reference, tmp_path) -> None:
    out = tmp_path / "run"
    args = ["train", *TINY_TRAIN, "--out", str(out)]
    first = interrupted(args, signal.SIGINT, lambda: state_episodes(out) >= 100)
    one_line_error(first, "interrupted", f"{out} at episode 100", "--resume")
    assert_nothing_half_written(out)
    kept = {path: path.stat().st_mtime_ns for path in out.rglob("*.safetensors")}
    second = interrupted(args, signal.SIGKILL, lambda: state_episodes(out) >= 200)
    assert second.returncode == -signal.SIGKILL
    assert_nothing_half_written(out)
    assert saved_episodes(out) == 200 and not (out / "meta.json").exists()  # the checkpoint comes at the end
    kept.update({path: path.stat().st_mtime_ns for path in (out / "intermediate").rglob("*.safetensors")})
    kept.pop(out / STATE)  # the training state is rewritten at every save, by design
    once_more(*args)
    assert {path: path.stat().st_mtime_ns for path in kept} == kept  # nothing finished before is redone
    assert_same_training(out, train_reference)
    assert_nothing_half_written(out)
    # meta.json holds the settings that make the run again
    recorded = json.loads((out / "meta.json").read_text())["training"]
    hp = recorded.pop("hyperparameters")
    for counter in ("episodes_trained", "transitions", "update_rounds"):
        recorded.pop(counter)
    assert TrainConfig(**recorded, hp=Hyperparameters(**{**hp, "hidden": tuple(hp["hidden"])})) == TRAIN_CONFIG


def test_a_denied_write_is_one_line_and_the_run_resumes(train_reference, tmp_path, monkeypatch) -> None:
    out = tmp_path / "run"
    real = os.replace

    def denied(source, target, *rest, **options):
        if "episode-0000200" in str(target):
            raise PermissionError(errno.EACCES, "Permission denied", str(target))
        return real(source, target, *rest, **options)

    monkeypatch.setattr(os, "replace", denied)
    with one_thread():
        failed = CliRunner().invoke(app, ["train", *TINY_TRAIN, "--out", str(out)])
    monkeypatch.setattr(os, "replace", real)
    assert failed.exit_code == 1 and "Traceback" not in failed.output, failed.output
    assert failed.stderr.strip() == \
        f"error: cannot write the checkpoint {out / 'intermediate' / 'episode-0000200'}: Permission denied"
    assert saved_episodes(out) == 100 and not [p for p in out.rglob("*") if TEMPORARY in p.name]
    assert_nothing_half_written(out)
    once_more("train", *TINY_TRAIN, "--out", str(out))
    assert_same_training(out, train_reference)


def test_a_kill_between_the_training_states_two_files_loses_nothing(train_reference, tmp_path, monkeypatch) -> None:
    """The state's tensors are written, then its JSON copy: a kill between the two must not pair the new tensors
    with the old counters (the counters that count are inside the tensors' file)."""
    out, real = tmp_path / "run", training.write_json

    def killed_before_the_second_copy(data, path) -> None:
        if path.name == "training_state.json" and data["episodes"] == 200:
            raise KeyboardInterrupt
        real(data, path)

    monkeypatch.setattr(training, "write_json", killed_before_the_second_copy)
    with one_thread():
        cut = CliRunner().invoke(app, ["train", *TINY_TRAIN, "--out", str(out)])
    monkeypatch.setattr(training, "write_json", real)
    assert cut.exit_code == 1 and "interrupted" in cut.stderr, cut.output
    assert state_episodes(out) == 100 and saved_episodes(out) == 200  # the two files disagree
    once_more("train", *TINY_TRAIN, "--out", str(out))
    assert_same_training(out, train_reference)


# ---- disruption ----------------------------------------------------------------------------------------------


def disrupt_args(teams: Path, out: Path, cache: Path, *more: str) -> list[str]:
    flags = [f"--{name.replace('_', '-')}={value}" for name, value in {**TINY_DISRUPT, **TINY_DISRUPT_HP}.items()]
    return ["disrupt", "--victim", "m3ddpg", "--population", str(teams / "ka"), "--envs", "keep-away", "--seeds",
            "0,1,2", "--out", str(out), "--cache", str(cache), "--no-report", *flags, *more]


def test_disrupt_survives_ctrl_c_and_sigkill(teams, tmp_path) -> None:
    """Runs one at a time (--batch 1), so that the stops fall between cached runs; the reference trains the three
    as one batch, so the runs interrupted and resumed one by one also equal the batched ones."""
    out, cache = tmp_path / "out", tmp_path / "cache"
    one_at_a_time = ("--jobs", "1", "--batch", "1")
    first = interrupted(disrupt_args(teams, out, cache, *one_at_a_time), signal.SIGINT,
                        lambda: len(entries(cache)) >= 1)
    one_line_error(first, "interrupted", "run the same command again")
    assert_nothing_half_written(out, cache)
    after_ctrl_c = len(entries(cache))
    second = interrupted(disrupt_args(teams, out, cache, *one_at_a_time), signal.SIGKILL,
                         lambda: len(entries(cache)) > after_ctrl_c)
    assert_nothing_half_written(out, cache)
    killed = len(entries(cache))
    assert second.returncode == -signal.SIGKILL and after_ctrl_c == 1 and killed == 2
    assert f"3 disruptor runs ({killed} from the cache)" in once_more(*disrupt_args(teams, out, cache, *one_at_a_time))
    assert_nothing_half_written(out, cache)
    # the same as an uninterrupted run, made again from what run.json records
    run = json.loads((out / "run.json").read_text())
    settings = DisruptSettings.from_dict(run["settings"])
    with one_thread():
        disruption.run(run["victims"][0]["checkpoint"], [], run["seeds"], settings, tmp_path / "reference",
                       list(run["configuration_sets"]), Execution(jobs=1, cache=tmp_path / "fresh"))
    reference = tmp_path / "reference"
    assert (out / "final_episodes.csv").read_bytes() == (reference / "final_episodes.csv").read_bytes()
    for name in ("curves.csv", "final.csv"):
        pd.testing.assert_frame_equal(pd.read_csv(out / name).drop(columns="wall_time_s"),
                                      pd.read_csv(reference / name).drop(columns="wall_time_s"), check_exact=True)
    mine, theirs = (sorted((folder / "disruptors").rglob("weights.safetensors")) for folder in (out, reference))
    assert len(mine) == 3 and [p.read_bytes() for p in mine] == [p.read_bytes() for p in theirs]
    assert np.isfinite(pd.read_csv(out / "final.csv").gap).all()
