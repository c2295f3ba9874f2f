"""The model zoo: trained checkpoints shipped in `agents/zoo/`, each listed in `agents/zoo/manifest.csv`.

A member is a checkpoint directory holding only what the arena needs to load and document it: the actors
(`weights.safetensors`), `meta.json` and the learning curve (`curve.csv`); never the critics, optimisers or replay
of its training state. The manifest has one row per member: its scenario, algorithm (both sides), seed, MAAL rate,
episodes, world profile, purpose (`zoo`; `alpha-selection` for the runs that chose M3DDPG's alpha;
`alpha-sensitivity` for M3DDPG at the grid's other alphas), path inside the zoo, the sha256 of its weights, the
`arena train` command that reproduces it, and its wall time and machine (a member trained in a batch has the
batch's wall time). `verify` checks every row against the files and its checkpoint's `meta.json`; nothing outside
the zoo folder is ever read through a manifest path.
"""

from __future__ import annotations

import csv
import io
import os
import platform
import secrets
import shutil
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import torch

from agents.algorithms import ALGORITHMS
from agents.checkpoint import META, WEIGHTS, Checkpoint, CheckpointError, load_checkpoint, sha256_file
from arena.errors import ArenaError
from arena.files import atomic_write_bytes
from arena.scenarios import NAMES

ZOO_DIR = Path(__file__).resolve().parent / "zoo"
MANIFEST = "manifest.csv"
CURVE = "curve.csv"
SHIPPED = (WEIGHTS, META, CURVE)  # what a member directory holds
PURPOSES = ("zoo", "alpha-selection", "alpha-sensitivity")


class ZooError(ArenaError):
    """A manifest or member that does not hold together; the message names the file and what is wrong."""


@dataclass(frozen=True)
class Entry:
    """One manifest row. `alpha` is None for algorithms without MAAL."""

    env: str
    algo: str
    seed: int
    alpha: float | None
    episodes: int
    profile: str
    purpose: str
    path: str  # relative to the zoo folder, '/'-separated
    sha256: str
    command: str
    wall_time_s: float
    machine: str

    def row(self) -> dict[str, str]:
        values = asdict(self)
        return {key: "" if value is None else str(value) for key, value in values.items()}


COLUMNS = tuple(field.name for field in fields(Entry))


def _parse(row: dict[str, str], where: str) -> Entry:
    if None in row or None in row.values():  # csv.DictReader's marks of extra and missing fields
        raise ZooError(f"{where}: a row has {len(COLUMNS)} fields, {','.join(COLUMNS)}")
    try:
        entry = Entry(env=row["env"], algo=row["algo"], seed=int(row["seed"]),
                      alpha=float(row["alpha"]) if row["alpha"] else None, episodes=int(row["episodes"]),
                      profile=row["profile"], purpose=row["purpose"], path=row["path"], sha256=row["sha256"],
                      command=row["command"], wall_time_s=float(row["wall_time_s"]), machine=row["machine"])
    except (KeyError, TypeError, ValueError) as error:
        raise ZooError(f"{where}: malformed row ({error})") from None
    if entry.env not in NAMES or entry.algo not in ALGORITHMS or entry.purpose not in PURPOSES:
        raise ZooError(f"{where}: unknown scenario, algorithm or purpose in {entry.env!r}, {entry.algo!r}, "
                       f"{entry.purpose!r}")
    return entry


def read_manifest(zoo: Path = ZOO_DIR) -> list[Entry]:
    """The manifest's rows (none if there is no manifest yet); ZooError naming the file and line otherwise."""
    path = zoo / MANIFEST
    if not path.exists():
        return []
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise ZooError(f"{path}: unreadable ({error})") from None
    reader = csv.DictReader(io.StringIO(text))
    if tuple(reader.fieldnames or ()) != COLUMNS:
        raise ZooError(f"{path}: the header must be {','.join(COLUMNS)}")
    entries = [_parse(row, f"{path} line {line}") for line, row in enumerate(reader, start=2)]
    paths = [entry.path for entry in entries]
    if len(set(paths)) != len(paths):
        raise ZooError(f"{path}: a member path is listed twice")
    return entries


def write_manifest(entries: Iterable[Entry], zoo: Path = ZOO_DIR) -> None:
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=list(COLUMNS), lineterminator="\n")
    writer.writeheader()
    writer.writerows(entry.row() for entry in sorted(entries, key=lambda e: (e.purpose, e.env, e.algo, e.alpha or 0,
                                                                              e.seed)))
    atomic_write_bytes(zoo / MANIFEST, text.getvalue().encode())


def member_dir(zoo: Path, relative: str) -> Path:
    """The member folder `relative` inside `zoo`; ZooError if it would leave the zoo (absolute, '..', or a
    symlink anywhere on the way)."""
    parts = Path(relative).parts
    if not parts or Path(relative).is_absolute() or any(part in ("..", ".", "") for part in parts):
        raise ZooError(f"{zoo / MANIFEST}: member path {relative!r} must be a plain relative path inside the zoo")
    current = zoo
    for part in parts:
        current = current / part
        if current.is_symlink():
            raise ZooError(f"{zoo / MANIFEST}: member path {relative!r} goes through a symlink ({current})")
    return current


