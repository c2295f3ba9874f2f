"""Batched runs: K training runs as one stacked learner and one env equal the same runs trained alone, to the
bit; a registered algorithm trains beside the built-ins; a batch resumes, a diverging run stops alone, and runs
that cannot share a batch or do not fit are refused before anything is allocated."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from agents.algorithms import ALGORITHMS, Algorithm, Member, register
from agents.checkpoint import load_checkpoint
from agents.learner import Hyperparameters
from agents.training import STATE, BatchError, Diverged, Runs, TrainConfig, train, train_runs

HP = Hyperparameters(batch_size=64, buffer_size=5000, learning_starts=200, update_every=20, hidden=(32, 32))
BASE = TrainConfig("predator-prey", episodes=48, num_envs=8, log_every=8, save_every=24, hp=HP)
# one run of each algorithm, a mixed pair, and alphas of a sweep (MAAL rates are per run)
RUNS = [replace(BASE, seed=0),
        replace(BASE, seed=1, normal_algo="m3ddpg", adversary_algo="m3ddpg", hp=replace(HP, alpha=0.1)),
        replace(BASE, seed=2, normal_algo="ddpg", adversary_algo="ddpg"),
        replace(BASE, seed=3, normal_algo="m3ddpg", adversary_algo="ddpg",
                hp=replace(HP, alpha=0.05, maal_variant="reference-code"))]


@pytest.fixture(autouse=True)
def one_thread() -> Iterator[None]:
    """Bit identity is a claim about one machine and thread count; one thread is the claim the README makes."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def assert_same_run(batched: Path, lone: Path) -> None:
    """Weights, the whole training state (replay, optimisers, generators) and the curve, bit for bit."""
    for name in ("weights.safetensors", STATE):
        a, b = load_file(batched / name), load_file(lone / name)
        assert a.keys() == b.keys()
        assert [key for key in a if not torch.equal(a[key], b[key])] == [], (batched, name)

    def curve(path: Path) -> list[list[str]]:  # every column but the wall time
        rows = [line.split(",") for line in (path / "curve.csv").read_text().splitlines()]
        column = rows[0].index("wall_time_s")
        return [row[:column] + row[column + 1:] for row in rows]

    assert curve(batched) == curve(lone)


def test_a_batched_run_equals_its_lone_run_to_the_bit(tmp_path) -> None:
    outs = train_runs(RUNS, [tmp_path / f"batched-{i}" for i in range(len(RUNS))])
    for i, (config, out) in enumerate(zip(RUNS, outs, strict=True)):
        assert_same_run(out, train(config, tmp_path / f"lone-{i}"))
        assert load_checkpoint(out).meta["seed"] == config.seed


@register
class TeamCritic(Algorithm):
    """A fourth algorithm for the test: MADDPG whose critics read only their own team's agents."""

    name = "team-critic"

    @classmethod
    def critic_inputs(cls, member: Member) -> tuple[int, ...]:
        role = member.spec.role(member.spec.agents[member.agent])
        return tuple(j for j, agent in enumerate(member.spec.agents) if member.spec.role(agent) == role)


def test_a_registered_algorithm_trains_batched_beside_the_built_ins(tmp_path) -> None:
    assert ALGORITHMS["team-critic"] is TeamCritic
    fourth = replace(BASE, seed=5, normal_algo="team-critic", adversary_algo="m3ddpg", hp=replace(HP, alpha=0.1))
    runs = Runs([RUNS[0], fourth])
    initial = runs.learner.critics.weights[0].detach().clone()
    while runs.episodes < 24:
        runs.run_batch(8)
    spec, width = runs.spec, runs.learner.max_obs
    after = runs.learner.critics.weights[0].detach()
    for i, agent in enumerate(spec.agents):
        row = len(spec.agents) + i  # the second run's agent i
        for j, other in enumerate(spec.agents):
            columns = [*range(j * width, (j + 1) * width),
                       *range(len(spec.agents) * width + j * spec.act_dim,
                              len(spec.agents) * width + (j + 1) * spec.act_dim)]
            # a predator's team critic never moves its weights on the prey; the prey's M3DDPG critic reads all
            reads = spec.role(agent) == spec.role(other) or spec.role(agent) == "adversary"
            moved = not torch.equal(after[row, columns], initial[row, columns])
            assert moved == reads or j * width + spec.obs_dims[j] <= min(columns), (agent, other)
    outs = train_runs([RUNS[0], fourth], [tmp_path / "maddpg", tmp_path / "fourth"])
    assert_same_run(outs[1], train(fourth, tmp_path / "lone"))
    assert load_checkpoint(outs[1]).algorithm("normal") == "team-critic"


