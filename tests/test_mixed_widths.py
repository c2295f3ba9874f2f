"""Scenarios whose agents act with Boxes of different widths (cooperative-communication's speaker 3 and listener 5,
world-communication's leader 9 and the others 5) train, load as teams, and play cross-play and disruption:
the learners, teams and evaluator lay actions out at the widest width, each agent's own in its first entries."""

from __future__ import annotations

import json
import shutil
import warnings
from dataclasses import replace

import numpy as np
import pytest
import torch

from agents.checkpoint import load_checkpoint
from agents.learner import Hyperparameters
from agents.teams import NoTeam, TeamPolicy
from arena.scenarios import get
from tests.command_line import in_process
from tournaments.crossplay import Cell, cell_key, play_cell
from tournaments.disruption import Disruptors, DisruptSettings
from tournaments.evaluation import EvaluationSettings, evaluate
from tournaments.population import load_population
from tournaments.reference import reference_evaluate
from tournaments.scheduling import Execution
from tournaments.traitors import Traitor

SCENARIOS = ("cooperative-communication", "world-communication")
# a few hundred environment steps and a dozen update rounds: enough to move every actor off its initialisation
TINY_TRAIN = ["--episodes", "40", "--num-envs", "20", "--learning-starts", "500", "--batch-size", "32",
              "--buffer-size", "2000", "--hidden", "16,16", "--log-every", "20", "--save-every", "40"]
FLOAT64_ATOL = 1e-6  # as tests/test_reference_evaluation.py: float64 kernels differ in the last bits only


@pytest.fixture(scope="module")
def teams(tmp_path_factory):
    """Tiny teams trained by `arena train`: an M3DDPG one on cooperative-communication, and on
    world-communication a MADDPG (seed 0) and an M3DDPG one (seed 1)."""
    root = tmp_path_factory.mktemp("mixed")
    for scenario, algo, seed in ((SCENARIOS[0], "m3ddpg", 1), (SCENARIOS[1], "maddpg", 0), (SCENARIOS[1], "m3ddpg", 1)):
        done = in_process("train", "--env", scenario, "--algo", algo, "--seed", str(seed), "--out",
                          str(root / scenario / algo), *TINY_TRAIN)
        assert done.returncode == 0, done.stderr
    return root


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_checkpoints_store_each_actor_at_its_own_width(teams, scenario: str) -> None:
    spec = get(scenario)
    checkpoint = load_checkpoint(teams / scenario / "m3ddpg")
    assert [a.act_dim for a in checkpoint.agents] == list(spec.act_dims)
    for agent, width in zip(spec.agents, spec.act_dims, strict=True):
        assert tuple(checkpoint.tensors[f"actor.{agent}.2.weight"].shape) == (16, width)
        assert tuple(checkpoint.tensors[f"actor.{agent}.2.bias"].shape) == (width,)


def test_a_checkpoint_with_another_width_is_refused(teams, tmp_path) -> None:
    folder = tmp_path / "changed"
    shutil.copytree(teams / "world-communication" / "maddpg", folder)
    meta = json.loads((folder / "meta.json").read_text())
    meta["agents"][0]["act_dim"] = 5  # the leader's own width is 9
    (folder / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=r"leadadversary_0 has observation/action sizes \(34, 5\), "
                                         r"world-communication has \(34, 9\)"):
        load_checkpoint(folder)


def test_a_world_communication_cell_is_mpe2s_own_episode(teams) -> None:
    """A cross-play cell through the batched evaluator equals mpe2's env stepped with each agent's own Box,
    in float64; the padding of the five-wide agents is never stepped."""
    first, second = load_population([teams / "world-communication" / a for a in ("maddpg", "m3ddpg")])
    settings = EvaluationSettings(count=3, dtype="float64")
    played = play_cell(cell_key(Cell("world-communication", first, second), settings), first.checkpoint,
                       second.checkpoint)
    normal = TeamPolicy(first.checkpoint, "normal", torch.float64)
    adversary = TeamPolicy(second.checkpoint, "adversary", torch.float64)
    expected = reference_evaluate("world-communication", normal, adversary, 3)
    np.testing.assert_allclose(played["normal_reward"], expected.normal, rtol=0, atol=FLOAT64_ATOL)
    np.testing.assert_allclose(played["adversary_reward"], expected.adversary, rtol=0, atol=FLOAT64_ATOL)


