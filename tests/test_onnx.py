"""ONNX teams in and out: zoo teams exported and run by onnxruntime as we run them, torch MLPs exported, imported
and played against the zoo, models that act directly, side models, and hostile files refused in one line."""

from __future__ import annotations

import json
import shutil

import numpy as np
import onnx
import onnxruntime
import pytest
import torch
from onnx import TensorProto, helper, numpy_helper

from agents.checkpoint import CheckpointError, load_checkpoint
from agents.model_zoo import ZOO_DIR
from agents.onnx_export import export_onnx
from agents.onnx_import import ImportSettings, import_onnx
from agents.onnx_models import OnnxModelError, read_actor
from agents.sampling import softmax
from agents.teams import TeamPolicy, team_policy
from arena.configs import load
from arena.envs import make
from arena.scenarios import get
from tests.rounding import UNIT, assert_within, rounding_bound, softmax_bound
from tournaments.evaluation import EvaluationSettings, evaluate, gumbel_noise
from tournaments.reference import reference_evaluate

ZOO_TEAM = ZOO_DIR / "predator-prey" / "maddpg" / "seed-0"
ZOO_KEEP_AWAY = ZOO_DIR / "keep-away" / "maddpg" / "seed-0"
KEEP_AWAY = get("keep-away")
FEW = EvaluationSettings(count=64)


def session(path) -> onnxruntime.InferenceSession:
    return onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])


def test_an_exported_zoo_team_runs_in_onnxruntime_as_it_runs_here(tmp_path) -> None:
    files = export_onnx(ZOO_TEAM, tmp_path)
    layout = json.loads((tmp_path / "layout.json").read_text())
    checkpoint = load_checkpoint(ZOO_TEAM)
    assert [a["name"] for a in layout["agents"]] == list(checkpoint.spec.agents)
    assert layout["weights_sha256"] == checkpoint.sha256 and len(files) == 5
    team = TeamPolicy(checkpoint, "all")
    env = make("predator-prey", 2500)
    obs = env.reset(load("predator-prey"))
    noise = gumbel_noise("predator-prey", 0, 0, 2500, torch.float32, torch.device("cpu"))
    for t in range(3):  # the fixed configurations and two steps on, as the evaluator plays them
        ours = team.logits(obs)
        for k, entry in enumerate(layout["agents"]):
            assert entry["input"]["shape"] == ["batch", checkpoint.agents[k].obs_dim]
            (theirs,) = session(tmp_path / entry["file"]).run(None, {"obs": obs[entry["name"]].numpy()})
            theirs = torch.from_numpy(theirs)
            # onnxruntime and torch pick their float32 matrix kernels per CPU: bit for bit on some machines, not
            # on others. Each is within the rounding bound of the exact logits, so they are within twice it (other
            # summation orders, simulated, came within 2.4% of it; a dropped bias or a transposed weight is 2 to 25
            # off, float16-rounded weights 0.03)
            bound = 2 * rounding_bound(checkpoint.layers(entry["name"]), obs[entry["name"]])
            assert_within(theirs, ours[k], bound, "logits")
            assert_within(softmax(theirs), softmax(ours[k]), softmax_bound(softmax(ours[k]), bound), "softmax")
            noisy = bound + 2 * UNIT * (ours[k] + noise[t, k]).abs()  # adding the noise rounds on each side
            acted = softmax(ours[k] + noise[t, k])
            assert_within(softmax(theirs + noise[t, k]), acted, softmax_bound(acted, noisy), "actions")
        obs = env.step(softmax(ours + noise[t]).transpose(0, 1)).obs


class TorchTeam:
    """Torch modules as a team for the evaluator, the reference an imported team must match."""

    def __init__(self, modules, outputs_actions=False) -> None:
        self.agents, self.modules, self.outputs_actions = list(modules), modules, outputs_actions
        self.discrete_agents: list[str] = []

    def logits(self, obs):
        with torch.no_grad():
            return torch.stack([self.modules[agent](obs[agent]) for agent in self.agents])


def mlp(obs_dim: int, act_dim: int, seed: int, last=None) -> torch.nn.Module:
    torch.manual_seed(seed)
    layers = [torch.nn.Linear(obs_dim, 32), torch.nn.ReLU(), torch.nn.Linear(32, 24), torch.nn.ReLU(),
              torch.nn.Linear(24, act_dim)]
    return torch.nn.Sequential(*layers, *([last] if last is not None else [])).eval()


