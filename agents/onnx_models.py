"""ONNX actor models from outside the arena: one file read safely, checked against a scenario's sizes, and
recognised as a plain MLP where it is one.

An ONNX model is data, a protobuf graph of operators, but a hostile or broken one can still ask for more memory
than a machine has, refer to files beside it, or need operators no standard runtime has. `read_actor` refuses,
with an OnnxModelError naming the file, anything but a self-contained graph of standard operators:
- a file larger than `MAX_BYTES` (checked before it is read), or bytes that are not an ONNX model (a truncated
  file) or fail `onnx.checker` with its full check (strict shape inference over the whole graph);
- tensors stored outside the file (external data), sparse tensors, model-local functions, subgraphs, any operator
  domain besides the standard one, any operator outside `OPERATORS` (none of them makes a tensor whose size is
  not set by its inputs), and any declared tensor or dimension of more than `MAX_ELEMENTS` elements, or whose
  data does not match its declared size;
- anything but one float32 or float64 input and one output of the same type, shaped for the agents it acts
  for: (batch, obs_dim) -> (batch, act_dim) for a model of one agent (or shared by several agents of equal
  observation size), (batch, K, obs) -> (batch, K, act_dim) for a model of a side's K agents, whose
  observations are zero-padded to the side's largest.

`plain_mlp` recognises the graphs that are affine layers with ReLU between them (Gemm, or MatMul then Add), the
shape of our own actors, and returns their weights, so that such a model can become ordinary stacked torch
weights. onnx is imported here only, and only by the code that reads ONNX files.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents.errors import CheckpointError

MAX_BYTES = 64 * 2**20  # our actors are about 30 kB; the largest policy networks in common use stay far below this
MAX_ELEMENTS = 2**24  # per declared tensor or dimension: 64 MiB of float32
FLOATS = {1: "float32", 11: "float64"}  # onnx.TensorProto.FLOAT, DOUBLE
STANDARD_DOMAINS = ("", "ai.onnx")
# the standard operators of policy networks: linear algebra, activations, normalisation, elementwise arithmetic
# and the shape operations exporters emit around them; nothing that makes a tensor of a size given as data
# (ConstantOfShape, Expand, Tile, Range, Pad, Resize), no control flow, no randomness
OPERATORS = frozenset({
    "Abs", "Add", "And", "ArgMax", "ArgMin", "BatchNormalization", "Cast", "Ceil", "Clip", "Concat", "Constant",
    "Div", "Elu", "Equal", "Erf", "Exp", "Flatten", "Floor", "Gather", "Gelu", "Gemm", "Greater", "GreaterOrEqual",
    "HardSigmoid", "HardSwish", "Identity", "LayerNormalization", "LeakyRelu", "Less", "LessOrEqual", "Log",
    "LogSoftmax", "MatMul", "Max", "Mean", "Min", "Mish", "Mul", "Neg", "Not", "Or", "Pow", "PRelu", "Reciprocal",
    "ReduceMax", "ReduceMean", "ReduceMin", "ReduceSum", "Relu", "Reshape", "Round", "Selu", "Shape", "Sigmoid",
    "Sign", "Slice", "Softmax", "Softplus", "Softsign", "Split", "Sqrt", "Squeeze", "Sub", "Sum", "Tanh",
    "Transpose", "Unsqueeze", "Where", "Xor",
})
LAYOUTS = ("agent", "side")  # (batch, obs) -> (batch, act) per agent; (batch, K, obs) -> (batch, K, act) per side


class OnnxModelError(CheckpointError):
    """An ONNX file that is unreadable, unsafe to run, or does not fit the agents it is meant to act for."""


@dataclass(frozen=True)
class ActorModel:
    """A checked ONNX actor: its bytes and what running it needs."""

    source: str  # the file as given, for messages and provenance
    data: bytes
    input: str
    output: str
    dtype: str  # float32 or float64, of its input and output
    layout: str  # one of LAYOUTS
    fixed_batch: int | None  # a batch dimension fixed in the graph (only a converted MLP can then run batched)

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.data).hexdigest()


def _elements(dims: list[int], where: str, what: str) -> int:
    if any(d < 0 for d in dims):
        raise OnnxModelError(f"{where}: {what} has a negative dimension {list(dims)}")
    count = math.prod(dims)
    if count > MAX_ELEMENTS:
        raise OnnxModelError(f"{where}: {what} declares {count:,} elements, more than the limit of {MAX_ELEMENTS:,}")
    return count


def _check_tensor(tensor: object, where: str) -> None:
    """A declared tensor: in the file, of a bounded size, holding the data it declares."""
    import onnx

    assert isinstance(tensor, onnx.TensorProto)
    what = f"tensor {tensor.name or '(unnamed)'!r}"
    if tensor.data_location == onnx.TensorProto.EXTERNAL or len(tensor.external_data):
        raise OnnxModelError(f"{where}: {what} refers to external data; the arena takes self-contained models only "
                             "(export with torch.onnx.export(..., external_data=False), or re-save with "
                             "onnx.save_model(onnx.load(path), path, save_as_external_data=False))")
    count = _elements(list(tensor.dims), where, what)
    if tensor.data_type == onnx.TensorProto.STRING:
        held = len(tensor.string_data)
    elif tensor.raw_data:
        itemsize = onnx.helper.tensor_dtype_to_np_dtype(tensor.data_type).itemsize
        held, count = len(tensor.raw_data), count * itemsize
    else:
        held = sum(len(field) for field in (tensor.float_data, tensor.double_data, tensor.int32_data,
                                             tensor.int64_data, tensor.uint64_data))
        if tensor.data_type in (onnx.TensorProto.COMPLEX64, onnx.TensorProto.COMPLEX128):
            count *= 2
    if held != count:
        raise OnnxModelError(f"{where}: {what} declares shape {list(tensor.dims)} but holds data of another size "
                             "(truncated or forged)")


def _check_graph(model: object, where: str) -> None:
    import onnx

    assert isinstance(model, onnx.ModelProto)
    if len(model.functions):
        raise OnnxModelError(f"{where}: the model defines its own functions ({model.functions[0].name!r}); only "
                             "standard operators are accepted")
    for opset in model.opset_import:
        if opset.domain not in STANDARD_DOMAINS:
            raise OnnxModelError(f"{where}: operator domain {opset.domain!r} is not the standard ONNX one")
    graph = model.graph
    if len(graph.sparse_initializer):
        raise OnnxModelError(f"{where}: sparse initializers are not accepted")
    for tensor in graph.initializer:
        _check_tensor(tensor, where)
    for node in graph.node:
        if node.domain not in STANDARD_DOMAINS:
            raise OnnxModelError(f"{where}: operator {node.op_type!r} of domain {node.domain!r} is not a standard "
                                 "ONNX operator")
        if node.op_type not in OPERATORS:
            raise OnnxModelError(f"{where}: operator {node.op_type!r} is not among the operators the arena runs "
                                 f"(standard layers, activations and shape operations: {', '.join(sorted(OPERATORS))})")
        for attribute in node.attribute:
            if attribute.type in (onnx.AttributeProto.GRAPH, onnx.AttributeProto.GRAPHS):
                raise OnnxModelError(f"{where}: node {node.name or node.op_type!r} holds a subgraph")
            if attribute.type in (onnx.AttributeProto.SPARSE_TENSOR, onnx.AttributeProto.SPARSE_TENSORS):
                raise OnnxModelError(f"{where}: sparse tensors are not accepted")
            for tensor in [attribute.t] if attribute.HasField("t") else list(attribute.tensors):
                _check_tensor(tensor, where)
    for value in [*graph.input, *graph.output, *graph.value_info]:
        dims = [d.dim_value for d in value.type.tensor_type.shape.dim if d.HasField("dim_value")]
        _elements(dims, where, f"value {value.name!r}")


def _signature(value: object) -> tuple[str, list[int | None]]:
    """(element type, dims with None for a symbolic or unknown one) of a graph input or output."""
    import onnx

    assert isinstance(value, onnx.ValueInfoProto)
    tensor = value.type.tensor_type
    dims = [d.dim_value if d.HasField("dim_value") else None for d in tensor.shape.dim]
    return FLOATS.get(tensor.elem_type, onnx.helper.tensor_dtype_to_np_dtype(tensor.elem_type).name
                      if tensor.elem_type else "undefined"), dims


def read_actor(path: str | Path, obs_dim: int, act_dim: int, agents: int | None = None,
               data: bytes | None = None) -> ActorModel:
    """The ONNX file at `path` (or its bytes `data`, named by `path`) checked as an actor: of one agent of
    `obs_dim` observations (or one shared by agents of that size) when it takes (batch, obs) inputs, of a side of
    `agents` agents, observations padded to `obs_dim`, when it takes (batch, K, obs); OnnxModelError otherwise."""
    import onnx
    from google.protobuf.message import DecodeError

    where = str(path)
    if data is None:
        file = Path(path)
        if not file.is_file():
            raise OnnxModelError(f"{where}: no such ONNX file")
        if file.stat().st_size > MAX_BYTES:
            raise OnnxModelError(f"{where}: {file.stat().st_size:,} bytes, more than the limit of {MAX_BYTES:,}")
        data = file.read_bytes()
    if len(data) > MAX_BYTES:
        raise OnnxModelError(f"{where}: {len(data):,} bytes, more than the limit of {MAX_BYTES:,}")
    try:
        model = onnx.load_model_from_string(data)  # never follows external-data references
    except (DecodeError, ValueError, RuntimeError) as error:
        raise OnnxModelError(f"{where}: not a readable ONNX model, truncated or another format ({error})") from None
    if not model.graph.node:
        raise OnnxModelError(f"{where}: not an ONNX model with a graph (empty, truncated or another format)")
    _check_graph(model, where)
    try:
        onnx.checker.check_model(model, full_check=True)
    except (onnx.checker.ValidationError, onnx.shape_inference.InferenceError, ValueError, RuntimeError) as error:
        first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise OnnxModelError(f"{where}: not a valid ONNX model ({first})") from None
    initializers = {tensor.name for tensor in model.graph.initializer}
    inputs = [value for value in model.graph.input if value.name not in initializers]
    if len(inputs) != 1 or len(model.graph.output) != 1:
        raise OnnxModelError(f"{where}: an actor takes one input (observations) and gives one output, this model has "
                             f"{len(inputs)} and {len(model.graph.output)}")
    (in_type, in_dims), (out_type, out_dims) = _signature(inputs[0]), _signature(model.graph.output[0])
    if in_type not in FLOATS.values() or out_type != in_type:
        raise OnnxModelError(f"{where}: input and output must both be float32 or float64, got {in_type} and "
                             f"{out_type}")
    side = len(in_dims) == 3
    expected_in = [None, agents, obs_dim] if side else [None, obs_dim]
    expected_out = [None, agents, act_dim] if side else [None, act_dim]
    if side and agents is None:
        raise OnnxModelError(f"{where}: takes (batch, agents, obs) inputs; give such a model for a whole side")

    def fits(dims: list[int | None], expected: list[int | None]) -> bool:
        return len(dims) == len(expected) and all(e is None or d == e for d, e in zip(dims, expected, strict=True))

    def shown(dims: list[int | None]) -> str:
        return "(" + ", ".join("batch" if d is None else str(d) for d in dims) + ")"

    if not fits(in_dims, expected_in) or not fits(out_dims, expected_out):
        raise OnnxModelError(f"{where}: maps {shown(in_dims)} to {shown(out_dims)}, the agents need "
                             f"{shown(expected_in)} to {shown(expected_out)}")
    batch = [dims[0] for dims in (in_dims, out_dims) if dims[0] is not None]
    return ActorModel(where, data, inputs[0].name, model.graph.output[0].name, in_type,
                      "side" if side else "agent", batch[0] if batch else None)


def plain_mlp(actor: ActorModel) -> list[tuple[np.ndarray, np.ndarray]] | None:
    """The layers (weight (in, out), bias (out,)) of an actor whose graph is affine layers with ReLU between
    them and a linear output, exactly as our own actors are; None for any other graph."""
    import onnx
    from onnx import numpy_helper

    if actor.layout != "agent":
        return None
    graph = onnx.load_model_from_string(actor.data).graph
    constants = {tensor.name: numpy_helper.to_array(tensor) for tensor in graph.initializer}
    nodes = []
    for node in graph.node:
        if node.op_type == "Constant" and [a.name for a in node.attribute] == ["value"]:
            constants[node.output[0]] = numpy_helper.to_array(node.attribute[0].t)
        else:
            nodes.append(node)

    def attributes(node: onnx.NodeProto) -> dict[str, object]:
        return {a.name: onnx.helper.get_attribute_value(a) for a in node.attribute}

    layers: list[tuple[np.ndarray, np.ndarray]] = []
    current, linear_next, i = actor.input, True, 0
    while i < len(nodes):
        node, i = nodes[i], i + 1
        if not node.input or node.input[0] != current or len(node.output) != 1:
            return None
        if node.op_type == "Identity":
            current = node.output[0]
            continue
        if not linear_next:
            if node.op_type != "Relu":
                return None
            current, linear_next = node.output[0], True
            continue
        if node.op_type == "Gemm" and all(name in constants for name in node.input[1:]):
            options = attributes(node)
            if options.get("transA", 0):
                return None
            weight = constants[node.input[1]]
            weight = weight.T if options.get("transB", 0) else weight
            weight = weight * options.get("alpha", 1.0) if options.get("alpha", 1.0) != 1.0 else weight
            bias = constants[node.input[2]] if len(node.input) > 2 and node.input[2] else np.zeros(1, weight.dtype)
            bias = bias * options.get("beta", 1.0) if options.get("beta", 1.0) != 1.0 else bias
            output = node.output[0]
        elif node.op_type == "MatMul" and node.input[1] in constants and i < len(nodes):
            add, i = nodes[i], i + 1
            operands = [name for name in add.input if name != node.output[0]]
            if add.op_type != "Add" or len(add.input) != 2 or len(operands) != 1 or operands[0] not in constants:
                return None
            weight, bias, output = constants[node.input[1]], constants[operands[0]], add.output[0]
        else:
            return None
        if weight.ndim != 2 or bias.size not in (1, weight.shape[1]) or bias.ndim > 2:
            return None
        layers.append((weight.copy(), np.broadcast_to(bias.reshape(-1), (weight.shape[1],)).copy()))
        current, linear_next = output, False
    if linear_next or not layers or current != actor.output:
        return None
    return layers
