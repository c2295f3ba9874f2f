"""Teams trained on mpe2's discrete default (Discrete(5) actions) in the arena: exported from torch, imported as
weights or ONNX graphs, they play a cross-play cell as their categorical samples under the cell's noise would
(argmax when deterministic), stepped as mpe2 steps those actions, in both world profiles; disruption trains
against them; a bad discrete record is refused in one line naming the file."""

from __future__ import annotations

import json
from dataclasses import replace
from functools import lru_cache

import numpy as np
import pytest
import torch

from agents.checkpoint import CheckpointError, load_checkpoint
from agents.model_zoo import ZOO_DIR
from agents.onnx_import import ImportSettings, import_onnx
from agents.sampling import softmax
from agents.teams import NoTeam, Team, team_policy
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


# ---- agents with more discrete actions than Box entries -------------------------------------------------------
# simple_reference's agents move and speak: Discrete(50) = 5 moves x 10 messages, of a Box 15; world communication's
# leader likewise, Discrete(20) of a Box 9. Their networks give n logits, laid out beside the others' at the widest.
WIDE = ("cooperative-reference", "world-communication")
# configurations rolled out one at a time on mpe2 (world communication steps about 20 times slower there); the
# evaluator plays them as a set of their own, so that it steps that many worlds, not a block of the whole set
MPE2_COUNT = {"cooperative-reference": 10, "world-communication": 4}
WRITTEN_OUT = 16  # configurations of the written-out cells


def onnx_team(scenario: str, root, widths, seed: int) -> dict[str, str]:
    """One small MLP per agent, exported to ONNX, giving `widths` outputs (per agent)."""
    spec, models = get(scenario), {}
    for k, (agent, dim, width) in enumerate(zip(spec.agents, spec.obs_dims, widths, strict=True)):
        models[agent] = str(root / f"{agent}.onnx")
        torch.manual_seed(seed + k)
        net = torch.nn.Sequential(torch.nn.Linear(dim, 16), torch.nn.ReLU(), torch.nn.Linear(16, width)).eval()
        torch.onnx.export(net, (torch.zeros(4, dim),), models[agent], input_names=["obs"], output_names=["logits"],
                          dynamic_axes={"obs": {0: "batch"}}, dynamo=False)
    return models


@pytest.fixture(scope="module")
def wide(tmp_path_factory) -> dict[tuple[str, str], object]:
    """Per wide scenario: a discrete team (its agents' Discrete(n) logits) as weights and as ONNX graphs, and a Box
    team (logits of each agent's Box)."""
    teams = {}
    for scenario in WIDE:
        spec, root = get(scenario), tmp_path_factory.mktemp(scenario)
        discrete = onnx_team(scenario, root, spec.action_counts, 0)
        teams[scenario, "weights"] = import_onnx(scenario, discrete, "mappo", root / "weights", DISCRETE)
        teams[scenario, "graphs"] = import_onnx(scenario, discrete, "mappo", root / "graphs",
                                                replace(DISCRETE, onnxruntime=True))
        (root / "box").mkdir()
        teams[scenario, "box"] = import_onnx(scenario, onnx_team(scenario, root / "box", spec.act_dims, 100),
                                             "maddpg-like", root / "box-team")
    return teams


