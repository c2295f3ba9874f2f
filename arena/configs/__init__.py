"""The fixed evaluation sets: 2500 start configurations per scenario, shipped as package data.

Configuration i of a scenario is exactly the world that mpe2's ``reset(seed=i)`` draws: agent positions,
landmark positions, the goal landmark and (covert communication) the key landmark. Velocities and messages
start at zero and colours follow from the goal, so these fields are the whole start state. Each set carries a
sha256 of its content, checked on every load; ``arena configs verify`` regenerates them from mpe2.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from functools import cache, cached_property
from importlib import resources
from pathlib import Path

import numpy as np

from arena.array_files import ArrayFileError, read_npz, write_npz
from arena.errors import ArenaError
from arena.scenarios import canonical_name, spec_with

SET_SIZE = 2500
FIELDS = ("agent_pos", "landmark_pos", "goal", "key", "index")
DATA = "data"
MANIFEST = "manifest.json"
FILE_LIMIT = 64 << 20  # bytes of arrays a configuration file may declare (a shipped set holds under 1 MB)
MANIFEST_LIMIT = 1 << 20


class ConfigSetError(ArenaError):
    """A configuration set file or array that is missing, malformed or does not match its hash."""


@dataclass(frozen=True, eq=False)
class ConfigSet:
    """N start configurations of one scenario as read-only numpy arrays.

    ``index`` holds each configuration's id in the full set (its mpe2 seed), so a subset keeps its identity.
    Indexing by an integer, slice or integer array gives another ConfigSet. ``sizes`` are mpe2's size parameters
    of the worlds where they differ from its defaults (the shipped sets have none).
    """

    scenario: str
    agent_pos: np.ndarray  # (N, agents, 2) float64
    landmark_pos: np.ndarray  # (N, landmarks, 2) float64
    goal: np.ndarray  # (N,) int64, -1 where the scenario has no goal
    key: np.ndarray  # (N,) int64, -1 where the scenario has no key
    index: np.ndarray  # (N,) int64
    sizes: tuple[tuple[str, int], ...] = dataclasses.field(default=(), kw_only=True)

    def __post_init__(self) -> None:
        try:
            spec = spec_with(self.scenario, dict(self.sizes))
        except ValueError as error:
            raise ConfigSetError(f"configurations: {error}") from None
        object.__setattr__(self, "scenario", spec.name)
        object.__setattr__(self, "sizes", spec.sizes)
        n = np.shape(self.index)[0] if np.ndim(self.index) == 1 else -1  # -1: no shape matches, the check says so
        shapes = {
            "agent_pos": ((n, spec.num_agents, 2), np.float64),
            "landmark_pos": ((n, spec.num_landmarks, 2), np.float64),
            "goal": ((n,), np.int64),
            "key": ((n,), np.int64),
            "index": ((n,), np.int64),
        }
        for field, (shape, dtype) in shapes.items():
            value = np.asarray(getattr(self, field))
            if value.shape != shape or value.dtype != dtype:
                raise ConfigSetError(f"{spec.name} configurations: {field} has shape {value.shape} and dtype "
                                     f"{value.dtype}, expected {shape} {np.dtype(dtype)}")
            if value.flags.writeable:
                value = value.copy()
                value.setflags(write=False)
            object.__setattr__(self, field, value)
        if not (np.isfinite(self.agent_pos).all() and np.isfinite(self.landmark_pos).all()):
            raise ConfigSetError(f"{spec.name} configurations: positions must be finite")
        for field, present in (("goal", spec.has_goal), ("key", spec.has_key)):
            values = getattr(self, field)
            ok = ((values >= 0) & (values < spec.num_landmarks)).all() if present else (values == -1).all()
            if not ok:
                expected = f"in [0, {spec.num_landmarks})" if present else "-1 (this scenario has none)"
                raise ConfigSetError(f"{spec.name} configurations: every {field} must be {expected}")

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, item: int | slice | np.ndarray | list[int]) -> ConfigSet:
        if isinstance(item, (int, np.integer)):
            item = [int(item)]
        if not isinstance(item, slice):
            item = np.asarray(item)
            if item.dtype == bool or not np.issubdtype(item.dtype, np.integer):
                raise TypeError("index a ConfigSet with an integer, a slice or an integer array")
        return ConfigSet(self.scenario, self.agent_pos[item], self.landmark_pos[item], self.goal[item], self.key[item],
                         self.index[item], sizes=self.sizes)

    def __repr__(self) -> str:
        sizes = "".join(f", {key}={value}" for key, value in self.sizes)
        return f"ConfigSet({self.scenario!r}, n={len(self)}{sizes}, sha256={self.sha256[:12]}...)"

    @cached_property
    def sha256(self) -> str:
        """Hash of the scenario name, its sizes away from mpe2's defaults, and every field's dtype, shape and
        little-endian bytes."""
        digest = hashlib.sha256(self.scenario.encode())
        if self.sizes:  # absent at the defaults, so the shipped sets' hashes stand
            digest.update(f"|sizes|{self.sizes}".encode())
        for field in FIELDS:
            value = np.ascontiguousarray(getattr(self, field))
            value = value.astype(value.dtype.newbyteorder("<"), copy=False)
            digest.update(f"|{field}|{value.dtype.str}|{value.shape}|".encode())
            digest.update(value.tobytes())
        return digest.hexdigest()

    def save(self, path: Path) -> None:
        if self.sizes:  # a file holds the arrays only, and reads back at the default sizes
            raise ConfigSetError(f"{path}: only configurations at mpe2's default sizes are saved; these have "
                                 f"{dict(self.sizes)}")
        write_npz(path, {field: getattr(self, field) for field in FIELDS}, compressed=True)


def data_dir() -> Path:
    return Path(str(resources.files("arena.configs").joinpath(DATA)))


def manifest(directory: Path | None = None) -> dict[str, dict[str, object]]:
    """The manifest of the sets in `directory` (default: the shipped ones): per scenario its file and sha256."""
    path = (directory if directory is not None else data_dir()) / MANIFEST
    try:
        if path.stat().st_size > MANIFEST_LIMIT:
            raise ConfigSetError(f"cannot read the configuration manifest {path}: larger than {MANIFEST_LIMIT} "
                                 "bytes")
        entries = json.loads(path.read_bytes().decode("utf-8"))
    except (OSError, UnicodeDecodeError, RecursionError, json.JSONDecodeError) as error:
        raise ConfigSetError(f"cannot read the configuration manifest {path}: {error}") from None
    if not isinstance(entries, dict) or not all(isinstance(entry, dict) for entry in entries.values()):
        raise ConfigSetError(f"cannot read the configuration manifest {path}: expected an object of objects")
    return entries


def read(path: Path, scenario: str) -> ConfigSet:
    """A ConfigSet from an .npz file, refusing pickled objects, forged sizes and malformed arrays; ConfigSetError
    naming the file otherwise."""
    try:
        arrays = read_npz(path, FILE_LIMIT)
    except ArrayFileError as error:
        raise ConfigSetError(f"{error}; not a readable configuration file") from None
    missing = [field for field in FIELDS if field not in arrays]
    if missing:
        raise ConfigSetError(f"{path}: missing arrays {', '.join(missing)}")
    try:
        return ConfigSet(scenario, *(arrays[field] for field in FIELDS))
    except ConfigSetError as error:
        raise ConfigSetError(f"{path}: {error}") from None


def load(name: str) -> ConfigSet:
    """The fixed 2500 configurations of a scenario (canonical name or mpe2 id), checked against its sha256."""
    return _load(canonical_name(name))


@cache
def _load(scenario: str) -> ConfigSet:
    return load_set(data_dir(), scenario)


def load_set(directory: Path, scenario: str) -> ConfigSet:
    """`scenario`'s set as the manifest in `directory` lists it: its file (a plain name in `directory`), checked
    against the manifest's sha256."""
    entries = manifest(directory)
    where = directory / MANIFEST
    entry = entries.get(scenario)
    if entry is None:
        raise ConfigSetError(f"{where}: the configuration manifest has no entry for {scenario}")
    file, expected = entry.get("file"), entry.get("sha256")
    if not isinstance(file, str) or not isinstance(expected, str):
        raise ConfigSetError(f"{where}: {scenario}'s entry needs a file name and a sha256")
    path = directory / file
    if Path(file).name != file or file in ("", ".", "..") or path.is_symlink():
        raise ConfigSetError(f"{where}: {scenario}'s file {file!r} must be a plain file name in {directory}")
    configs = read(path, scenario)
    if configs.sha256 != expected:
        raise ConfigSetError(f"{path}: content sha256 {configs.sha256} does not match the manifest's "
                             f"{expected}; the file is corrupt or was changed (run `arena configs verify`)")
    return configs


__all__ = ["SET_SIZE", "ConfigSet", "ConfigSetError", "load", "load_set", "manifest", "read"]
