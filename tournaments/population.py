"""Populations: the checkpoints a tournament draws its teams from, found on disk and labelled by algorithm.

A team is the normal side or the adversary side of one checkpoint; it is labelled by the algorithm its agents
were trained with (`meta.json`), so results aggregate per algorithm over seeds. A population is given as paths:
a checkpoint directory, or a folder searched recursively for checkpoints. The search skips `intermediate/`
folders (the snapshots `arena train` writes on the way) and disruptor checkpoints (`arena disrupt` outputs,
whose normal side is a frozen copy of a victim); name such a checkpoint's directory to include it. The search stays
inside the folder it is given: a symlink out of it is refused, not followed.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import torch

from agents.algorithms import ALGORITHMS
from agents.baselines import RANDOM, random_checkpoint
from agents.checkpoint import META, WEIGHTS, Checkpoint, CheckpointError, load_checkpoint
from agents.model_zoo import ZOO_DIR, ZooError
from agents.model_zoo import checkpoints as zoo_checkpoints
from agents.teams import TeamPolicy, team_policy
from arena.errors import ArenaError
from arena.files import relative_path
from arena.scenarios import NAMES

if TYPE_CHECKING:
    from agents.onnx_team import OnnxTeam

SKIPPED_FOLDERS = {"intermediate"}
ZOO = "zoo"  # the name of the shipped zoo's members as a population path
ZOO_ALPHA = "zoo-alpha"  # the name of its alpha-sensitivity members (M3DDPG at the grid's other alphas)


class PopulationError(ArenaError):
    """A population that cannot be used: a path that does not exist, or no team for a requested scenario."""


@dataclass(frozen=True)
class Member:
    """One checkpoint of a population and the name it goes by in result tables."""

    checkpoint: Checkpoint
    label: str  # the path as found, unique within the population

    @property
    def scenario(self) -> str:
        return self.checkpoint.spec.name

    @property
    def sha256(self) -> str:
        return self.checkpoint.sha256

    def algorithm(self, side: str) -> str:
        return self.checkpoint.algorithm(side)

    def team(self, side: str, dtype: torch.dtype = torch.float32,
             device: str | torch.device = "cpu") -> TeamPolicy | OnnxTeam:
        return team_policy(self.checkpoint, side, dtype, device)


def _is_checkpoint(directory: Path) -> bool:
    return (directory / META).is_file() or (directory / WEIGHTS).is_file()


def find_checkpoints(path: Path) -> list[Path]:
    """`path` itself if it is a checkpoint, else every checkpoint below it (see the module docstring); hidden
    folders (a checkpoint being written is one) are skipped, and a symlink that leads out of `path` is refused."""
    if not path.exists():
        raise PopulationError(f"population path {path} does not exist")
    if not path.is_dir():
        raise PopulationError(f"population path {path} is a file; give a checkpoint directory or a folder of them")
    if _is_checkpoint(path):
        return [path]
    root = path.resolve()
    found = []
    for folder, subfolders, files in os.walk(path):  # symlinked folders are listed, never entered
        here = Path(folder)
        for name in (*subfolders, *files):
            link = here / name
            if link.is_symlink() and not link.resolve().is_relative_to(root):
                raise PopulationError(f"population path {path}: {link} is a symlink to {link.resolve()}, outside "
                                      f"{path}; name what it points to as a population path of its own")
        subfolders[:] = [name for name in subfolders if name not in SKIPPED_FOLDERS and not name.startswith(".")]
        if META in files:
            found.append(here)
    return sorted(found)


def load_population(paths: Sequence[str | Path], scenarios: Iterable[str] = NAMES) -> list[Member]:
    """Every checkpoint under `paths`, validated (CheckpointError naming the file otherwise), without repeats
    (the same weights under the same algorithm labels); disruptor checkpoints are kept only when named
    directly. Three names stand for populations of their own: `zoo`, the shipped zoo's members; `zoo-alpha`, its
    alpha-sensitivity members (M3DDPG at the alphas not chosen); and `random`, a team of random actions for each of
    `scenarios` (`agents.baselines`); a folder of such a name needs its absolute path."""
    members: list[Member] = []
    seen: set[tuple[str, str, str, str]] = set()

    def add(checkpoint: Checkpoint, label: str) -> None:
        key = (checkpoint.spec.name, checkpoint.sha256, checkpoint.algorithm("normal"),
               checkpoint.algorithm("adversary"))
        if key not in seen:
            seen.add(key)
            members.append(Member(checkpoint, label))

    for given in paths:
        if str(given) == RANDOM:
            for scenario in scenarios:
                add(random_checkpoint(scenario), f"{RANDOM}/{scenario}")
            continue
        named = {ZOO: ("zoo",), ZOO_ALPHA: ("alpha-sensitivity",)}.get(str(given))
        for root in [Path(given)] if named is None else default_population(named):
            for directory in find_checkpoints(root):
                checkpoint = load_checkpoint(directory)
                if directory == root or "disruptor" not in checkpoint.meta:
                    add(checkpoint, member_label(directory))
    return members


def member_label(directory: Path, zoo: Path = ZOO_DIR) -> str:
    """The name a checkpoint goes by in results: `zoo/<env>/<algo>/seed-N` for a member of the shipped zoo,
    otherwise its path relative to the working folder; never an absolute path, so committed results name no
    machine's folders."""
    resolved, zoo = directory.resolve(), zoo.resolve()
    if resolved.is_relative_to(zoo):
        return f"{ZOO}/{resolved.relative_to(zoo).as_posix()}"
    return Path(relative_path(directory)).as_posix()


