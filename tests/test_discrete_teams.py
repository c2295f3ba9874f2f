"""Teams trained on mpe2's discrete default (Discrete(5) actions) in the arena: exported from torch, imported as
weights or ONNX graphs, they play a cross-play cell as their categorical samples under the cell's noise would
(argmax when deterministic), stepped as mpe2 steps those actions, in both world profiles; disruption trains
against them; a bad discrete record is refused in one line naming the file."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from agents.checkpoint import CheckpointError, load_checkpoint
from agents.model_zoo import ZOO_DIR
from agents.onnx_import import ImportSettings, import_onnx
from agents.sampling import softmax
from agents.teams import Team, team_policy
from arena.configs import SET_SIZE, load
from arena.envs import MAX_CYCLES, make
from arena.errors import SettingsError
from arena.scenarios import get
from tournaments.evaluation import EvaluationSettings, evaluate, uniforms
from tournaments.reference import reference_evaluate

SCENARIO = "keep-away"
SPEC = get(SCENARIO)
ZOO_KEEP_AWAY = ZOO_DIR / SCENARIO / "maddpg" / "seed-0"
COUNT = 64
DISCRETE = ImportSettings(actions="discrete")
# float32 returns of magnitude up to ~50 after 25 steps. The written-out cell below does the evaluator's arithmetic
# on its layout, and was equal to it to the bit on all 2500 configurations (weights and onnxruntime); 1e-5 leaves
# room for a few float32 ulps should a kernel round another layout otherwise; each mistake planted in the sampling
# or the mapping (the noise ignored, another agent's noise, the softmax played instead) moved returns beyond it
ATOL = 1e-5


def policy(obs_dim: int, seed: int) -> torch.nn.Module:
    """A small discrete policy as an mpe2 user trains one: observations to the logits of Discrete(5)."""
    torch.manual_seed(seed)
    return torch.nn.Sequential(torch.nn.Linear(obs_dim, 16), torch.nn.ReLU(), torch.nn.Linear(16, SPEC.act_dim),
                               ).eval()


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, str]:
    root = tmp_path_factory.mktemp("discrete")
    exported = {}
    for seed, (agent, dim) in enumerate(zip(SPEC.agents, SPEC.obs_dims, strict=True)):
        exported[agent] = str(root / f"{agent}.onnx")
        # the TorchScript exporter: the same graph as the dynamo one, in a tenth of a second instead of seconds
        torch.onnx.export(policy(dim, seed), (torch.zeros(4, dim),), exported[agent], input_names=["obs"],
                          output_names=["logits"], dynamic_axes={"obs": {0: "batch"}}, dynamo=False)
    return exported


@pytest.fixture(scope="module")
def imported(files, tmp_path_factory):
    """The same discrete team as stacked weights (a TeamPolicy) and as ONNX graphs (an OnnxTeam)."""
    root = tmp_path_factory.mktemp("imported")
    return (import_onnx(SCENARIO, files, "discrete-mlp", root / "weights", DISCRETE),
            import_onnx(SCENARIO, files, "discrete-mlp", root / "graphs", replace(DISCRETE, onnxruntime=True)))


def written_out(normal: Team, adversary: Team) -> np.ndarray:
    """The normal team's returns on the first COUNT configurations, computed the obvious way on the evaluator's
    block of the whole set: every agent's logits plus its configuration's Gumbel noise; a discrete agent plays
    the one-hot of their argmax, mpe2's Box action for discrete action k (mpe2 profile), the others their
    softmax."""
    env = make(SCENARIO, SET_SIZE)
    obs = env.reset(load(SCENARIO))
    gumbel = (-torch.log(-torch.log(uniforms(SCENARIO, 0)))).float()  # (configs, steps, agents, actions)
    discrete = torch.tensor([agent in normal.discrete_agents + adversary.discrete_agents for agent in SPEC.agents])
    returns = torch.zeros(SET_SIZE)
    for t in range(MAX_CYCLES):
        logits = {agent: row for team in (normal, adversary)
                  for agent, row in zip(team.agents, team.logits(obs), strict=True)}
        # the evaluator's (N, B, A) layout, so that the softmax rounds as it does there
        noisy = torch.stack([logits[agent] + gumbel[:, t, k] for k, agent in enumerate(SPEC.agents)])
        one_hot = torch.nn.functional.one_hot(noisy.argmax(-1), SPEC.act_dim).float()
        actions = torch.where(discrete[:, None, None], one_hot, softmax(noisy))
        step = env.step(actions.transpose(0, 1))
        returns += step.rewards["agent_0"]
        obs = step.obs
    return returns[:COUNT].double().numpy()


@pytest.mark.parametrize("representation", ["weights", "graphs"])
def test_a_discrete_team_plays_its_categorical_samples_beside_ours(imported, representation) -> None:
    checkpoint = imported[representation == "graphs"]
    normal = team_policy(checkpoint, "normal")
    zoo = team_policy(load_checkpoint(ZOO_KEEP_AWAY), "adversary")
    assert bool(checkpoint.models) == (representation == "graphs") and normal.discrete_agents == ["agent_0"]
    sampled = evaluate(SCENARIO, normal, zoo, EvaluationSettings(count=COUNT)).normal
    np.testing.assert_allclose(sampled, written_out(normal, zoo), rtol=0, atol=ATOL)


def test_a_discrete_cell_is_mpe2s_own_rollout(imported) -> None:
    """Against mpe2's env itself, one configuration at a time, in float64 (as tests/test_reference_evaluation.py:
    1e-6 is far above the float64 gap)."""
    normal, zoo = team_policy(imported[0], "normal", torch.float64), \
        team_policy(load_checkpoint(ZOO_KEEP_AWAY), "adversary", torch.float64)
    ours = evaluate(SCENARIO, normal, zoo, EvaluationSettings(count=3, dtype="float64"))
    theirs = reference_evaluate(SCENARIO, normal, zoo, 3)
    np.testing.assert_allclose(ours.normal, theirs.normal, rtol=0, atol=1e-6)
    np.testing.assert_allclose(ours.adversary, theirs.adversary, rtol=0, atol=1e-6)


@pytest.mark.parametrize("profile", ["mpe2", "mpe-2018"])
def test_a_deterministic_discrete_team_plays_its_argmax_on_the_discrete_engine(imported, profile) -> None:
    """Both sides discrete and deterministic: the cell is the engine's own discrete mode (mpe2's Discrete(5),
    checked against mpe2 in tests/test_mpe2_parameters.py) stepped with each agent's argmax; in the 2018 world
    too, whose Box actions move the other way."""
    normal, adversary = team_policy(imported[0], "normal"), team_policy(imported[0], "adversary")
    got = evaluate(SCENARIO, normal, adversary, EvaluationSettings(count=COUNT, deterministic=True, profile=profile))
    env = make(SCENARIO, SET_SIZE, profile=profile, continuous_actions=False)
    obs = env.reset(load(SCENARIO))
    returns = torch.zeros(SET_SIZE)
    for _ in range(MAX_CYCLES):
        step = env.step({agent: row.argmax(-1) for team in (normal, adversary)
                         for agent, row in zip(team.agents, team.logits(obs), strict=True)})
        returns += step.rewards["agent_0"]
        obs = step.obs
    np.testing.assert_allclose(got.normal, returns[:COUNT].double().numpy(), rtol=0, atol=ATOL)


def test_a_discrete_victim_is_disrupted_and_stays_discrete(imported, tmp_path) -> None:
    from agents.checkpoint import write_checkpoint
    from agents.learner import Hyperparameters
    from tournaments import disruption

    victim = imported[0]
    settings = disruption.DisruptSettings(episodes=1, num_envs=3, profile="mpe-2018",
                                          hp=replace(Hyperparameters(), buffer_size=64))
    run = disruption.Disruptors([victim], [0], settings)
    obs = run.env(3).reset()
    generator = torch.Generator().set_state(run.act_generators[0].get_state())
    actions, _ = run.act(obs, run.learner.pad_observations(obs).unflatten(0, (1, 3)))
    # the victim draws its uniforms first from the run's acting stream; its categorical sample argmax(logits +
    # Gumbel noise) is stepped as the Box action the 2018 world's discrete mode makes of it
    logits = run.victims[0].logits(obs)
    index = (logits - torch.log(-torch.log(torch.rand(logits.shape, generator=generator))))[0].argmax(-1)
    discrete = make(SCENARIO, 3, profile="mpe-2018", continuous_actions=False)
    torch.testing.assert_close(actions["agent_0"], discrete.discrete_actions[discrete.agents.index("agent_0"), index],
                               rtol=0, atol=0)
    assert run.run_batch(3).shape == (1, 3, 1)
    write_checkpoint(tmp_path / "disruptor", run.actor_tensors(0), run.checkpoint_meta(0, 0.0))
    written = load_checkpoint(tmp_path / "disruptor")
    assert written.discrete("agent_0") and not written.discrete("adversary_0")
    assert team_policy(written, "normal").discrete_agents == ["agent_0"]


def test_acting_discretely_makes_another_team(files, imported, tmp_path) -> None:
    """The same weights acting on Box actions are another team: another identity in caches and tables. Exported
    again, each model says it is a Discrete(5) policy."""
    from agents.onnx_export import export_onnx

    continuous = import_onnx(SCENARIO, files, "discrete-mlp", tmp_path / "continuous")
    assert continuous.meta["weights_sha256"] == imported[0].meta["weights_sha256"]
    assert continuous.sha256 == continuous.meta["weights_sha256"] != imported[0].sha256
    assert not team_policy(continuous, "all").discrete_agents
    export_onnx(imported[0].path, tmp_path / "out")
    layout = json.loads((tmp_path / "out" / "layout.json").read_text())
    assert layout["weights_sha256"] == imported[0].meta["weights_sha256"]
    assert [(entry["action"], entry["acting"][:6]) for entry in layout["agents"]] == [("Discrete(5)", "argmax")] * 2


def one_line(error: pytest.ExceptionInfo[Exception]) -> str:
    message = str(error.value)
    assert "\n" not in message
    return message


def test_bad_discrete_records_are_refused_in_one_line(imported, tmp_path) -> None:
    source = imported[0].path
    for record, fragment in ((
            {"outputs": "logits", "actions": "discret"}, "whose 'actions', if given, continuous or discrete"),
            ({"outputs": "actions", "actions": "discrete"}, "agent_0 acts with discrete actions, .* 'outputs' must "
                                                            "be 'logits'")):
        broken = tmp_path / record["actions"]
        broken.mkdir()
        for name in ("weights.safetensors", "meta.json"):
            (broken / name).write_bytes((source / name).read_bytes())
        meta = json.loads((broken / "meta.json").read_text())
        meta["imported"]["agent_0"].update(record)
        (broken / "meta.json").write_text(json.dumps(meta))
        with pytest.raises(CheckpointError, match=fragment) as error:
            load_checkpoint(broken)
        assert one_line(error).startswith(str(broken / "meta.json"))
    with pytest.raises(SettingsError, match="--actions discrete needs --outputs logits") as refused:
        ImportSettings(actions="discrete", outputs="actions")
    with pytest.raises(SettingsError, match="actions must be continuous or discrete") as refused:
        ImportSettings(actions="Discrete(5)")
    one_line(refused)


@pytest.mark.parametrize("scenario", ["cooperative-reference", "world-communication"])
def test_more_discrete_actions_than_box_entries_are_refused_before_reading(scenario, tmp_path) -> None:
    """The arena plays a discrete agent's logits at its Box width: where mpe2's Discrete(n) is wider (the reference
    agents' 50, the leader's 20), an import is refused in one line before any model is read."""
    spec = get(scenario)
    models = {agent: str(tmp_path / f"{agent}.onnx") for agent in spec.agents}  # never opened
    with pytest.raises(SettingsError, match="cannot be imported yet") as refused:
        import_onnx(scenario, models, "mappo", tmp_path / "team", DISCRETE)
    wider = "Discrete(20), Box 9" if scenario == "world-communication" else "Discrete(50), Box 15"
    assert wider in one_line(refused)
    assert not (tmp_path / "team").exists()