def exported(module: torch.nn.Module, obs_dim: int, path) -> str:
    torch.onnx.export(module, (torch.zeros(4, obs_dim),), path, input_names=["observation"], output_names=["out"],
                      dynamic_shapes=({0: torch.export.Dim("batch")},), external_data=False, verbose=False)
    return str(path)


@pytest.fixture(scope="module")
def outside(tmp_path_factory):
    """A keep-away team as another library would hand it over: torch MLPs exported with torch.onnx.export."""
    root = tmp_path_factory.mktemp("outside")
    modules = {agent: mlp(dim, KEEP_AWAY.act_dim, seed) for seed, (agent, dim) in
               enumerate(zip(KEEP_AWAY.agents, KEEP_AWAY.obs_dims, strict=True))}
    files = {agent: exported(module, KEEP_AWAY.obs_dims[k], root / f"{agent}.onnx")
             for k, (agent, module) in enumerate(modules.items())}
    return modules, files


def returns(normal, adversary, settings=FEW):
    done = evaluate("keep-away", normal, adversary, settings)
    return done.normal, done.adversary


def test_an_imported_mlp_plays_as_the_torch_modules_it_came_from(outside, tmp_path) -> None:
    modules, files = outside
    converted = import_onnx("keep-away", files, "outside-mlp", tmp_path / "weights")
    kept = import_onnx("keep-away", files, "outside-mlp", tmp_path / "graphs", ImportSettings(onnxruntime=True))
    assert not converted.models and converted.hidden == (32, 24) and kept.models
    assert {a.algorithm for a in converted.agents} == {"outside-mlp"}
    assert converted.meta["imported"]["agent_0"]["source_sha256"] == kept.meta["import"]["models"][1]["sha256"]
    obs = {a: torch.randn(50, d) for a, d in zip(KEEP_AWAY.agents, KEEP_AWAY.obs_dims, strict=True)}
    reference = TorchTeam(modules).logits(obs)
    for checkpoint in (converted, kept):  # stacked baddbmm, onnxruntime, torch's Linear: three kernels per CPU
        logits = team_policy(checkpoint, "all").logits(obs)
        for k, agent in enumerate(KEEP_AWAY.agents):
            layers = [(m.weight.T, m.bias) for m in modules[agent] if isinstance(m, torch.nn.Linear)]
            with torch.no_grad():
                assert_within(logits[k], reference[k], 2 * rounding_bound(layers, obs[agent]), agent)
    # a whole cell: the converted normal team against the onnxruntime adversary, as the modules play it. Logits
    # that round differently (simulated: every logit nudged by up to 16 float32 ulps, three draws) moved these
    # returns, of size up to 55, by under 6e-6
    got = returns(team_policy(converted, "normal"), team_policy(kept, "adversary"))
    want = returns(TorchTeam({"agent_0": modules["agent_0"]}), TorchTeam({"adversary_0": modules["adversary_0"]}))
    for ours, theirs in zip(got, want, strict=True):
        np.testing.assert_allclose(ours, theirs, rtol=1e-5, atol=1e-5)


