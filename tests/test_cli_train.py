"""`arena train` as a user drives it: a run, parallel seeds, and bad values refused in one line."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from agents.checkpoint import load_checkpoint
from tests.command_line import in_process

TINY = ["--batch-size", "64", "--buffer-size", "20000", "--learning-starts", "500", "--num-envs", "20",
        "--log-every", "100", "--save-every", "100"]


def arena(*args: str, timeout: int = 300, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "arena.cli", *args], capture_output=True, text=True,
                          timeout=timeout, env=env)


def test_train_writes_a_loadable_checkpoint(tmp_path) -> None:
    out = tmp_path / "ka"
    done = arena("train", "--env", "simple_push", "--algo", "m3ddpg", "--alpha", "0.1", "--seed", "3",
                 "--episodes", "200", "--out", str(out), *TINY)
    assert done.returncode == 0, done.stderr
    checkpoint = load_checkpoint(out)
    assert checkpoint.spec.name == "keep-away" and checkpoint.algorithm("normal") == "m3ddpg"
    meta = json.loads((out / "meta.json").read_text())
    assert meta["seed"] == 3 and meta["hyperparameters"]["alpha"] == 0.1
    assert meta["hyperparameters"]["maal_variant"] == "paper"
    resumed = arena("train", "--env", "keep-away", "--algo", "m3ddpg", "--alpha", "0.1", "--seed", "3",
                    "--episodes", "200", "--out", str(out), "--resume", *TINY)
    assert resumed.returncode == 0, resumed.stderr  # a finished run resumes to nothing more


def test_seeds_in_parallel_and_mixed_teams(tmp_path) -> None:
    done = arena("train", "--env", "physical-deception", "--normal-algo", "m3ddpg", "--adversary-algo", "ddpg",
                 "--seeds", "0,1", "--jobs", "2", "--episodes", "100", "--out", str(tmp_path), *TINY)
    assert done.returncode == 0, done.stderr
    for seed in (0, 1):
        checkpoint = load_checkpoint(tmp_path / f"seed-{seed}")
        assert checkpoint.meta["seed"] == seed
        assert checkpoint.algorithm("normal") == "m3ddpg" and checkpoint.algorithm("adversary") == "ddpg"


@pytest.mark.parametrize(("args", "message"), [
    (["--env", "keep-away", "--episodes", "-5"], "episodes must be a positive integer"),
    (["--env", "keep-away", "--algo", "td3"], "unknown algorithm 'td3'"),
    (["--env", "simple_line"], "unknown scenario 'simple_line'"),
    (["--env", "keep-away", "--alpha", "abc"], "Invalid value for '--alpha'"),
    (["--env", "keep-away", "--out", "pyproject.toml"], "is a file"),
    (["--env", "keep-away", "--out", "/proc/arena"], "cannot write to the output folder"),
    (["--env", "keep-away", "--seeds", "0,x"], "Invalid value for --seeds: must be comma-separated integers"),
    (["--env", "keep-away", "--hidden", "64,x"], "Invalid value for --hidden"),
    (["--env", "keep-away", "--maal-variant", "tf"], "unknown MAAL variant"),
    (["--env", "keep-away", "--device", "cuda:7"], "CUDA"),
])
def test_bad_values_get_one_line(args: list[str], message: str) -> None:
    if "cuda:7" in args:
        import torch

        if torch.cuda.is_available():
            pytest.skip("a CUDA device is present")
    done = in_process("train", *args)
    assert done.returncode != 0
    assert "Traceback" not in done.stderr + done.stdout
    assert done.stderr.strip().count("\n") == 0 and message in done.stderr, done.stderr


def test_compiled_training_and_a_missing_compiler(tmp_path) -> None:
    out = tmp_path / "compiled"
    done = arena("train", "--env", "keep-away", "--algo", "m3ddpg", "--alpha", "0.1", "--episodes", "100",
                 "--compile", "--out", str(out), *TINY)
    assert done.returncode == 0, done.stderr
    assert json.loads((out / "meta.json").read_text())["training"]["compile"] is True
    no_compiler = arena("train", "--env", "keep-away", "--compile", "--out", str(tmp_path / "never"), timeout=60,
                        env={**os.environ, "CXX": "/nonexistent/c++"})
    assert no_compiler.returncode != 0 and "Traceback" not in no_compiler.stderr
    assert "needs a C++ compiler" in no_compiler.stderr and not (tmp_path / "never").exists()
