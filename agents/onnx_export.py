"""`arena export onnx`: a checkpoint's actors as ONNX models, for use outside the arena (as opponents in another
library's training, say).

Each agent's actor becomes `<agent>.onnx`, the same network as ours: input `obs` (batch, obs_dim), Gemm layers
with ReLU between them, output `logits` (batch, act_dim; n for a discrete agent's Discrete(n)) (`actions` for an
imported team whose networks act directly), in the weights' float type. `layout.json` beside them says what goes
in and what comes out: the scenario and its mpe2 environment, the world profile, and per agent its role, algorithm,
file, observation and action sizes, its action space (mpe2's Box, or its Discrete default) and how the arena acts
on the output. The graphs are standard ONNX of opset `OPSET`, which every onnxruntime since 1.12 runs.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

from agents.checkpoint import ONNX_DIR, Checkpoint, CheckpointError, load_checkpoint
from arena.files import atomic_write_bytes, writable_directory, write_json

OPSET = 17
IR_VERSION = 8  # the IR of opset 17
LAYOUT = "layout.json"
ACTING = {
    "logits": "softmax(logits + g), g = -log(-log(U)), U ~ Uniform(0, 1) per action component: the Gumbel-softmax "
              "sample the arena acts with (softmax(logits) when evaluating deterministically)",
    "actions": "the output is the action itself",
    "discrete": "argmax(logits + g), g as above: a categorical sample of softmax(logits), the Discrete(n) "
                "action of mpe2's continuous_actions=False (argmax(logits) when evaluating deterministically)",
}


def actor_model(checkpoint: Checkpoint, agent: str) -> bytes:
    """One agent's actor as a serialised ONNX model."""
    import onnx
    from onnx import helper, numpy_helper

    info = next(a for a in checkpoint.agents if a.name == agent)
    output = "actions" if checkpoint.outputs_actions([agent]) else "logits"
    layers = checkpoint.layers(agent)
    element = helper.np_dtype_to_tensor_dtype(layers[0][0].numpy().dtype)
    nodes, initializers, current = [], [], "obs"
    for layer, (weight, bias) in enumerate(layers):
        initializers += [numpy_helper.from_array(weight.numpy(), f"layer{layer}.weight"),
                         numpy_helper.from_array(bias.numpy(), f"layer{layer}.bias")]
        last = layer == len(layers) - 1
        linear = output if last else f"layer{layer}.linear"
        nodes.append(helper.make_node("Gemm", [current, f"layer{layer}.weight", f"layer{layer}.bias"], [linear]))
        if not last:
            current = f"layer{layer}.relu"
            nodes.append(helper.make_node("Relu", [linear], [current]))
    graph = helper.make_graph(nodes, f"{checkpoint.spec.name}-{agent}", [
        helper.make_tensor_value_info("obs", element, ["batch", info.obs_dim])], [
        helper.make_tensor_value_info(output, element, ["batch", checkpoint.output_width(agent)])], initializers)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], ir_version=IR_VERSION,
                              producer_name="arena")
    onnx.checker.check_model(model, full_check=True)
    return model.SerializeToString()


def export_onnx(path: str | Path, out: str | Path) -> list[Path]:
    """Every actor of the checkpoint at `path` as `out/<agent>.onnx`, and `out/layout.json`; the files written.
    CheckpointError for a checkpoint that does not load, or whose actors are ONNX models already."""
    checkpoint = load_checkpoint(path)
    if checkpoint.models:
        raise CheckpointError(f"{checkpoint.path}: its actors are ONNX models already, in "
                              f"{checkpoint.path / ONNX_DIR}")
    out = writable_directory(Path(out))
    spec = checkpoint.spec
    written, entries = [], []
    for info in checkpoint.agents:
        data = actor_model(checkpoint, info.name)
        atomic_write_bytes(out / f"{info.name}.onnx", data)
        written.append(out / f"{info.name}.onnx")
        outputs = "actions" if checkpoint.outputs_actions([info.name]) else "logits"
        acting = "discrete" if checkpoint.discrete(info.name) else outputs
        entries.append({"name": info.name, "role": info.role, "algorithm": info.algorithm,
                        "file": f"{info.name}.onnx", "sha256": hashlib.sha256(data).hexdigest(),
                        "input": {"name": "obs", "shape": ["batch", info.obs_dim],
                                  "dtype": str(checkpoint.layers(info.name)[0][0].dtype).removeprefix("torch.")},
                        "output": {"name": outputs, "shape": ["batch", checkpoint.output_width(info.name)]},
                        "action": f"Discrete({checkpoint.output_width(info.name)})" if acting == "discrete" else
                                  f"Box(0, 1, ({info.act_dim},))", "acting": ACTING[acting]})
    layout: dict[str, Any] = {
        "format": "arena-onnx-export", "scenario": spec.name, "mpe2_env": spec.mpe2_module,
        "profile": checkpoint.meta["profile"], "checkpoint": str(checkpoint.path),
        "weights_sha256": checkpoint.meta["weights_sha256"],
        "observation": f"each agent's observation exactly as {spec.mpe2_module}'s parallel_env returns it for that "
                       "agent (and as arena.envs.to_pettingzoo does), a float vector of obs_dim entries",
        "action": "each agent's action space (its 'action'): mpe2's continuous Box(0, 1, (act_dim,)), or its "
                  "default Discrete(n) for a team trained on that (n = act_dim, or moves x messages for an agent "
                  "that moves and speaks), whose n logits are its output",
        "agents": entries,
    }
    write_json(layout, out / LAYOUT)
    return [*written, out / LAYOUT]