def label_path(label: str, zoo: Path = ZOO_DIR) -> str:
    """A label back to what `load_population` takes: `random` for "random/<scenario>", the zoo member's folder
    for "zoo/...", else the (relative) path itself."""
    head, _, rest = label.partition("/")
    if head == RANDOM:
        return RANDOM
    if head == ZOO and rest:
        return str(zoo / rest)
    return label


def default_population(purposes: Sequence[str] = ("zoo",), zoo: Path = ZOO_DIR) -> list[Path]:
    """The shipped model zoo's members of `purposes` (by default its manifest's `zoo` rows, not the
    alpha-selection or alpha-sensitivity runs), or a PopulationError that says how to get a population."""
    try:
        members = zoo_checkpoints(purposes, zoo)
    except ZooError as error:
        raise PopulationError(str(error)) from None
    if not members:
        raise PopulationError(f"the model zoo ({zoo}) holds no checkpoints yet; build it with `arena zoo train`, "
                              "or train teams with `arena train` and pass them with --population PATH (a "
                              "checkpoint or a folder of them)")
    return members


def for_scenario(members: Iterable[Member], scenario: str) -> list[Member]:
    return [member for member in members if member.scenario == scenario]


def require_teams(members: Sequence[Member], scenarios: Iterable[str]) -> dict[str, list[Member]]:
    """The population split by scenario; PopulationError if a requested scenario has no checkpoint."""
    split = {scenario: for_scenario(members, scenario) for scenario in scenarios}
    missing = [scenario for scenario, found in split.items() if not found]
    if missing:
        have = sorted({member.scenario for member in members}) or ["none"]
        raise PopulationError(f"the population has no team for {', '.join(missing)} (it has checkpoints for "
                              f"{', '.join(have)}); train one with `arena train --env {missing[0]}` or choose "
                              "--envs accordingly")
    return split


def teams(paths: Sequence[str | Path], scenarios: Iterable[str]) -> dict[str, list[Member]]:
    """The population under `paths` (the shipped zoo if there are none), split by scenario; PopulationError or
    CheckpointError naming the bad path or file."""
    scenarios = list(scenarios)
    return require_teams(load_population(paths or [ZOO], scenarios), scenarios)


def victims(victim: str, paths: Sequence[str | Path], scenarios: Sequence[str] | None = None) -> list[Member]:
    """The teams to freeze for disruption: every checkpoint of the population under `paths` whose normal team
    was trained with the algorithm `victim`, or the checkpoint(s) at the path `victim`; within `scenarios`
    (default: all, or every scenario the victim path has)."""
    if victim in ALGORITHMS:
        chosen = {name: [m for m in found if m.algorithm("normal") == victim]
                  for name, found in teams(paths, scenarios or NAMES).items()}
        missing = [name for name, found in chosen.items() if not found]
        if missing:
            raise PopulationError(f"the population has no checkpoint whose normal team is {victim} for "
                                  f"{', '.join(missing)}; choose --envs accordingly or add such checkpoints with "
                                  "--population")
        return [m for found in chosen.values() for m in found]
    if not Path(victim).exists():
        raise PopulationError(f"unknown victim {victim!r}: give an algorithm ({', '.join(ALGORITHMS)}) or a "
                              "checkpoint path")
    members = load_population([victim])
    if not members:
        raise PopulationError(f"no checkpoint found under {victim}")
    if scenarios is not None:
        members = [m for m in members if m.scenario in scenarios]
        if not members:
            raise PopulationError(f"the victim {victim} has no checkpoint for {', '.join(scenarios)}")
    return members


__all__ = ["CheckpointError", "Member", "PopulationError", "default_population", "find_checkpoints",
           "for_scenario", "label_path", "load_population", "member_label", "require_teams", "teams", "victims"]
