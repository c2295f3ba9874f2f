"""Fuzzed loaders: valid checkpoints and configuration-set files, mutated by Hypothesis (the safetensors header and
body, meta.json's fields, types and values, the manifest, the .npz arrays, raw bytes and text encodings), either
load as a valid object or raise the project's own error naming the file. Never another exception, never a hang,
never an allocation sized by a forged header."""

from __future__ import annotations

import copy
import hashlib
import io
import json
import resource
import struct
import tempfile
import time
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from safetensors.torch import save

from agents.checkpoint import FORMAT, FORMAT_VERSION, CheckpointError, checkpoint_meta, load_checkpoint
from agents.teams import TeamPolicy
from arena.configs import FIELDS, ConfigSet, ConfigSetError, load, load_set, read
from arena.scenarios import get

FUZZ = settings(max_examples=400, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
SLOWEST_S = 5.0  # no single load may take longer: a hang, not a slow machine
GROWTH_LIMIT_KB = 300 * 1024  # peak memory the whole fuzz may add: no forged size gets allocated

SCENARIO = "keep-away"
SPEC = get(SCENARIO)
HIDDEN = (3,)


def tiny_tensors() -> dict[str, torch.Tensor]:
    generator = torch.Generator().manual_seed(0)
    tensors = {}
    for agent, obs_dim in zip(SPEC.agents, SPEC.obs_dims, strict=True):
        for layer, (fan_in, fan_out) in enumerate([(obs_dim, HIDDEN[0]), (HIDDEN[0], SPEC.act_dim)]):
            tensors[f"actor.{agent}.{layer}.weight"] = torch.randn(fan_in, fan_out, generator=generator)
            tensors[f"actor.{agent}.{layer}.bias"] = torch.randn(fan_out, generator=generator)
    return tensors


WEIGHTS = save(tiny_tensors())
META = {**checkpoint_meta(SPEC, "mpe2", dict.fromkeys(SPEC.agents, "maddpg"), HIDDEN, {"alpha": 0.01},
                          {"training": {"episodes": 10}}, 10, 0, 1.0),
        "format": FORMAT, "format_version": FORMAT_VERSION, "weights_sha256": hashlib.sha256(WEIGHTS).hexdigest()}

json_leaves = (st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8)
               | st.sampled_from([0, -1, 1, 2**31, 2**63, -(2**63), 10**30, 1e308, "F32", "", "\x00", "é\ud7ff"]))
json_values = st.recursive(json_leaves, lambda inner: st.lists(inner, max_size=3)
                           | st.dictionaries(st.text(max_size=6), inner, max_size=3), max_leaves=8)
ENCODINGS = ["utf-8-sig", "utf-16", "utf-32", "latin-1", "cp1252"]


def json_paths(value, prefix=()):
    """Every path to a value inside a JSON document, the document itself first."""
    yield prefix
    children = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    for key, child in children:
        yield from json_paths(child, (*prefix, key))


@st.composite
def mutated_json(draw, document):
    """`document` with one to three edits: a value replaced (any JSON value, including other types), a key or
    item removed, or a key added."""
    document = copy.deepcopy(document)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(list(json_paths(document))))
        if not path:
            document = draw(json_values)
            break
        parent = document
        for key in path[:-1]:
            parent = parent[key]
        action = draw(st.sampled_from(["replace", "replace", "delete", "add"]))
        if action == "replace":
            parent[path[-1]] = draw(json_values)
        elif action == "delete":
            del parent[path[-1]]
        elif isinstance(parent, dict):
            parent[draw(st.text(max_size=6))] = draw(json_values)
        else:
            parent.insert(draw(st.integers(0, len(parent))), draw(json_values))
    return document


@st.composite
def encoded(draw, document):
    """A JSON document as bytes: mostly UTF-8 (so the fields get checked), else in another text encoding, and
    now and then with its bytes damaged."""
    text = json.dumps(document, ensure_ascii=draw(st.booleans()))
    data = text.encode(draw(st.sampled_from(["utf-8"] * len(ENCODINGS) + ENCODINGS)), errors="replace")
    if draw(st.sampled_from([False, False, False, True])):
        data = draw(mutated_bytes(data))
    return data


@st.composite
def mutated_bytes(draw, data: bytes):
    """`data` with bytes overwritten, inserted, removed, or cut off."""
    data = bytearray(data)
    for _ in range(draw(st.integers(1, 3))):
        at = draw(st.integers(0, len(data)))
        action = draw(st.sampled_from(["overwrite", "insert", "delete", "truncate"]))
        chunk = draw(st.binary(min_size=1, max_size=8))
        if action == "overwrite":
            data[at:at + len(chunk)] = chunk
        elif action == "insert":
            data[at:at] = chunk
        elif action == "delete":
            del data[at:at + len(chunk)]
        else:
            del data[at:]
    return bytes(data)


def split_safetensors(data: bytes) -> tuple[dict, bytes]:
    length = struct.unpack("<Q", data[:8])[0]
    return json.loads(data[8:8 + length]), data[8 + length:]