def machine() -> str:
    """The CPU (or GPU), its core count and the torch build: enough to compare wall times."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} cores, torch {torch.__version__}"


def entry_of(checkpoint: Checkpoint, relative: str, purpose: str, command: str, wall_time_s: float,
             machine_text: str) -> Entry:
    """The manifest row that describes `checkpoint` once it sits at `relative` in the zoo."""
    algo = checkpoint.algorithm("normal")
    hp = checkpoint.meta.get("hyperparameters", {})
    return Entry(env=checkpoint.spec.name, algo=algo, seed=int(checkpoint.meta["seed"]),
                 alpha=float(hp["alpha"]) if algo == "m3ddpg" else None, episodes=int(checkpoint.meta["episodes"]),
                 profile=str(checkpoint.meta["profile"]), purpose=purpose, path=relative, sha256=checkpoint.sha256,
                 command=command, wall_time_s=wall_time_s, machine=machine_text)


def add_member(run: Path, relative: str, purpose: str, command: str, zoo: Path = ZOO_DIR) -> Entry:
    """Copy a finished training run's actors, metadata and curve into the zoo at `relative` and list it.

    The copy is made in a hidden folder beside its destination and renamed into place, then the manifest is
    rewritten: a member folder exists only complete, and a manifest row only for a member that exists.
    """
    checkpoint = load_checkpoint(run)
    if checkpoint.algorithm("normal") != checkpoint.algorithm("adversary"):
        raise ZooError(f"{run}: zoo members are trained with one algorithm on both sides")
    destination = member_dir(zoo, relative)
    destination.parent.mkdir(parents=True, exist_ok=True)
    # mkdir, not tempfile.mkdtemp: mkdtemp's folder is private (0700) and keeps that mode once renamed, so a member
    # shipped from it was unreadable to other users of the checkout.
    staging = destination.parent / f".{destination.name}.{os.getpid()}.{secrets.token_hex(4)}"
    staging.mkdir()
    try:
        for name in SHIPPED:
            shutil.copy2(run / name, staging / name)
        if destination.exists():
            shutil.rmtree(destination)
        os.replace(staging, destination)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    entry = entry_of(checkpoint, relative, purpose, command, float(checkpoint.meta["wall_time_s"]), machine())
    write_manifest([*(e for e in read_manifest(zoo) if e.path != relative), entry], zoo)
    return entry


def verify(zoo: Path = ZOO_DIR) -> list[str]:
    """Every problem of the zoo, one line each naming the file; an empty list when all is well.

    Per row: the member folder is inside the zoo and holds exactly the shipped files, the checkpoint loads (which
    checks the weights against meta.json's hash), the manifest's sha256 is the weights' and every other field
    agrees with meta.json. And no member folder is missing from the manifest.
    """
    if not (zoo / MANIFEST).is_file():
        return [f"{zoo / MANIFEST}: no manifest (is {zoo} a model zoo?)"]
    try:
        entries = read_manifest(zoo)
    except ZooError as error:
        return [str(error)]
    problems = []
    for entry in entries:
        try:
            directory = member_dir(zoo, entry.path)
            present = sorted(p.name for p in directory.iterdir()) if directory.is_dir() else []
            if present != sorted(SHIPPED):
                raise ZooError(f"{directory}: holds {present or 'nothing'}, a member holds {sorted(SHIPPED)}")
            checkpoint = load_checkpoint(directory)
            if sha256_file(directory / WEIGHTS) != entry.sha256:
                raise ZooError(f"{directory / WEIGHTS}: sha256 differs from the manifest's {entry.sha256}")
            described = entry_of(checkpoint, entry.path, entry.purpose, entry.command, entry.wall_time_s,
                                 entry.machine)
            if checkpoint.algorithm("adversary") != described.algo:
                raise ZooError(f"{directory / META}: the two sides were trained with different algorithms")
            if described != entry:
                wrong = [name for name in COLUMNS if getattr(described, name) != getattr(entry, name)]
                raise ZooError(f"{directory / META}: {', '.join(wrong)} disagree with the manifest row")
        except (ZooError, CheckpointError, OSError) as error:
            problems.append(str(error))
    listed = {entry.path for entry in entries}
    for meta in sorted(zoo.rglob(META)):
        relative = meta.parent.relative_to(zoo).as_posix()
        if relative not in listed and not any(part.startswith(".") for part in Path(relative).parts):
            problems.append(f"{meta.parent}: a checkpoint in the zoo that the manifest does not list")
    return problems


def checkpoints(purposes: Sequence[str] = ("zoo",), zoo: Path = ZOO_DIR) -> list[Path]:
    """The member folders of the given purposes, in manifest order."""
    return [member_dir(zoo, entry.path) for entry in read_manifest(zoo) if entry.purpose in purposes]
