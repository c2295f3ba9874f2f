"""Training runs end to end: the budget, learning, reproducibility, bit-exact resume, and the checkpoints."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from agents.checkpoint import CheckpointError, load_checkpoint, sha256_file
from agents.errors import TrainingStateError
from agents.learner import Hyperparameters
from agents.teams import load_policy
from agents.training import TrainConfig, train
from arena.configs import load
from arena.envs import make
from arena.files import OutputError

TINY = Hyperparameters(batch_size=64, buffer_size=20_000, learning_starts=500)


def tiny(scenario: str = "keep-away", **overrides) -> TrainConfig:
    settings = {"episodes": 200, "num_envs": 20, "log_every": 100, "save_every": 100, "hp": TINY, **overrides}
    return TrainConfig(scenario, **settings)


def weights(path) -> dict[str, torch.Tensor]:
    return load_file(path / "weights.safetensors")


def test_budget_and_files(tmp_path) -> None:
    out = train(tiny(), tmp_path / "run")
    meta = json.loads((out / "meta.json").read_text())
    training = meta["training"]
    assert meta["episodes"] == 200 and training["transitions"] == 200 * 25
    assert meta["hyperparameters"]["target_init"] == "independent"
    # one round per 100 transitions once 500 are stored: the multiples of 100 in (500, 5000]... from 500 on
    assert training["update_rounds"] == (5000 - 500) // 100 + 1
    assert meta["weights_sha256"] == sha256_file(out / "weights.safetensors") == load_checkpoint(out).sha256
    assert {a["name"]: a["role"] for a in meta["agents"]} == {"adversary_0": "adversary", "agent_0": "normal"}
    curve = (out / "curve.csv").read_text().splitlines()
    assert curve[0].startswith("episodes,transitions,update_rounds,wall_time_s,reward_adversary_0")
    assert [line.split(",")[0] for line in curve[1:]] == ["100", "200"]
    assert (out / "intermediate" / "episode-0000100" / "weights.safetensors").is_file()


def test_the_budget_does_not_depend_on_the_number_of_worlds(tmp_path) -> None:
    metas = []
    for num_envs in (20, 50, 30):  # 200 / 30 leaves a smaller final batch
        out = train(tiny(num_envs=num_envs), tmp_path / f"b{num_envs}")
        metas.append(json.loads((out / "meta.json").read_text())["training"])
    assert len({(m["transitions"], m["update_rounds"]) for m in metas}) == 1


def test_seeded_runs_repeat_bit_for_bit(tmp_path) -> None:
    a, b = train(tiny(), tmp_path / "a"), train(tiny(), tmp_path / "b")
    c = train(tiny(seed=1), tmp_path / "c")
    wa, wb, wc = weights(a), weights(b), weights(c)
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    assert not all(torch.equal(wa[k], wc[k]) for k in wa)


def test_m3ddpg_with_zero_rates_trains_the_same_weights_as_maddpg(tmp_path) -> None:
    maddpg = train(tiny("predator-prey"), tmp_path / "ma")
    zero = Hyperparameters(batch_size=64, buffer_size=20_000, learning_starts=500, alpha=0.0, alpha_team=0.0)
    m3ddpg = train(tiny("predator-prey", normal_algo="m3ddpg", adversary_algo="m3ddpg", hp=zero), tmp_path / "m3")
    a, b = weights(maddpg), weights(m3ddpg)
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_resume_continues_bit_for_bit(tmp_path) -> None:
    config = tiny(episodes=400, save_every=200)  # curve rows every 100 episodes
    whole = train(config, tmp_path / "whole")

    class Interrupt(Exception):
        pass

    def stop_at_300(progress) -> None:  # after the save at 200 and the curve row at 300
        if progress.episodes >= 300:
            raise Interrupt

    with pytest.raises(Interrupt):
        train(config, tmp_path / "cut", progress=stop_at_300)
    assert len((tmp_path / "cut" / "curve.csv").read_text().splitlines()) == 4  # header and rows 100-300
    resumed = train(config, tmp_path / "cut", resume=True)
    ww, wr = weights(whole), weights(resumed)
    assert all(torch.equal(ww[k], wr[k]) for k in ww)

    def curve_without_times(path) -> list[list[str]]:
        rows = [line.split(",") for line in (path / "curve.csv").read_text().splitlines()]
        column = rows[0].index("wall_time_s")
        return [row[:column] + row[column + 1:] for row in rows]

    assert curve_without_times(resumed) == curve_without_times(whole)


def test_refuses_to_overwrite_or_resume_the_wrong_run(tmp_path) -> None:
    out = train(tiny(), tmp_path / "run")
    with pytest.raises(OutputError, match="already holds a run"):
        train(tiny(), out)
    with pytest.raises(TrainingStateError, match="other settings"):
        train(tiny(seed=5), out, resume=True)
    (out / "training_state.safetensors").unlink()  # a finished checkpoint without its state (a zoo member)
    with pytest.raises(TrainingStateError, match="no resumable training state"):
        train(tiny(), out, resume=True)
    fresh = train(tiny(), tmp_path / "empty", resume=True)  # nothing to resume: the run starts
    assert weights(fresh).keys() == weights(out).keys()


def evaluate_normal_team(policy, n: int = 500, seed: int = 0) -> float:
    """Mean episode return of keep-away's good agent on the fixed configurations, adversary random."""
    env = make("keep-away", n, seed=seed)
    obs = env.reset(load("keep-away")[:n])
    g = torch.Generator().manual_seed(seed)
    total = torch.zeros(n)
    for _ in range(25):
        actions = {"adversary_0": torch.rand(n, 5, generator=g)}
        actions.update(policy(obs, g))
        step = env.step(actions)
        obs = step.obs
        total += env.team_reward(step.rewards)
    return float(total.mean())