@st.composite
def mutated_weights(draw):
    """The weights file with its header edited (dtypes, shapes, offsets, entries, declared length), its body
    edited (values such as NaN, lengths), or its raw bytes changed."""
    header, body = split_safetensors(WEIGHTS)
    part = draw(st.sampled_from(["header", "header", "body", "bytes", "length"]))
    if part == "bytes":
        return draw(mutated_bytes(WEIGHTS))
    length = None
    if part == "header":
        name = draw(st.sampled_from(sorted(header)))
        field = draw(st.sampled_from(["dtype", "shape", "data_offsets", "entry"]))
        if field == "dtype":
            header[name]["dtype"] = draw(st.sampled_from(["F16", "BF16", "F64", "I64", "U8", "BOOL", "F8_E4M3"])
                                         | json_values)
        elif field == "shape":
            header[name]["shape"] = draw(st.lists(st.integers(-1, 2**62), max_size=4) | json_values)
        elif field == "data_offsets":
            header[name]["data_offsets"] = draw(st.lists(st.integers(-1, 2**64), min_size=2, max_size=2)
                                                | json_values)
        else:
            header = draw(mutated_json(header))
    elif part == "body":
        body = draw(mutated_bytes(body) | st.sampled_from([body.replace(body[:4], b"\x00\x00\xc0\x7f"),
                                                           body + b"\x00" * 8, body[:-4]]))
    else:
        length = draw(st.integers(0, 2**64 - 1))
    text = json.dumps(header).encode()
    return struct.pack("<Q", len(text) if length is None else length) + text + body


def outcome(message: str, where: Path) -> str:
    """A refusal's kind for Hypothesis' statistics (`--hypothesis-show-statistics`): which check refused."""
    words = message.replace(str(where), "").split()
    return " ".join(word for word in words[:4] if not any(c.isdigit() for c in word))


def loaded_or_refused(load: Callable[[], Any], error: type[Exception], where: Path) -> Any:
    """What `load()` returns, or None once its refusal is checked: the project's `error`, one line, naming
    `where`."""
    try:
        value = load()
    except error as refused:
        message = str(refused)
        assert str(where) in message and "\n" not in message, message
        event(outcome(message, where))
        return None
    event("loads")
    return value


def check_checkpoint(directory: Path) -> None:
    """The property: a valid checkpoint, or a one-line CheckpointError naming the file; quickly."""
    started = time.perf_counter()
    checkpoint = loaded_or_refused(lambda: load_checkpoint(directory), CheckpointError, directory)
    if checkpoint is not None:
        for agent in checkpoint.agents:
            for weight, bias in checkpoint.layers(agent.name):
                assert torch.isfinite(weight).all() and torch.isfinite(bias).all()
        assert isinstance(checkpoint.meta["seed"], int) and isinstance(checkpoint.meta["hyperparameters"], dict)
        team = TeamPolicy(checkpoint, "all")
        obs = {a.name: torch.zeros(2, a.obs_dim) for a in checkpoint.agents}
        assert team.logits(obs).shape == (len(checkpoint.agents), 2, SPEC.act_dim)
    assert time.perf_counter() - started < SLOWEST_S


def write_checkpoint_files(directory: Path, meta: bytes, weights: bytes) -> None:
    directory.mkdir(exist_ok=True)
    (directory / "meta.json").write_bytes(meta)
    (directory / "weights.safetensors").write_bytes(weights)


def signed(meta: dict, weights: bytes) -> bytes:
    """meta.json vouching for `weights`: a forger can always make the hash match."""
    return json.dumps({**meta, "weights_sha256": hashlib.sha256(weights).hexdigest()}).encode()


@pytest.fixture(scope="module")
def memory():
    """Peak memory of the whole fuzz, checked once it is done."""
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    yield
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < GROWTH_LIMIT_KB


@pytest.fixture(scope="module")
def scratch():
    with tempfile.TemporaryDirectory() as folder:
        yield Path(folder)


def test_the_unmutated_files_load(scratch) -> None:
    write_checkpoint_files(scratch / "valid", json.dumps(META).encode(), WEIGHTS)
    assert load_checkpoint(scratch / "valid").sha256 == META["weights_sha256"]
    path = scratch / "valid.npz"
    path.write_bytes(CONFIG_FILE)
    assert read(path, SCENARIO).sha256 == CONFIGS.sha256


@FUZZ
@given(st.data())
def test_mutated_meta_json(memory, scratch, data) -> None:
    meta = data.draw(mutated_json(META))
    write_checkpoint_files(scratch / "meta", data.draw(encoded(meta)), WEIGHTS)
    check_checkpoint(scratch / "meta")


