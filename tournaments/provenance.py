"""A tournament's result files, written atomically (temporary file, then rename): a reader, or a run that was
killed half-way, never sees a half-written table."""

from __future__ import annotations

import json
import platform
import sys
import time
from pathlib import Path
from typing import Any

import pandas as pd
import torch

import arena
from agents.checkpoint import atomic_write_bytes
from arena.configs import load
from tournaments.caching import code_version


def write_csv(frame: pd.DataFrame, path: Path) -> None:
    atomic_write_bytes(path, frame.to_csv(index=False, lineterminator="\n").encode())


def write_json(data: dict[str, Any], path: Path) -> None:
    atomic_write_bytes(path, (json.dumps(data, indent=2, default=str) + "\n").encode())


def provenance(scenarios: list[str], **fields: Any) -> dict[str, Any]:
    """What a reader of the results needs to know how they were made (run.json)."""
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