def test_a_short_maddpg_run_beats_random_actions(tmp_path) -> None:
    config = TrainConfig("keep-away", episodes=2500, num_envs=100, log_every=500, save_every=2500)
    out = train(config, tmp_path / "learn")
    policy = load_policy(out, side="normal")
    trained = evaluate_normal_team(lambda obs, g: policy.act(obs, g))
    random = evaluate_normal_team(lambda obs, g: {"agent_0": torch.rand(len(obs["agent_0"]), 5, generator=g)})
    assert trained > random + 8.0, (trained, random)  # random is about -27; a learned policy heads for the goal


def test_policy_api(tmp_path) -> None:
    out = train(tiny("predator-prey"), tmp_path / "tag")
    normal, adversary = load_policy(out, "normal"), load_policy(out, "adversary")
    assert normal.agents == ["adversary_0", "adversary_1", "adversary_2"] and adversary.agents == ["agent_0"]
    assert normal.algorithm == "maddpg"
    env = make("predator-prey", 7, seed=0)
    obs = env.reset()
    a = normal.act(obs, torch.Generator().manual_seed(4))
    b = normal.act(obs, torch.Generator().manual_seed(4))
    assert all(torch.equal(a[k], b[k]) for k in a) and a["adversary_0"].shape == (7, 5)
    deterministic = normal.act(obs, deterministic=True)  # two softmaxes of the same logits: float32 ulps apart
    torch.testing.assert_close(deterministic["adversary_1"], torch.softmax(normal.logits(obs)[1], -1))
    env.step({**a, **adversary.act(obs)})


def corrupt(tmp_path, edit) -> str:
    """A copy of a trained checkpoint with one edit applied; returns the error message its loading gives."""
    import shutil

    source = tmp_path / "source"
    if not source.exists():
        train(tiny(), source)
    target = tmp_path / f"bad{len(list(tmp_path.iterdir()))}"
    shutil.copytree(source, target)
    edit(target)
    with pytest.raises(CheckpointError) as error:
        load_checkpoint(target)
    return str(error.value)


def edit_meta(change):
    def apply(path) -> None:
        meta = json.loads((path / "meta.json").read_text())
        change(meta)
        (path / "meta.json").write_text(json.dumps(meta))
    return apply


def test_bad_checkpoints_are_refused_with_the_file_named(tmp_path) -> None:
    def flip_byte(path) -> None:
        data = bytearray((path / "weights.safetensors").read_bytes())
        data[-3] ^= 0xFF
        (path / "weights.safetensors").write_bytes(bytes(data))

    def pickled_weights(path) -> None:
        (path / "weights.safetensors").write_bytes(pickle.dumps({"not": "tensors"}))
        edit_meta(lambda m: m.update(weights_sha256=sha256_file(path / "weights.safetensors")))(path)

    message = corrupt(tmp_path, flip_byte)
    assert "weights.safetensors" in message and "sha256" in message
    assert "not a readable safetensors" in corrupt(tmp_path, pickled_weights)
    assert "not valid JSON" in corrupt(tmp_path, lambda p: (p / "meta.json").write_text("{"))
    assert "do not match predator-prey" in corrupt(tmp_path, edit_meta(lambda m: m.update(scenario="predator-prey")))
    assert "unknown algorithm" in corrupt(tmp_path, edit_meta(lambda m: m["agents"][0].update(algorithm="ppo")))
    assert "observation/action sizes" in corrupt(tmp_path, edit_meta(lambda m: m["agents"][1].update(obs_dim=18)))
    assert "has role" in corrupt(tmp_path, edit_meta(lambda m: m["agents"][1].update(role="adversary")))
    assert "hidden" in corrupt(tmp_path, edit_meta(lambda m: m.update(hidden=[64, -1])))
    assert "has shape" in corrupt(tmp_path, edit_meta(lambda m: m.update(hidden=[64, 32])))
    assert "needs meta.json" in corrupt(tmp_path, lambda p: (p / "weights.safetensors").unlink())
    assert "not an arena checkpoint" in corrupt(tmp_path, edit_meta(lambda m: m.update(format="other")))
    with pytest.raises(CheckpointError, match="not a checkpoint directory"):
        load_checkpoint(tmp_path / "nowhere")


def test_curve_rewards_are_episode_returns(tmp_path) -> None:
    out = train(tiny(), tmp_path / "run")
    rows = (out / "curve.csv").read_text().splitlines()
    header, first = rows[0].split(","), rows[1].split(",")
    normal = float(first[header.index("reward_normal_team")])
    assert -60 < normal < 0 and np.isfinite(normal)  # 25 steps of minus a distance of order 1