def test_models_that_act_directly_are_taken_as_they_are(tmp_path) -> None:
    """With --outputs actions nothing samples: the same cell with and without Gumbel noise is the same."""
    files = {}
    for k, (agent, dim) in enumerate(zip(KEEP_AWAY.agents, KEEP_AWAY.obs_dims, strict=True)):
        model = actor_graph(dim, np.random.default_rng(k).standard_normal((dim, KEEP_AWAY.act_dim)))
        model.graph.node[0].output[0] = "inner"
        model.graph.node.append(helper.make_node("Sigmoid", ["inner"], ["logits"]))
        onnx.save(model, tmp_path / f"{agent}.onnx")
        files[agent] = str(tmp_path / f"{agent}.onnx")
    acting = import_onnx("keep-away", files, "sigmoid", tmp_path / "acting", ImportSettings(outputs="actions"))
    assert acting.models  # a sigmoid on top is not a plain MLP: played by onnxruntime
    normal, adversary = team_policy(acting, "normal"), team_policy(acting, "adversary")
    sampled = returns(normal, adversary)
    deterministic = returns(normal, adversary, EvaluationSettings(count=64, deterministic=True))
    np.testing.assert_array_equal(sampled[0], deterministic[0])  # the same code on the same batch: bit for bit
    # and as mpe2's own env plays them, one configuration at a time: mpe2's float64 physics against the float32
    # engine, 25 steps, here within 6e-6 (tests/test_reference_evaluation.py measures this gap)
    slow = reference_evaluate("keep-away", normal, adversary, 3)
    np.testing.assert_allclose(slow.normal, sampled[0][:3], rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(slow.adversary, sampled[1][:3], rtol=1e-4, atol=1e-4)
    obs = {a: torch.randn(3, d) for a, d in zip(KEEP_AWAY.agents, KEEP_AWAY.obs_dims, strict=True)}
    (direct,) = session(files["agent_0"]).run(None, {"obs": obs["agent_0"].numpy()})
    # one model, one onnxruntime, one batch on one machine: equal bit for bit; float32's default tolerance only
    # leaves onnxruntime room to pick another kernel for another session
    torch.testing.assert_close(normal.act(obs)["agent_0"], torch.from_numpy(direct))


def actor_graph(obs_dim: int, weight: np.ndarray) -> onnx.ModelProto:
    """(batch, obs_dim) -> (batch, act_dim): one Gemm layer, written with onnx's helper."""
    graph = helper.make_graph(
        [helper.make_node("Gemm", ["obs", "w", "b"], ["logits"])], "actor",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", obs_dim])],
        [helper.make_tensor_value_info("logits", TensorProto.FLOAT, ["batch", weight.shape[1]])],
        [numpy_helper.from_array(weight.astype(np.float32), "w"),
         numpy_helper.from_array(np.zeros(weight.shape[1], np.float32), "b")])
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], ir_version=8)


def side_model(path, agents: int, obs_dim: int, act_dim: int, seed: int) -> str:
    """(batch, K, obs) -> (batch, K, act): one linear map per agent, as a multi-agent library stacks them."""
    rng = np.random.default_rng(seed)
    weight, bias = rng.standard_normal((agents, obs_dim, act_dim)), rng.standard_normal((agents, 1, act_dim))
    graph = helper.make_graph(
        [helper.make_node("Transpose", ["obs"], ["agent_major"], perm=[1, 0, 2]),
         helper.make_node("MatMul", ["agent_major", "weight"], ["product"]),
         helper.make_node("Add", ["product", "bias"], ["shifted"]),
         helper.make_node("Transpose", ["shifted"], ["logits"], perm=[1, 0, 2])], "side",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", agents, obs_dim])],
        [helper.make_tensor_value_info("logits", TensorProto.FLOAT, ["batch", agents, act_dim])],
        [numpy_helper.from_array(weight.astype(np.float32), "weight"),
         numpy_helper.from_array(bias.astype(np.float32), "bias")])
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], ir_version=8), path)
    return str(path)


def test_a_side_model_plays_its_agents_with_one_call(tmp_path) -> None:
    spec = get("predator-prey")
    files = {"normal": side_model(tmp_path / "predators.onnx", 3, 16, 5, 0),
             "adversary": side_model(tmp_path / "prey.onnx", 1, 14, 5, 1)}
    checkpoint = import_onnx("predator-prey", files, "stacked", tmp_path / "team")
    team = team_policy(checkpoint, "normal")
    assert len(team.sessions) == 1 and len(team.sessions[0][1]) == 1
    obs = {a: torch.randn(6, d) for a, d in zip(spec.agents, spec.obs_dims, strict=True)}
    stacked = torch.stack([obs[a] for a in spec.normal_team], 1).numpy()
    (want,) = session(files["normal"]).run(None, {"obs": stacked})
    # the same model and inputs through onnxruntime on both sides (see above)
    torch.testing.assert_close(team.logits(obs), torch.from_numpy(want).transpose(0, 1))