def test_a_cooperative_communication_team_is_mpe2s_own_episode(teams) -> None:
    """The speaker's 3-wide message and the listener's 5-wide movement, as the evaluator steps them, equal mpe2's
    env in float64."""
    team = load_checkpoint(teams / SCENARIOS[0] / "m3ddpg")
    normal, nobody = TeamPolicy(team, "normal", torch.float64), NoTeam(get(SCENARIOS[0]).action_width)
    returns = evaluate(SCENARIOS[0], normal, nobody, EvaluationSettings(count=3, dtype="float64"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the reference's mean over the absent adversary: NaN
        expected = reference_evaluate(SCENARIOS[0], normal, nobody, 3)
    np.testing.assert_allclose(returns.normal, expected.normal, rtol=0, atol=FLOAT64_ATOL)
    assert np.isnan(returns.adversary).all()


def test_a_world_communication_disruptor_learns_against_a_frozen_team(teams) -> None:
    victim = load_checkpoint(teams / "world-communication" / "maddpg")
    settings = DisruptSettings(episodes=20, hp=Hyperparameters(learning_starts=200, batch_size=32, buffer_size=2000))
    run = Disruptors([victim], [0], settings)
    assert run.learned == ["agent_0", "agent_1"]
    before = {k: v.clone() for k, v in victim.tensors.items()}
    run.run_batch(20)
    assert run.update_rounds > 0 and not run.diverged
    assert all(torch.equal(before[k], victim.tensors[k]) for k in before)
    returns = run.evaluate(0, 5)
    assert np.isfinite(returns.normal).all() and np.isfinite(returns.adversary).all()
    tensors = run.actor_tensors(0)
    assert tuple(tensors["actor.agent_0.2.weight"].shape) == (16, 5)
    assert tuple(tensors["actor.leadadversary_0.2.weight"].shape) == (16, 9)


def test_a_world_communication_team_goes_through_onnx_and_back(teams, tmp_path) -> None:
    """Exported per agent at its own width, imported as weights and as onnxruntime graphs: both teams give the
    original's logits (the five-wide agents' padding at -inf) and play; a side model of mixed widths is refused."""
    pytest.importorskip("onnxruntime")
    from agents.onnx_export import export_onnx
    from agents.onnx_import import ImportSettings, import_onnx
    from agents.teams import team_policy

    spec = get(SCENARIOS[1])
    original = load_checkpoint(teams / SCENARIOS[1] / "m3ddpg")
    export_onnx(original.path, tmp_path / "onnx")
    files = {agent: tmp_path / "onnx" / f"{agent}.onnx" for agent in spec.agents}
    converted = import_onnx(SCENARIOS[1], files, "outside", tmp_path / "weights")
    kept = import_onnx(SCENARIOS[1], files, "outside", tmp_path / "graphs", ImportSettings(onnxruntime=True))
    assert not converted.models and kept.models and [a.act_dim for a in kept.agents] == list(spec.act_dims)
    obs = {a: torch.randn(7, d) for a, d in zip(spec.agents, spec.obs_dims, strict=True)}
    expected = TeamPolicy(original, "all").logits(obs)
    assert torch.isinf(expected[1:, :, 5:]).all() and torch.isfinite(expected[0]).all()
    for checkpoint in (converted, kept):  # baddbmm and onnxruntime round float32 differently: a few ulps
        torch.testing.assert_close(team_policy(checkpoint, "all").logits(obs), expected, rtol=1e-5, atol=1e-5)
    returns = evaluate(SCENARIOS[1], team_policy(kept, "normal"), team_policy(converted, "adversary"),
                       EvaluationSettings(count=2))
    assert np.isfinite(returns.normal).all() and np.isfinite(returns.adversary).all()
    with pytest.raises(ValueError, match="the normal side's agents act with different widths"):
        import_onnx(SCENARIOS[1], {"normal": files["leadadversary_0"], "adversary": files["agent_0"]}, "x",
                    tmp_path / "side")


def test_a_traitor_among_mixed_widths_plays_its_own_box(teams, tmp_path) -> None:
    """A predator turned traitor in world communication, beside its 9-wide leader (the others 5): exact at
    strength 0, and at strength 1 the team its learning curve measured, its 5-wide actions in the 9-wide layout."""
    member = load_population([teams / "world-communication" / "maddpg"])[0]
    settings = EvaluationSettings(count=16)
    threat = Traitor(strength=1.0, agent="adversary_0", episodes=40, eval_every=40, configs=16)
    bound = threat.prepare([member], settings, Execution(jobs=1, cache=tmp_path / "cache"))[member.sha256]
    normal, adversary = member.team("normal"), member.team("adversary")
    clean = evaluate("world-communication", normal, adversary, settings)
    at_zero = evaluate("world-communication", normal, adversary, settings, threats=[replace(bound, strength=0.0)])
    assert np.array_equal(at_zero.normal, clean.normal)
    at_one = evaluate("world-communication", normal, adversary, settings, threats=[bound])
    assert bound.curve is not None
    assert at_one.normal.mean() == pytest.approx(bound.curve["normal_reward"][0], rel=1e-6)
    assert not np.array_equal(at_one.normal, clean.normal)