def test_a_batch_resumes_bit_for_bit_even_saved_at_different_episodes(tmp_path) -> None:
    configs = RUNS[:2]
    outs = [tmp_path / "a", tmp_path / "b"]

    def stop_at_32(progress) -> None:  # after the states were saved at 24
        if progress.episodes >= 32:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train_runs(configs, outs, progress=stop_at_32)
    for name in (STATE, "training_state.json"):  # the second run lost its state: it starts again, alone
        (outs[1] / name).unlink()
    train_runs(configs, outs, resume=True)
    for i, (config, out) in enumerate(zip(configs, outs, strict=True)):
        assert_same_run(out, train(config, tmp_path / f"lone-{i}"))


def test_a_diverging_run_stops_alone_and_the_others_finish(tmp_path) -> None:
    exploding = replace(RUNS[1], hp=replace(HP, alpha=1e38))  # MAAL pushes actions to ~1e38: Q overflows
    outs = [tmp_path / "exploding", tmp_path / "fine"]
    with pytest.raises(Diverged, match=r"exploding: diverged at episode \d+, update round \d+ \(non-finite") as error:
        train_runs([exploding, RUNS[0]], outs)
    assert "fine" not in str(error.value).split(";")[0] and "the other 1 finished" in str(error.value)
    assert not (outs[0] / "weights.safetensors").exists()
    assert_same_run(outs[1], train(RUNS[0], tmp_path / "lone"))


@pytest.mark.parametrize(("change", "field"), [
    ({"scenario": "keep-away"}, "scenario"),
    ({"profile": "mpe-2018"}, "profile"),
    ({"hp": replace(HP, hidden=(64, 64))}, "hidden"),
    ({"hp": replace(HP, batch_size=32)}, "batch-size"),
    ({"num_envs": 4}, "num-envs"),
])
def test_runs_that_cannot_share_a_batch_are_named_in_one_line(tmp_path, change: dict, field: str) -> None:
    with pytest.raises(BatchError) as error:
        train_runs([RUNS[0], replace(RUNS[0], seed=9, **change)], [tmp_path / "first", tmp_path / "second"])
    message = str(error.value)
    assert "\n" not in message and f"their {field} differs" in message
    assert str(tmp_path / "first") in message and str(tmp_path / "second") in message
    assert not (tmp_path / "first").exists()  # refused before any folder was made


def test_a_batch_too_large_for_memory_is_refused_before_allocating(tmp_path) -> None:
    huge = replace(BASE, episodes=10**9, hp=replace(HP, buffer_size=10**12))  # ~600 GB of replay per run
    with pytest.raises(BatchError, match=r"2 runs .* need \d+\.\d GiB of replay on cpu and .* GiB is free"):
        train_runs([huge, replace(huge, seed=1)], [tmp_path / "a", tmp_path / "b"])
    assert not (tmp_path / "a").exists()


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_a_batch_on_the_gpu_equals_its_lone_runs(tmp_path) -> None:
    configs = [replace(config, device="cuda") for config in RUNS]
    outs = train_runs(configs, [tmp_path / f"batched-{i}" for i in range(len(configs))])
    for i, (config, out) in enumerate(zip(configs, outs, strict=True)):
        lone = load_file(train(config, tmp_path / f"lone-{i}") / "weights.safetensors")
        for key, value in load_file(out / "weights.safetensors").items():
            torch.testing.assert_close(value, lone[key])