def test_the_round_trip_from_the_command_line_ends_in_a_report(outside, tmp_path) -> None:
    """Import outside models and play them against a zoo team: the report shows the user's label; a bad model
    is one line naming its file."""
    from typer.testing import CliRunner

    from arena.cli import app

    _, files = outside
    runner = CliRunner()
    done = runner.invoke(app, ["import", "onnx", "--env", "keep-away", "--algo", "outside-mlp", "--out",
                               str(tmp_path / "imported"), *(f"--agent={a}={p}" for a, p in files.items())])
    assert done.exit_code == 0 and "stacked weights" in done.stdout, done.output
    # the same models as a team trained on mpe2's discrete default (tests/test_discrete_teams.py checks its play)
    done = runner.invoke(app, ["import", "onnx", "--env", "keep-away", "--algo", "outside-discrete", "--actions",
                               "discrete", "--out", str(tmp_path / "discrete"),
                               *(f"--agent={a}={p}" for a, p in files.items())])
    assert done.exit_code == 0, done.output
    done = runner.invoke(app, ["crossplay", "--envs", "keep-away", "--population", str(tmp_path / "imported"),
                               "--population", str(tmp_path / "discrete"), "--population", str(ZOO_KEEP_AWAY),
                               "--configs", "20", "--jobs", "1", "--cache", str(tmp_path / "cache"), "--out",
                               str(tmp_path / "xp")])
    assert done.exit_code == 0, done.output
    matrix = (tmp_path / "xp" / "matrix.csv").read_text()
    # both sides of each imported team, against the three adversaries or normal teams
    assert matrix.count("outside-mlp") == matrix.count("outside-discrete") == 6 and "maddpg" in matrix
    report = (tmp_path / "xp" / "report" / "REPORT.md").read_text()
    assert "outside-mlp" in report and "outside-discrete" in report
    bad = runner.invoke(app, ["import", "onnx", "--env", "keep-away", "--algo", "x", "--out", str(tmp_path / "bad"),
                              f"--agent=normal={files['adversary_0']}", f"--agent=adversary={files['adversary_0']}"])
    lines = [line for line in bad.stderr.splitlines() if line.strip()]
    assert bad.exit_code == 1 and len(lines) == 1 and files["adversary_0"] in lines[0], bad.output
    assert not (tmp_path / "bad").exists()


# hostile and broken files: each refused with an OnnxModelError naming the file, before anything runs

def valid_model() -> onnx.ModelProto:
    return actor_graph(19, np.ones((19, 5)))


def with_node(node: onnx.NodeProto, domain: str | None = None) -> onnx.ModelProto:
    model = valid_model()
    model.graph.node[0].output[0] = "inner"
    model.graph.node.append(node)
    if domain is not None:
        model.opset_import.append(helper.make_opsetid(domain, 1))
    return model


def huge_tensor() -> onnx.ModelProto:
    model = valid_model()
    bias = model.graph.initializer[1]
    bias.ClearField("dims")
    bias.dims.extend([2**20, 2**20])  # declared, with the data of 5 floats behind it
    return model


def external_data() -> onnx.ModelProto:
    model = valid_model()
    tensor = model.graph.initializer[0]
    tensor.ClearField("raw_data")
    tensor.data_location = TensorProto.EXTERNAL
    tensor.external_data.append(onnx.StringStringEntryProto(key="location", value="/etc/passwd"))
    return model


def integer_input() -> onnx.ModelProto:
    model = valid_model()
    model.graph.input[0].type.tensor_type.elem_type = TensorProto.INT64
    model.graph.node[0].input[0] = "floats"
    model.graph.node.insert(0, helper.make_node("Cast", ["obs"], ["floats"], to=TensorProto.FLOAT))
    return model


HOSTILE = {
    "not-onnx": (b'{"weights": [1, 2, 3]}', "not"),
    "empty": (b"", "not an ONNX model"),
    # onnxruntime's own contrib operators run there, but are not standard ONNX
    "custom-op": (with_node(helper.make_node("Gelu", ["inner"], ["logits"], domain="com.microsoft"), "com.microsoft"),
                  "domain 'com.microsoft'"),
    "unknown-op": (with_node(helper.make_node("FancyActivation", ["inner"], ["logits"])),
                   "'FancyActivation' is not among"),
    # a standard operator, valid here, outside the list: random numbers in a policy the arena seeds itself
    "unlisted-op": (with_node(helper.make_node("RandomNormalLike", ["inner"], ["logits"])),
                    "'RandomNormalLike' is not among"),
    "huge-tensor": (huge_tensor(), "elements"),
    "external-data": (external_data(), "external data"),
    "integer-input": (integer_input(), "float32 or float64"),
}


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_hostile_models_are_refused_with_the_file_named(case, tmp_path) -> None:
    content, fragment = HOSTILE[case]
    path = tmp_path / f"{case}.onnx"
    path.write_bytes(content if isinstance(content, bytes) else content.SerializeToString())
    with pytest.raises(OnnxModelError, match=fragment) as error:
        read_actor(path, 19, 5)
    assert str(path) in str(error.value) and "\n" not in str(error.value)


