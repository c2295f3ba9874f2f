"""Content-keyed results: every finished cell or disruptor run is stored under a key of what determines it.

The store is a `joblib.Memory`. A job's key holds the checkpoints' weight hashes, the configuration set's hash,
the evaluation or training settings and the code version (a hash of every source file that can change a
number); the teams themselves are passed beside the key and excluded from hashing, so moving or renaming a
checkpoint keeps its results. joblib writes each result to a temporary file and renames it into place, so an
interrupted run (Ctrl-C, a killed process, a lost worker) leaves only finished results, and the next run
picks up from them; a cache entry that cannot be read is recomputed.

The cache holds pickles written by this tool on this machine: point `--cache` only at folders you trust
(never at one from a stranger, unlike checkpoints, which are safe to load from anywhere).
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any

from joblib import Memory

import arena

ROOT = Path(__file__).resolve().parent.parent
# the code that produces numbers: the worlds, the learners and policies, the tournaments (not the CLI or reports)
SOURCES = ("arena", "agents", "tournaments")
EXCLUDED = (Path("arena/cli"), Path("arena/display.py"))
DEFAULT_CACHE = Path("runs") / "cache"


@cache
def code_version() -> str:
    """The package version and a sha256 over the sources that determine results."""
    digest = hashlib.sha256()
    for package in SOURCES:
        for path in sorted((ROOT / package).rglob("*.py")):
            relative = path.relative_to(ROOT)
            if not any(relative.is_relative_to(excluded) for excluded in EXCLUDED):
                digest.update(str(relative).encode() + b"\0" + path.read_bytes() + b"\0")
    return f"{arena.__version__}+{digest.hexdigest()[:16]}"


def cached(function: Callable[..., Any], location: str | Path, ignore: list[str]) -> Any:
    """`function` memoised on disk in `location`, its arguments in `ignore` left out of the key."""
    return Memory(location=str(location), verbose=0).cache(function, ignore=ignore)