@FUZZ
@given(st.data())
def test_mutated_weights(memory, scratch, data) -> None:
    weights = data.draw(mutated_weights())
    vouched = data.draw(st.sampled_from([True] * 9 + [False]))  # a stale hash now and then
    meta = signed(META, weights) if vouched else json.dumps(META).encode()
    write_checkpoint_files(scratch / "weights", meta, weights)
    check_checkpoint(scratch / "weights")


@FUZZ
@given(st.data())
def test_mutated_meta_and_weights_together(memory, scratch, data) -> None:
    weights = data.draw(mutated_weights())
    meta = data.draw(mutated_json(json.loads(signed(META, weights))))
    write_checkpoint_files(scratch / "both", data.draw(encoded(meta)), weights)
    check_checkpoint(scratch / "both")


# ---- configuration-set files ---------------------------------------------------------------------------------

CONFIGS = load(SCENARIO)[:6]
ARRAYS = {field: np.asarray(getattr(CONFIGS, field)) for field in FIELDS}


def npz_bytes(arrays: dict[str, np.ndarray], compressed: bool) -> bytes:
    buffer = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buffer, **arrays)  # pickles object arrays, as a forger may
    return buffer.getvalue()


CONFIG_FILE = npz_bytes(ARRAYS, compressed=True)
dtypes = st.sampled_from([np.float64, np.float32, np.int64, np.int32, np.uint8, np.bool_, np.complex64, ">f8",
                          "<U2", "datetime64[s]"])


@st.composite
def forged_member(draw, name: str) -> tuple[str, bytes]:
    """An .npy entry whose header declares any shape and dtype, followed by too little (or too much) data."""
    header = {"descr": draw(st.sampled_from(["<f8", "<i8", "|O", "<f4", "|b1", "<U3"])), "fortran_order":
              draw(st.booleans()), "shape": tuple(draw(st.lists(st.integers(0, 2**40), max_size=3)))}
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, header)
    return f"{name}.npy", buffer.getvalue() + draw(st.binary(max_size=64))


@st.composite
def mutated_config_file(draw) -> bytes:
    arrays = dict(ARRAYS)
    kind = draw(st.sampled_from(["array", "values", "drop", "extra", "forged", "bytes", "object"]))
    if kind == "bytes":
        return draw(mutated_bytes(CONFIG_FILE))
    field = draw(st.sampled_from(FIELDS))
    if kind == "array":
        arrays[field] = draw(hnp.arrays(dtypes, hnp.array_shapes(min_dims=0, max_dims=4, max_side=7)))
    elif kind == "values":
        values = arrays[field].copy()
        flat = values.reshape(-1)
        index = draw(st.integers(0, flat.size - 1))
        odd = [np.nan, np.inf, -np.inf, 1e300] if values.dtype.kind == "f" else [-1, -(2**62), 3, 2**40]
        flat[index] = draw(st.sampled_from(odd))
        arrays[field] = values
    elif kind == "drop":
        del arrays[field]
    elif kind == "extra":
        arrays[draw(st.text("abcxyz_", min_size=1, max_size=5))] = np.zeros(draw(st.integers(0, 4)))
    elif kind == "object":
        arrays[field] = np.array([{"not": "data"}, None], dtype=object)
    if kind != "forged":
        return npz_bytes(arrays, draw(st.booleans()))
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", draw(st.sampled_from([zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED]))) as archive:
        for name, array in arrays.items():
            if name == field:
                continue  # replaced by the forged entry
            member = io.BytesIO()
            np.lib.format.write_array(member, array)
            archive.writestr(f"{name}.npy", member.getvalue())
        archive.writestr(*draw(forged_member(field)))
    return buffer.getvalue()


def check_configs(load_it, path: Path) -> None:
    started = time.perf_counter()
    configs = loaded_or_refused(load_it, ConfigSetError, path)
    if configs is not None:
        assert isinstance(configs, ConfigSet) and configs.scenario == SCENARIO
        assert np.isfinite(configs.agent_pos).all() and configs.agent_pos.shape == (len(configs), SPEC.num_agents, 2)
        assert (configs.goal >= 0).all() and (configs.goal < SPEC.num_landmarks).all()
    assert time.perf_counter() - started < SLOWEST_S


@FUZZ
@given(mutated_config_file())
def test_mutated_configuration_files(memory, scratch, content) -> None:
    path = scratch / "configs.npz"
    path.write_bytes(content)
    check_configs(lambda: read(path, SCENARIO), path)


MANIFEST = {SCENARIO: {"file": "keep-away.npz", "count": len(CONFIGS), "sha256": CONFIGS.sha256, "generator": "x"}}


@FUZZ
@given(st.data())
def test_mutated_configuration_manifests(memory, scratch, data) -> None:
    folder = scratch / "set"
    folder.mkdir(exist_ok=True)
    content = data.draw(st.just(CONFIG_FILE) | mutated_config_file())
    (folder / "keep-away.npz").write_bytes(content)
    (folder / "manifest.json").write_bytes(data.draw(encoded(data.draw(mutated_json(MANIFEST)))))
    check_configs(lambda: load_set(folder, SCENARIO), folder)
