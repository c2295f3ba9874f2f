"""What a reader of a tournament's results needs to know how they were made, and to make them again: the
`run.json` beside them."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path
from typing import Any

import torch

import arena
from arena.configs import load
from arena.files import relative_path
from tournaments.caching import code_version

# the libraries whose versions can change a number (the engine, the learners, the files and the scheduling)
PACKAGES = ("torch", "numpy", "pandas", "safetensors", "joblib", "distributed", "mpe2", "pettingzoo", "gymnasium")


def package_versions() -> dict[str, str]:
    versions = {}
    for package in PACKAGES:
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            versions[package] = "not installed"
    return versions


def git_state() -> dict[str, Any]:
    """The git commit of the source and whether its tree had uncommitted changes (None outside a checkout)."""
    source = Path(arena.__file__).resolve().parent.parent

    def git(*args: str) -> str | None:
        try:
            done = subprocess.run(["git", "-C", str(source), *args], capture_output=True, text=True, timeout=10,
                                  check=True)
        except (OSError, subprocess.SubprocessError):
            return None
        return done.stdout.strip()

    commit = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--untracked-files=no") if commit else None
    return {"git_commit": commit, "git_dirty": None if status is None else bool(status)}


def command() -> list[str]:
    """The command line as typed from the working folder: the program by name, absolute paths made relative."""
    words = [Path(sys.argv[0]).name, *sys.argv[1:]]
    return [relative_path(w) if os.path.isabs(w) else w for w in words]


def provenance(scenarios: list[str], **fields: Any) -> dict[str, Any]:
    """The command (relative to the working folder it ran in), code version, git commit and library versions,
    machine and configuration-set hashes, then `fields` (the settings, and the hashes of the checkpoints)."""
    return {
        "command": command(),
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "code_version": code_version(),
        **git_state(),
        "arena_version": arena.__version__,
        "torch_version": torch.__version__,
        "python": platform.python_version(),
        "packages": package_versions(),
        "machine": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "configuration_sets": {name: load(name).sha256 for name in scenarios},
        **fields,
    }