@lru_cache(maxsize=2)
def documented_uniforms(scenario: str, width: int) -> torch.Tensor:
    """The cross-play's uniforms as evaluation's docstring defines them, drawn here afresh: the first action_width
    entries from torch.Generator(noise_seed), the entries beyond from torch.Generator(noise_seed + 2**31) at the
    widest Discrete(n); noise_seed 0. (The generator keeps a seed's low 32 bits: the streams must differ.)"""
    spec = get(scenario)
    shape = (SET_SIZE, MAX_CYCLES, spec.num_agents)
    shared = torch.rand((*shape, spec.action_width), generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    extra = torch.rand((*shape, max(spec.action_counts) - spec.action_width),
                       generator=torch.Generator().manual_seed(2**31), dtype=torch.float64)
    assert not torch.equal(shared.flatten()[:64], extra.flatten()[:64])
    return torch.cat((shared, extra[..., : width - spec.action_width]), -1)


def sides(scenario: str, normal: Team, adversary: Team | None) -> tuple[Team, Team]:
    """A cell's two teams; a cooperative scenario's adversary is no team."""
    spec = get(scenario)
    return (normal, adversary) if spec.adversary_team else (normal, NoTeam(spec.action_width))


def mpe2_discrete_returns(scenario: str, teams: tuple[Team, Team], count: int) -> np.ndarray:
    """The normal team's returns on mpe2's own env with continuous_actions=False (Discrete(n) actions), one
    configuration at a time in float64, every agent stepped with its categorical sample argmax(logits + g) under
    the documented noise."""
    from arena.configs.reference import impose, mpe2_env

    spec = get(scenario)
    discrete = [agent for team in teams for agent in team.discrete_agents]
    assert sorted(discrete) == sorted(spec.agents)
    gumbel = -torch.log(-torch.log(documented_uniforms(scenario, spec.logit_width(discrete))))
    env = mpe2_env(scenario, continuous_actions=False)
    world, rules = env.unwrapped.world, env.unwrapped.scenario
    returns = np.zeros(count)
    for c in range(count):
        impose(env, load(scenario), c)
        for t in range(MAX_CYCLES):
            obs = {agent: torch.as_tensor(rules.observation(world.agents[k], world))[None]
                   for k, agent in enumerate(spec.agents)}
            actions = {agent: int((logits + gumbel[c, t, spec.agents.index(agent), : len(logits)]).argmax())
                       for team in teams for agent, logits in zip(team.agents, team.logits(obs)[:, 0], strict=True)}
            _, rewards, *_ = env.step(actions)
            returns[c] += np.mean([rewards[agent] for agent in spec.normal_team])
    env.close()
    return returns


@pytest.mark.parametrize("scenario", WIDE)
def test_a_wide_discrete_cell_is_mpe2s_own_discrete_rollout(wide, scenario) -> None:
    """Every agent discrete, the reference agents' and the leader's n logits played whole: the cell's returns are
    mpe2's own discrete env stepped with the same categorical samples, in float64 (1e-6 is far above the float64
    gap of 25 steps)."""
    checkpoint = wide[scenario, "weights"]
    normal = team_policy(checkpoint, "normal", torch.float64)
    adversary = team_policy(checkpoint, "adversary", torch.float64) if get(scenario).adversary_team else None
    teams = sides(scenario, normal, adversary)
    assert normal.logits({a: torch.zeros(1, d) .double() for a, d in normal.obs_dims.items()}).shape[-1] == max(
        get(scenario).action_counts)
    count = MPE2_COUNT[scenario]
    ours = evaluate(scenario, *teams, EvaluationSettings(count=count, dtype="float64"), load(scenario)[:count])
    np.testing.assert_allclose(ours.normal, mpe2_discrete_returns(scenario, teams, count), rtol=0, atol=1e-6)


def written_out_cell(scenario: str, normal: Team, adversary: Team, count: int) -> np.ndarray:
    """The normal team's float32 returns on the first `count` configurations (as a block of their own), computed
    the obvious way in the evaluator's layout: stacked
    logits at the widest output in play, -inf beyond each agent's own, plus the documented noise; Box agents play
    the softmax of the first action_width entries, discrete agents the Box action of their noisy argmax."""
    spec = get(scenario)
    env = make(scenario, count)
    obs = env.reset(load(scenario)[:count])
    discrete = [agent for team in (normal, adversary) for agent in team.discrete_agents]
    width = spec.logit_width(discrete)
    gumbel = (-torch.log(-torch.log(documented_uniforms(scenario, width)[:count]))).float()
    own = torch.tensor(spec.output_widths(discrete))
    returns = torch.zeros(spec.num_agents, count)
    for t in range(MAX_CYCLES):
        logits = {agent: row for team in (normal, adversary)
                  for agent, row in zip(team.agents, team.logits(obs), strict=True)}
        stacked = torch.stack([torch.nn.functional.pad(logits[agent], (0, width - logits[agent].shape[-1]),
                                                       value=-torch.inf) for agent in spec.agents])
        if spec.mixed_widths or width > spec.action_width:
            stacked = stacked.masked_fill(torch.arange(width) >= own[:, None, None], -torch.inf)
        noisy = stacked + gumbel[:, t].transpose(0, 1)
        boxes = softmax(noisy[..., : spec.action_width])
        actions = {}
        for i, agent in enumerate(spec.agents):
            part = env.action_slices[i]
            actions[agent] = (env.discrete_actions[i, noisy[i].argmax(-1)][:, part] if agent in discrete
                              else boxes[i, :, : spec.act_dims[i]])
        step = env.step(actions)
        returns += torch.stack([step.rewards[agent] for agent in spec.agents])
        obs = step.obs
    return returns[[spec.agents.index(agent) for agent in spec.normal_team]].mean(0).double().numpy()


@pytest.mark.parametrize("scenario", WIDE)
@pytest.mark.parametrize("kind", ["box", "weights"])
def test_wide_scenarios_cells_follow_the_documented_noise(wide, scenario, kind) -> None:
    """A Box team's cell is what it always was, to the bit: softmax(logits + g) on the first stream alone (the
    record's numbers). A discrete team's adds the second stream beyond the action width: equal to the written-out
    cell to ATOL (as above)."""
    spec = get(scenario)
    checkpoint = wide[scenario, kind]
    normal = team_policy(checkpoint, "normal")
    adversary = team_policy(checkpoint, "adversary") if spec.adversary_team else None
    teams = sides(scenario, normal, adversary)
    got = evaluate(scenario, *teams, EvaluationSettings(count=WRITTEN_OUT), load(scenario)[:WRITTEN_OUT]).normal
    expected = written_out_cell(scenario, *teams, WRITTEN_OUT)
    if kind == "box":
        np.testing.assert_array_equal(got, expected)
    else:
        np.testing.assert_allclose(got, expected, rtol=0, atol=ATOL)


@pytest.mark.parametrize("scenario", WIDE)
def test_a_wide_discrete_team_beside_a_box_team_is_the_naive_reference(wide, scenario) -> None:
    """Mixed cells, the discrete team played through onnxruntime: in cooperative reference, its agent_0 (the
    partner's seat, 50 logits) beside a Box team's agent_1; in world communication, its predators (the leader's
    20 logits) against Box prey. The naive mpe2 reference (one configuration at a time, a discrete agent stepped
    as the Box action mpe2 makes of its action) gives the same returns in float64."""
    from tournaments.seating import partner_seating, seated_teams

    spec = get(scenario)
    box = wide[scenario, "box"]
    if spec.adversary_team:
        teams = (team_policy(wide[scenario, "graphs"], "normal", torch.float64),
                 team_policy(box, "adversary", torch.float64))
    else:
        teams = seated_teams(spec, partner_seating(spec, "agent_0"), team_policy(box, "normal", torch.float64),
                             team_policy(wide[scenario, "graphs"], "normal", torch.float64))
    assert [agent for team in teams for agent in team.discrete_agents] == (
        list(spec.normal_team) if spec.adversary_team else ["agent_0"])
    count = MPE2_COUNT[scenario]
    ours = evaluate(scenario, *teams, EvaluationSettings(count=count, dtype="float64"), load(scenario)[:count])
    theirs = reference_evaluate(scenario, *teams, count)
    np.testing.assert_allclose(ours.normal, theirs.normal, rtol=0, atol=1e-6)
    np.testing.assert_allclose(ours.adversary, theirs.adversary, rtol=0, atol=1e-6)


def test_a_wide_discrete_victim_is_disrupted_and_stays_discrete(wide, tmp_path) -> None:
    """Cooperative reference: a disruptor in agent_0's seat beside the victim's discrete agent_1, whose sample
    from its 50 logits is stepped as mpe2's move k % 5 and message k // 5; its checkpoint keeps agent_1's 50
    outputs and discrete acting."""
    from agents.checkpoint import write_checkpoint
    from agents.learner import Hyperparameters
    from tournaments import disruption

    victim = wide["cooperative-reference", "weights"]
    settings = disruption.DisruptSettings(episodes=1, num_envs=3, hp=replace(Hyperparameters(), buffer_size=64))
    run = disruption.Disruptors([victim], [0], settings)
    assert run.learned == ["agent_0"] and run.victims[0].discrete_agents == ["agent_1"]
    obs = run.env(3).reset()
    generator = torch.Generator().set_state(run.act_generators[0].get_state())
    actions, _ = run.act(obs, run.learner.pad_observations(obs).unflatten(0, (1, 3)))
    logits = run.victims[0].logits(obs)
    assert logits.shape == (1, 3, 50)
    index = (logits - torch.log(-torch.log(torch.rand(logits.shape, generator=generator))))[0].argmax(-1)
    expected = torch.zeros(3, 15)
    expected[torch.arange(3), index % 5] = 1.0
    expected[torch.arange(3), 5 + index // 5] = 1.0
    torch.testing.assert_close(actions["agent_1"], expected, rtol=0, atol=0)
    assert run.run_batch(3).shape == (1, 3, 1)
    write_checkpoint(tmp_path / "disruptor", run.actor_tensors(0), run.checkpoint_meta(0, 0.0))
    written = load_checkpoint(tmp_path / "disruptor")
    assert written.discrete("agent_1") and not written.discrete("agent_0")
    assert (written.output_width("agent_1"), written.output_width("agent_0")) == (50, 15)
    assert team_policy(written, "normal").discrete_agents == ["agent_1"]


def test_threats_perturb_a_wide_discrete_team_and_are_exact_at_zero(wide) -> None:
    """A threat of each kind on the discrete team of cooperative reference (observations: the attack, whose
    gradients go through the 50 logits; actions; physics): strength 0 is its clean cell to the bit, its suite's
    third strength moves it."""
    from tournaments.threats import THREATS, make_threat

    scenario, spec = "cooperative-reference", get("cooperative-reference")
    teams = sides(scenario, team_policy(wide[scenario, "weights"], "normal"), None)
    configs, settings = load(scenario)[:WRITTEN_OUT], EvaluationSettings(count=WRITTEN_OUT)
    clean = evaluate(scenario, *teams, settings, configs).normal
    for name in ("obs-attack", "action-tremble", "mass-shift"):
        make_threat(name, 0.0).check(spec)
        for strength, same in ((0.0, True), (THREATS[name].suite[2], False)):
            got = evaluate(scenario, *teams, settings, configs, threats=[make_threat(name, strength)]).normal
            assert np.array_equal(got, clean) == same, (name, strength)
