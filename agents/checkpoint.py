"""Checkpoints: a directory with `weights.safetensors` (the actors, all the arena needs) and `meta.json`.

Nothing is ever unpickled: safetensors holds only tensors and the metadata is JSON, so a checkpoint from a
stranger cannot run code. Loading checks the metadata against the scenario, the weights against the sha256 the
metadata records, and every tensor's name, shape, dtype and values, and fails with a message that names the
file and the mismatch.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import platform
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save
from torch import Tensor

import arena
from agents.learner import ALGORITHMS
from arena.files import atomic_write_bytes, write_json
from arena.profiles import PROFILES
from arena.scenarios import SCENARIOS, ScenarioSpec

FORMAT = "arena-checkpoint"
FORMAT_VERSION = 1
WEIGHTS = "weights.safetensors"
META = "meta.json"


class CheckpointError(ValueError):
    """A checkpoint that is missing, malformed, corrupt, or does not fit the scenario it claims."""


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
                    "act_dim": spec.act_dim} for agent, obs_dim in zip(spec.agents, spec.obs_dims, strict=True)],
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


def write_checkpoint(directory: Path, actors: dict[str, Tensor], meta: dict[str, Any]) -> None:
    """Weights first, then the metadata that carries their hash: a directory with a readable meta.json always
    has the weights it describes."""
    save_tensors(directory / WEIGHTS, actors)
    meta = {**meta, "format": FORMAT, "format_version": FORMAT_VERSION,
            "weights_sha256": sha256_file(directory / WEIGHTS)}
    write_json(meta, directory / META)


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

    @property
    def sha256(self) -> str:
        return str(self.meta["weights_sha256"])

    def algorithm(self, side: str) -> str:
        """The algorithm of the normal or adversary side ('mixed' if its agents differ)."""
        algos = {agent.algorithm for agent in self.agents if agent.role == side}
        return algos.pop() if len(algos) == 1 else "mixed"

    def layers(self, agent: str) -> list[tuple[Tensor, Tensor]]:
        return [(self.tensors[f"actor.{agent}.{layer}.weight"], self.tensors[f"actor.{agent}.{layer}.bias"])
                for layer in range(len(self.hidden) + 1)]


def _require(meta: dict[str, Any], key: str, kind: type | tuple[type, ...], where: Path) -> Any:
    if key not in meta:
        raise CheckpointError(f"{where}: meta.json has no {key!r}")
    value = meta[key]
    if not isinstance(value, kind) or (isinstance(value, bool) and kind is not bool):
        raise CheckpointError(f"{where}: meta.json field {key!r} has the wrong type ({type(value).__name__})")
    return value


def load_checkpoint(path: str | Path) -> Checkpoint:
    """Read and validate a checkpoint directory; CheckpointError naming the file and the problem otherwise."""
    directory = Path(path)
    meta_path, weights_path = directory / META, directory / WEIGHTS
    if not directory.is_dir():
        raise CheckpointError(f"{directory}: not a checkpoint directory (it does not exist or is a file)")
    if not meta_path.is_file() or not weights_path.is_file():
        raise CheckpointError(f"{directory}: a checkpoint needs {META} and {WEIGHTS}")
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise CheckpointError(f"{meta_path}: not valid JSON ({error})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CheckpointError(f"{meta_path}: not an arena checkpoint (format is not {FORMAT!r})")
    if meta.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"{meta_path}: format version {meta.get('format_version')!r}, this arena reads "
                              f"{FORMAT_VERSION}")
    scenario = _require(meta, "scenario", str, meta_path)
    if scenario not in SCENARIOS:
        raise CheckpointError(f"{meta_path}: unknown scenario {scenario!r}")
    spec = SCENARIOS[scenario]
    if _require(meta, "profile", str, meta_path) not in PROFILES:
        raise CheckpointError(f"{meta_path}: unknown profile {meta['profile']!r}")
    hidden = _require(meta, "hidden", list, meta_path)
    if not hidden or not all(isinstance(h, int) and not isinstance(h, bool) and h > 0 for h in hidden):
        raise CheckpointError(f"{meta_path}: hidden must be a list of positive integers, got {hidden!r}")
    entries = _require(meta, "agents", list, meta_path)
    agents = []
    for entry in entries:
        if not isinstance(entry, dict):
            raise CheckpointError(f"{meta_path}: every entry of 'agents' must be an object")
        try:
            agents.append(AgentInfo(str(entry["name"]), str(entry["role"]), str(entry["algorithm"]),
                                    int(entry["obs_dim"]), int(entry["act_dim"])))
        except (KeyError, TypeError, ValueError) as error:
            raise CheckpointError(f"{meta_path}: malformed agent entry {entry!r} ({error})") from None
    if [a.name for a in agents] != list(spec.agents):
        raise CheckpointError(f"{meta_path}: agents {[a.name for a in agents]} do not match {scenario}'s "
                              f"{list(spec.agents)}")
    for agent, obs_dim in zip(agents, spec.obs_dims, strict=True):
        if agent.role != spec.role(agent.name):
            raise CheckpointError(f"{meta_path}: {agent.name} has role {agent.role!r}, {scenario} says "
                                  f"{spec.role(agent.name)!r}")
        if agent.algorithm not in ALGORITHMS:
            raise CheckpointError(f"{meta_path}: {agent.name} has unknown algorithm {agent.algorithm!r}")
        if (agent.obs_dim, agent.act_dim) != (obs_dim, spec.act_dim):
            raise CheckpointError(f"{meta_path}: {agent.name} has observation/action sizes "
                                  f"{(agent.obs_dim, agent.act_dim)}, {scenario} has {(obs_dim, spec.act_dim)}")
    expected_hash = _require(meta, "weights_sha256", str, meta_path)
    actual_hash = sha256_file(weights_path)
    if actual_hash != expected_hash:
        raise CheckpointError(f"{weights_path}: sha256 {actual_hash} does not match meta.json's {expected_hash}; "
                              "the weights are corrupt or were changed")
    try:
        tensors = load_file(weights_path)
    except (SafetensorError, OSError, ValueError) as error:
        raise CheckpointError(f"{weights_path}: not a readable safetensors file ({error})") from None
    expected: dict[str, tuple[int, ...]] = {}
    for agent in agents:
        sizes = (agent.obs_dim, *hidden, agent.act_dim)
        for layer, (fan_in, fan_out) in enumerate(itertools.pairwise(sizes)):
            expected[f"actor.{agent.name}.{layer}.weight"] = (fan_in, fan_out)
            expected[f"actor.{agent.name}.{layer}.bias"] = (fan_out,)
    missing, extra = set(expected) - set(tensors), set(tensors) - set(expected)
    if missing or extra:
        problem = f"missing {sorted(missing)[:3]}" if missing else f"unexpected {sorted(extra)[:3]}"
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