def test_truncated_wrong_sized_and_oversized_files_are_refused(tmp_path, monkeypatch) -> None:
    good = tmp_path / "good.onnx"
    onnx.save(valid_model(), good)
    data = good.read_bytes()
    assert read_actor(good, 19, 5).layout == "agent"
    for cut in (7, len(data) // 3, len(data) // 2, len(data) - 40, len(data) - 1):
        (tmp_path / "cut.onnx").write_bytes(data[:cut])
        with pytest.raises(OnnxModelError, match=r"cut\.onnx"):
            read_actor(tmp_path / "cut.onnx", 19, 5)
    with pytest.raises(OnnxModelError, match=r"maps \(batch, 19\) to \(batch, 5\), the agents need \(batch, 8\)"):
        read_actor(good, 8, 5)
    with pytest.raises(OnnxModelError, match="to \\(batch, 3\\)"):
        read_actor(good, 19, 3)
    monkeypatch.setattr("agents.onnx_models.MAX_BYTES", len(data) - 1)
    with pytest.raises(OnnxModelError, match="more than the limit"):
        read_actor(good, 19, 5)


def test_a_stored_onnx_team_is_checked_again_on_every_load(outside, tmp_path) -> None:
    _, files = outside
    checkpoint = import_onnx("keep-away", files, "outside", tmp_path / "team", ImportSettings(onnxruntime=True))
    stored = checkpoint.path / "onnx" / "agent_0.onnx"
    data = bytearray(stored.read_bytes())
    data[-20] ^= 0xFF
    stored.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match=r"does not match meta\.json"):
        load_checkpoint(checkpoint.path)
    # a hostile model put in its place, with the hash rewritten to match, is still refused
    from agents.checkpoint import models_sha256

    hostile = with_node(helper.make_node("FancyActivation", ["inner"], ["logits"])).SerializeToString()
    stored.write_bytes(hostile)
    meta = json.loads((checkpoint.path / "meta.json").read_text())
    meta["weights_sha256"] = models_sha256([(checkpoint.path / e["file"]).read_bytes() for e in meta["onnx_models"]])
    (checkpoint.path / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(OnnxModelError, match="FancyActivation"):
        load_checkpoint(checkpoint.path)
    with pytest.raises(ValueError, match="label"):
        import_onnx("keep-away", files, "no spaces", tmp_path / "other")
    with pytest.raises(ValueError, match="no model for agent_0"):
        import_onnx("keep-away", {"adversary_0": files["adversary_0"]}, "x", tmp_path / "other")
    with pytest.raises(CheckpointError, match="already holds a checkpoint"):
        import_onnx("keep-away", files, "x", checkpoint.path)
    shutil.rmtree(checkpoint.path)


def test_an_imported_mlp_can_be_disrupted_and_an_onnxruntime_team_is_refused(outside, tmp_path) -> None:
    from dataclasses import replace

    from agents.checkpoint import write_checkpoint
    from agents.learner import Hyperparameters
    from tournaments import disruption

    _, files = outside
    victim = import_onnx("keep-away", files, "outside-mlp", tmp_path / "victim", ImportSettings(outputs="actions"))
    settings = disruption.DisruptSettings(episodes=1, num_envs=2, hp=replace(Hyperparameters(), buffer_size=16))
    run = disruption.Disruptors([victim], [0], settings)
    assert run.victims[0].outputs_actions and not run.teams[0].outputs_actions
    write_checkpoint(tmp_path / "disruptor", run.actor_tensors(0), run.checkpoint_meta(0, 0.0))
    written = load_checkpoint(tmp_path / "disruptor")  # the victim's label and outputs stay with its agents
    assert (written.algorithm("normal"), written.algorithm("adversary")) == ("outside-mlp", "ddpg")
    assert written.outputs_actions(["agent_0"]) and not written.outputs_actions(["adversary_0"])
    import_onnx("keep-away", files, "graphs", tmp_path / "graphs", ImportSettings(onnxruntime=True))
    with pytest.raises(ValueError, match="onnxruntime"):
        disruption.run(str(tmp_path / "graphs"), [], [0], settings, tmp_path / "out")
