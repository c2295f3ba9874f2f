"""What a reader of a tournament's results needs to know how they were made: the `run.json` beside them."""

from __future__ import annotations

import platform
import sys
import time
from typing import Any

import torch

import arena
from arena.configs import load
from tournaments.caching import code_version


def provenance(scenarios: list[str], **fields: Any) -> dict[str, Any]:
    """The command, code and library versions, machine and configuration-set hashes, then `fields`."""
    return {
        "command": sys.argv,
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "code_version": code_version(),
        "arena_version": arena.__version__,
        "torch_version": torch.__version__,
        "python": platform.python_version(),
        "machine": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "configuration_sets": {name: load(name).sha256 for name in scenarios},
        **fields,
    }
