"""Checkpoints: a directory with `weights.safetensors` (the actors, all the arena needs) and `meta.json`.

Nothing is ever unpickled: safetensors holds only tensors and the metadata is JSON, so a checkpoint from a
stranger cannot run code. Loading checks the metadata against the scenario, the weights against the sha256 the
metadata records, the safetensors header against the file's size before any tensor is allocated, and every
tensor's name, shape, dtype and values, and fails with a CheckpointError that names the file and the mismatch;
neither file may be a link out of the checkpoint's directory.

Teams trained elsewhere enter as imported checkpoints (`agents.onnx_import`): their agents, listed in
meta.json's `imported`, carry the user's algorithm label and say whether their networks give logits or actions.
An imported actor that is a plain MLP is stored as weights like ours; any other graph stays an ONNX model,
`onnx/<name>.onnx` in the directory (listed in `onnx_models`, no weights file), checked again on every load
(`agents.onnx_models`) and run by onnxruntime. `weights_sha256` is then the hash of those models.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import platform
import re
import secrets
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save
from torch import Tensor

import arena
from agents.algorithms import ALGORITHMS
from agents.errors import CheckpointError
from arena.errors import SettingsError
from arena.files import TEMPORARY, OutputError, atomic_write_bytes, unwritable, write_json
from arena.profiles import PROFILES
from arena.scenarios import SCENARIOS, ScenarioSpec

FORMAT = "arena-checkpoint"
FORMAT_VERSION = 1
WEIGHTS = "weights.safetensors"
META = "meta.json"
META_LIMIT = 16 << 20  # bytes; a meta.json holds a few kB
HEADER_LIMIT = 16 << 20  # bytes of a safetensors header (the actors' names, dtypes, shapes and offsets)
ITEMSIZES = {"F32": 4, "F64": 8}  # the safetensors dtypes an actor may have, and their sizes
ONNX_DIR = "onnx"  # an imported checkpoint's ONNX actors, where they are not plain MLPs
SIDES = ("normal", "adversary", "all")  # a team is one side of a checkpoint, or all its agents
OUTPUTS = ("logits", "actions")  # what an actor's network gives: logits to sample from, or the actions themselves
# how an agent acts on its logits: Box actions (Gumbel-softmax samples, the paper's) or mpe2's discrete default (a
# categorical sample, mapped to forces as mpe2 maps Discrete(5)); an imported record without "actions" is continuous
ACTIONS = ("continuous", "discrete")
# an imported team's algorithm label: shown in tables, figures and file names
LABEL = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]{0,39}")
MODEL_FILE = re.compile(rf"{ONNX_DIR}/[A-Za-z0-9_-]{{1,64}}\.onnx")


def sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def save_tensors(path: Path, tensors: dict[str, Tensor], metadata: dict[str, str] | None = None) -> None:
    atomic_write_bytes(path, save({k: v.detach().contiguous().cpu() for k, v in tensors.items()}, metadata))


def checkpoint_meta(spec: ScenarioSpec, profile: str, algorithms: Mapping[str, str], hidden: Sequence[int],
                    hyperparameters: Mapping[str, Any], origin: Mapping[str, Any], episodes: int, seed: int,
                    wall_time_s: float) -> dict[str, Any]:
    """`meta.json` of a checkpoint of `spec` (what `load_checkpoint` reads, less the format and weight hash that
    `write_checkpoint` adds): every agent's role, algorithm and sizes, the hyper-parameters, and `origin`, one
    key saying how the weights were made ({"training": settings} or {"disruptor": victim and settings})."""
    return {
        "scenario": spec.name,
        "profile": profile,
        "agents": [{"name": agent, "role": spec.role(agent), "algorithm": algorithms[agent], "obs_dim": obs_dim,
                    "act_dim": act_dim}
                   for agent, obs_dim, act_dim in zip(spec.agents, spec.obs_dims, spec.act_dims, strict=True)],
        "hidden": list(hidden),
        "hyperparameters": dict(hyperparameters),
        **origin,
        "episodes": episodes,
        "seed": seed,
        "arena_version": arena.__version__,
        "torch_version": torch.__version__,
        "machine": platform.platform(),
        "wall_time_s": round(wall_time_s, 3),
    }


def models_sha256(models: Sequence[bytes]) -> str:
    """The weight hash of a checkpoint whose actors are ONNX models, in `onnx_models` order."""
    return hashlib.sha256(b"".join(hashlib.sha256(model).digest() for model in models)).hexdigest()


def _write_pair(directory: Path, actors: dict[str, Tensor], meta: dict[str, Any],
                models: Mapping[str, bytes] | None) -> None:
    if models:
        for name, data in models.items():
            atomic_write_bytes(directory / name, data)
        digest = models_sha256([models[entry["file"]] for entry in meta["onnx_models"]])
    else:
        save_tensors(directory / WEIGHTS, actors)
        digest = sha256_file(directory / WEIGHTS)
    write_json({**meta, "format": FORMAT, "format_version": FORMAT_VERSION, "weights_sha256": digest},
               directory / META)


def write_checkpoint(directory: Path, actors: dict[str, Tensor], meta: dict[str, Any],
                     models: Mapping[str, bytes] | None = None) -> None:
    """Weights first, then the metadata that carries their hash, so a readable meta.json always has the weights it
    describes. With `models` (file name in the directory -> ONNX bytes, as meta's `onnx_models` lists them) the
    actors are those models and there is no weights file. A new checkpoint directory is made whole in a hidden
    folder beside it and renamed into place: it appears complete or not at all. (An existing one has its files
    replaced in that order.)"""
    if directory.exists():
        _write_pair(directory, actors, meta, models)
        return
    staging = directory.parent / f".{directory.name}.{secrets.token_hex(6)}{TEMPORARY}"
    try:
        staging.mkdir(parents=True)  # mode 0777 less the umask, as any new folder
    except OSError as error:
        raise unwritable(f"the checkpoint {directory}", error) from None
    try:
        _write_pair(staging, actors, meta, models)
        os.replace(staging, directory)
    except BaseException as error:
        shutil.rmtree(staging, ignore_errors=True)
        if isinstance(error, OSError):
            raise unwritable(f"the checkpoint {directory}", error) from None
        if isinstance(error, OutputError):  # named by the hidden folder's file: name the checkpoint instead
            raise OutputError(f"cannot write the checkpoint {directory}: {error.reason}", error.reason) from None
        raise


@dataclass(frozen=True)
class AgentInfo:
    name: str
    role: str
    algorithm: str
    obs_dim: int
    act_dim: int


@dataclass(frozen=True)
class Checkpoint:
    path: Path
    meta: dict[str, Any]
    spec: ScenarioSpec
    agents: tuple[AgentInfo, ...]
    hidden: tuple[int, ...]
    tensors: dict[str, Tensor]
    models: dict[str, bytes] = field(default_factory=dict)  # an imported checkpoint's ONNX actors, by file

    @property
    def sha256(self) -> str:
        """The team's identity in caches, tables and disruptors' records: its weights' hash, or, where an imported
        agent acts otherwise than by Gumbel-softmax samples of logits, a hash of that and of how each agent acts
        (the same weights acting on other actions are another team)."""
        weights = str(self.meta["weights_sha256"])
        imported = self.meta.get("imported", {})
        acting = {agent: [record["outputs"], record.get("actions", ACTIONS[0])] for agent, record in imported.items()
                  if (record["outputs"], record.get("actions", ACTIONS[0])) != (OUTPUTS[0], ACTIONS[0])}
        if not acting:
            return weights
        return hashlib.sha256(json.dumps([weights, acting], sort_keys=True).encode()).hexdigest()

    def discrete(self, agent: str) -> bool:
        """Whether `agent` acts with discrete actions (mpe2's Discrete(n) default) rather than Box ones."""
        return bool(self.meta.get("imported", {}).get(agent, {}).get("actions") == "discrete")

    @property
    def discrete_agents(self) -> list[str]:
        return [agent for agent in self.spec.agents if self.discrete(agent)]

    def output_width(self, agent: str) -> int:
        """How many outputs `agent`'s network gives: its Discrete(n)'s n logits if it acts discretely (more than
        its Box's entries where it moves and speaks), else its Box width."""
        return self.spec.output_widths(self.discrete_agents)[self.spec.agents.index(agent)]

    def output_layout(self, agents: Sequence[str], device: str | torch.device) -> tuple[int, Tensor | None]:
        """The width a team of `agents` lays its outputs out at, the scenario's action width A, or its widest
        discrete agent's Discrete(n) where that is wider, and the mask (K, 1, width) of the entries beyond each
        agent's own output (None where there are none), which the team sets to -inf so that softmax and argmax
        never weigh them."""
        width = self.spec.logit_width([agent for agent in agents if self.discrete(agent)])
        own = torch.tensor([self.output_width(agent) for agent in agents], device=device)
        padding = (torch.arange(width, device=device) >= own[:, None])[:, None]
        return width, padding if bool(padding.any()) else None

    def outputs_actions(self, agents: Sequence[str]) -> bool:
        """Whether the networks of `agents` give actions (imported models that act directly) rather than logits;
        CheckpointError for a set of agents that mixes the two."""
        imported = self.meta.get("imported", {})
        kinds = {imported.get(agent, {}).get("outputs", "logits") for agent in agents}
        if len(kinds) > 1:
            raise CheckpointError(f"{self.path}: agents {list(agents)} mix networks that give logits and actions; "
                             "take one side at a time")
        return kinds == {"actions"}

    def algorithm(self, side: str) -> str:
        """The algorithm of the normal or adversary side ('mixed' if its agents differ)."""
        algos = {agent.algorithm for agent in self.agents if agent.role == side}
        return algos.pop() if len(algos) == 1 else "mixed"

    def side_agents(self, side: str) -> list[str]:
        """The agents of the normal side, the adversary side or all, in the checkpoint's order."""
        if side not in SIDES:
            raise SettingsError(f"side must be one of {', '.join(SIDES)}, got {side!r}")
        return [a.name for a in self.agents if side == "all" or a.role == side]

    def layers(self, agent: str) -> list[tuple[Tensor, Tensor]]:
        return [(self.tensors[f"actor.{agent}.{layer}.weight"], self.tensors[f"actor.{agent}.{layer}.bias"])
                for layer in range(len(self.hidden) + 1)]


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _require(meta: dict[str, Any], key: str, kind: type | tuple[type, ...], where: Path) -> Any:
    if key not in meta:
        raise CheckpointError(f"{where}: meta.json has no {key!r}")
    value = meta[key]
    if not isinstance(value, kind) or (isinstance(value, bool) and kind is not bool):
        raise CheckpointError(f"{where}: meta.json field {key!r} has the wrong type ({type(value).__name__})")
    return value


def _inside(directory: Path, *files: Path) -> None:
    """CheckpointError if one of a checkpoint's files is a link to a file outside its directory."""
    home = directory.resolve()
    for file in files:
        if file.resolve().parent != home:
            raise CheckpointError(f"{file}: a symlink to {file.resolve()}, outside the checkpoint directory; copy "
                                  "the file into it instead")


def _read_meta(meta_path: Path) -> dict[str, Any]:
    try:
        if meta_path.stat().st_size > META_LIMIT:
            raise CheckpointError(f"{meta_path}: larger than {META_LIMIT} bytes, not a checkpoint's meta.json")
        meta = json.loads(meta_path.read_bytes().decode("utf-8"))
    except (OSError, UnicodeDecodeError, RecursionError, json.JSONDecodeError) as error:
        raise CheckpointError(f"{meta_path}: not valid JSON ({type(error).__name__}: {error})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CheckpointError(f"{meta_path}: not an arena checkpoint (format is not {FORMAT!r})")
    if not _is_int(meta.get("format_version")) or meta["format_version"] != FORMAT_VERSION:
        raise CheckpointError(f"{meta_path}: format version {meta.get('format_version')!r}, this arena reads "
                              f"{FORMAT_VERSION}")
    return meta


def _agents(entries: list[Any], meta_path: Path) -> list[AgentInfo]:
    agents = []
    for entry in entries:
        if not isinstance(entry, dict):
            raise CheckpointError(f"{meta_path}: every entry of 'agents' must be an object")
        kinds = {"name": str, "role": str, "algorithm": str, "obs_dim": int, "act_dim": int}
        wrong = [key for key, kind in kinds.items()
                 if not isinstance(entry.get(key), kind) or isinstance(entry.get(key), bool)]
        if wrong:
            raise CheckpointError(f"{meta_path}: agent entry {str(entry)[:200]} lacks or mistypes {', '.join(wrong)}")
        agents.append(AgentInfo(entry["name"], entry["role"], entry["algorithm"], entry["obs_dim"], entry["act_dim"]))
    return agents


def check_header(weights_path: Path) -> None:
    """Check a safetensors file's header against the file before anything is allocated from it: a forged header
    (sizes or offsets beyond the file, other dtypes) is refused with a CheckpointError naming the file."""
    try:
        size = weights_path.stat().st_size
        with weights_path.open("rb") as handle:
            prefix = handle.read(8)
            length = int.from_bytes(prefix, "little")
            if len(prefix) < 8 or length > min(size - 8, HEADER_LIMIT):
                raise CheckpointError(f"{weights_path}: not a readable safetensors file (it declares a "
                                      f"{length}-byte header in {size} bytes)")
            header = json.loads(handle.read(length).decode("utf-8"))
    except (OSError, UnicodeDecodeError, RecursionError, json.JSONDecodeError) as error:
        raise CheckpointError(f"{weights_path}: not a readable safetensors file (its header: "
                              f"{type(error).__name__}: {error})") from None
    if not isinstance(header, dict):
        raise CheckpointError(f"{weights_path}: not a readable safetensors file (its header is not an object)")
    body = size - 8 - length
    for name, info in header.items():
        if name == "__metadata__":
            if not isinstance(info, dict) or not all(isinstance(v, str) for v in info.values()):
                raise CheckpointError(f"{weights_path}: malformed __metadata__ in the header")
            continue
        if not isinstance(info, dict) or set(info) != {"dtype", "shape", "data_offsets"}:
            raise CheckpointError(f"{weights_path}: malformed header entry for {name!r}")
        dtype, shape, offsets = info["dtype"], info["shape"], info["data_offsets"]
        if not isinstance(dtype, str) or dtype not in ITEMSIZES:
            raise CheckpointError(f"{weights_path}: {name} has dtype {str(dtype)[:20]}, expected a float "
                                  f"({' or '.join(ITEMSIZES)})")
        if not isinstance(shape, list) or not all(_is_int(d) and d >= 0 for d in shape):
            raise CheckpointError(f"{weights_path}: {name} has a malformed shape {str(shape)[:50]}")
        if (not isinstance(offsets, list) or len(offsets) != 2 or not all(_is_int(o) for o in offsets)
                or not 0 <= offsets[0] <= offsets[1] <= body
                or offsets[1] - offsets[0] != math.prod(shape) * ITEMSIZES[dtype]):
            raise CheckpointError(f"{weights_path}: {name} declares shape {shape} at bytes {str(offsets)[:50]}, "
                                  f"which do not fit the file's {body} bytes of data")


def load_checkpoint(path: str | Path) -> Checkpoint:
    """Read and validate a checkpoint directory; CheckpointError naming the file and the problem otherwise."""
    directory = Path(path)
    meta_path, weights_path = directory / META, directory / WEIGHTS
    if not directory.is_dir():
        raise CheckpointError(f"{directory}: not a checkpoint directory (it does not exist or is a file)")
    if not meta_path.is_file():
        raise CheckpointError(f"{directory}: a checkpoint needs {META} and {WEIGHTS} (or ONNX models)")
    _inside(directory, meta_path)
    meta = _read_meta(meta_path)
    onnx_actors = "onnx_models" in meta
    if not onnx_actors:
        if not weights_path.is_file():
            raise CheckpointError(f"{directory}: a checkpoint needs {META} and {WEIGHTS}")
        _inside(directory, weights_path)
    scenario = _require(meta, "scenario", str, meta_path)
    if scenario not in SCENARIOS:
        raise CheckpointError(f"{meta_path}: unknown scenario {scenario[:50]!r}")
    spec = SCENARIOS[scenario]
    if _require(meta, "profile", str, meta_path) not in PROFILES:
        raise CheckpointError(f"{meta_path}: unknown profile {meta['profile'][:50]!r}")
    hidden = _require(meta, "hidden", list, meta_path)
    if onnx_actors and hidden:
        raise CheckpointError(f"{meta_path}: a checkpoint of ONNX models has no hidden sizes (hidden must be [])")
    if (not onnx_actors and not hidden) or not all(_is_int(h) and h > 0 for h in hidden):
        raise CheckpointError(f"{meta_path}: hidden must be a list of positive integers, got {str(hidden)[:50]}")
    for key in ("seed", "episodes"):
        if _require(meta, key, int, meta_path) < 0:
            raise CheckpointError(f"{meta_path}: {key} must be zero or positive, got {meta[key]}")
    _require(meta, "hyperparameters", dict, meta_path)
    agents = _agents(_require(meta, "agents", list, meta_path), meta_path)
    if [a.name for a in agents] != list(spec.agents):
        raise CheckpointError(f"{meta_path}: agents {[a.name[:30] for a in agents][:10]} do not match {scenario}'s "
                              f"{list(spec.agents)}")
    imported = meta.get("imported", {})
    if (not isinstance(imported, dict) or not set(imported) <= set(spec.agents)
            or not all(isinstance(record, dict) and record.get("outputs") in OUTPUTS
                       and record.get("actions", ACTIONS[0]) in ACTIONS for record in imported.values())):
        raise CheckpointError(f"{meta_path}: 'imported' must map agents of {scenario} to records whose 'outputs' is "
                              f"{' or '.join(OUTPUTS)} and whose 'actions', if given, {' or '.join(ACTIONS)}")
    for agent, record in imported.items():
        if record.get("actions") == "discrete" and record["outputs"] != "logits":
            raise CheckpointError(f"{meta_path}: {agent} acts with discrete actions, which are sampled from logits; "
                                  "its 'outputs' must be 'logits'")
    for agent, obs_dim, act_dim in zip(agents, spec.obs_dims, spec.act_dims, strict=True):
        if agent.role != spec.role(agent.name):
            raise CheckpointError(f"{meta_path}: {agent.name} has role {agent.role[:30]!r}, {scenario} says "
                                  f"{spec.role(agent.name)!r}")
        if agent.name in imported and not LABEL.fullmatch(agent.algorithm):
            raise CheckpointError(f"{meta_path}: {agent.name} has the label {agent.algorithm[:50]!r}; a label is "
                                  "1-40 letters, digits or _.+- starting with a letter or digit")
        if agent.name not in imported and agent.algorithm not in ALGORITHMS:
            raise CheckpointError(f"{meta_path}: {agent.name} has unknown algorithm {agent.algorithm[:30]!r}")
        if (agent.obs_dim, agent.act_dim) != (obs_dim, act_dim):
            raise CheckpointError(f"{meta_path}: {agent.name} has observation/action sizes "
                                  f"{(agent.obs_dim, agent.act_dim)}, {scenario} has {(obs_dim, act_dim)}")
    # a discrete agent's last layer gives the logits of its Discrete(n), a Box agent's its Box (meta's act_dim)
    outputs = spec.output_widths([agent for agent, record in imported.items() if record.get("actions") == "discrete"])
    expected_hash = _require(meta, "weights_sha256", str, meta_path)
    if onnx_actors:
        if set(imported) != set(spec.agents):
            raise CheckpointError(f"{meta_path}: every agent of a checkpoint of ONNX models must be in 'imported'")
        models = _onnx_actors(directory, meta, spec, expected_hash, outputs)
        return Checkpoint(directory, meta, spec, tuple(agents), (), {}, models)
    actual_hash = sha256_file(weights_path)
    if actual_hash != expected_hash:
        raise CheckpointError(f"{weights_path}: sha256 {actual_hash} does not match meta.json's "
                              f"{expected_hash[:64]}; the weights are corrupt or were changed")
    check_header(weights_path)
    try:
        tensors = load_file(weights_path)
    except (SafetensorError, OSError, ValueError) as error:
        raise CheckpointError(f"{weights_path}: not a readable safetensors file ({error})") from None
    expected: dict[str, tuple[int, ...]] = {}
    for agent, width in zip(agents, outputs, strict=True):
        sizes = (agent.obs_dim, *hidden, width)
        for layer, (fan_in, fan_out) in enumerate(itertools.pairwise(sizes)):
            expected[f"actor.{agent.name}.{layer}.weight"] = (fan_in, fan_out)
            expected[f"actor.{agent.name}.{layer}.bias"] = (fan_out,)
    missing, extra = set(expected) - set(tensors), set(tensors) - set(expected)
    if missing or extra:
        problem = f"missing {sorted(missing)[:3]}" if missing else f"unexpected {[n[:50] for n in sorted(extra)[:3]]}"
        raise CheckpointError(f"{weights_path}: tensors do not match meta.json ({problem})")
    for name, shape in expected.items():
        tensor = tensors[name]
        if tuple(tensor.shape) != shape:
            raise CheckpointError(f"{weights_path}: {name} has shape {tuple(tensor.shape)}, expected {shape}")
        if tensor.dtype not in (torch.float32, torch.float64):
            raise CheckpointError(f"{weights_path}: {name} has dtype {tensor.dtype}, expected a float")
        if not bool(torch.isfinite(tensor).all()):
            raise CheckpointError(f"{weights_path}: {name} contains NaN or infinity")
    return Checkpoint(directory, meta, spec, tuple(agents), tuple(hidden), tensors)


def _onnx_actors(directory: Path, meta: dict[str, Any], spec: ScenarioSpec, expected_hash: str,
                 outputs: Sequence[int]) -> dict[str, bytes]:
    """The ONNX models of an imported checkpoint, by file: every agent covered once, the files' hash that of
    meta.json, and each model checked as the actor of its agents (`agents.onnx_models.read_actor`), giving its
    `outputs` (per agent, in the scenario's order)."""
    from agents.onnx_models import LAYOUTS, MAX_BYTES, read_actor  # onnx loads only for such checkpoints

    meta_path = directory / META
    entries = _require(meta, "onnx_models", list, meta_path)
    sides = {"normal": list(spec.normal_team), "adversary": list(spec.adversary_team)}
    models, covered = {}, []
    for entry in entries:
        if (not isinstance(entry, dict) or not isinstance(entry.get("file"), str)
                or not MODEL_FILE.fullmatch(entry["file"]) or entry.get("layout") not in LAYOUTS
                or not isinstance(entry.get("agents"), list) or not entry["agents"]):
            raise CheckpointError(f"{meta_path}: malformed onnx_models entry {entry!r} (it needs file "
                                  f"{ONNX_DIR}/NAME.onnx, agents and layout {' or '.join(LAYOUTS)})")
        names = entry["agents"]
        if not set(names) <= set(spec.agents) or (entry["layout"] == "side" and names not in sides.values()):
            raise CheckpointError(f"{meta_path}: onnx_models entry {entry['file']} acts for {names}, not "
                                  f"{'a side' if entry['layout'] == 'side' else 'agents'} of {spec.name}")
        file = directory / entry["file"]
        _inside(directory, directory / ONNX_DIR)
        _inside(directory / ONNX_DIR, file)
        if not file.is_file() or file.stat().st_size > MAX_BYTES:
            raise CheckpointError(f"{file}: missing, or larger than {MAX_BYTES:,} bytes")
        models[entry["file"]] = file.read_bytes()
        covered += names
    if sorted(covered) != sorted(spec.agents):
        raise CheckpointError(f"{meta_path}: onnx_models must act for every agent of {spec.name} once, they act for "
                              f"{sorted(covered)}")
    actual_hash = models_sha256([models[entry["file"]] for entry in entries])
    if actual_hash != expected_hash:
        raise CheckpointError(f"{directory / ONNX_DIR}: sha256 {actual_hash} does not match meta.json's "
                              f"{expected_hash}; the models are corrupt or were changed")
    for entry in entries:
        dims = [spec.obs_dims[spec.agents.index(agent)] for agent in entry["agents"]]
        if entry["layout"] == "agent" and len(set(dims)) > 1:
            raise CheckpointError(f"{meta_path}: {entry['file']} is shared by agents of different observation sizes")
        actor = read_actor(directory / entry["file"], max(dims), outputs[spec.agents.index(entry["agents"][0])],
                           len(dims) if entry["layout"] == "side" else None, data=models[entry["file"]])
        if actor.layout != entry["layout"]:
            raise CheckpointError(f"{meta_path}: {entry['file']} has the {actor.layout} layout, meta.json says "
                                  f"{entry['layout']}")
    return models
