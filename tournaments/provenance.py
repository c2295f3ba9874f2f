"""What a reader of a tournament's results needs to know how they were made, and to make them again: the
`run.json` beside them."""

from __future__ import annotations

import os
import platform
import sys
import time
from importlib import metadata
from typing import Any

import torch

import arena
from arena.configs import load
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


def provenance(scenarios: list[str], **fields: Any) -> dict[str, Any]:
    """The command and where it ran, code and library versions, machine and configuration-set hashes, then
    `fields` (the settings, and the hashes of the checkpoints)."""
    return {
        "command": sys.argv,
        "working_directory": os.getcwd(),
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "code_version": code_version(),
        "arena_version": arena.__version__,
        "torch_version": torch.__version__,
        "python": platform.python_version(),
        "packages": package_versions(),
        "machine": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "configuration_sets": {name: load(name).sha256 for name in scenarios},
        **fields,
    }
