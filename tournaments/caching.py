"""Content-keyed results: every finished cell or disruptor run is stored under a key of what determines it.

A job's key holds the checkpoints' weight hashes, the configuration set's hash, the evaluation or training
settings and the code version (a hash of every source file that can change a number); the teams themselves are
passed beside the key and left out of it, so moving or renaming a checkpoint keeps its results. An entry is
`<cache>/<function>/<first two hex digits>/<sha256 of the key>.npz`.

Entries are data, never code, because a cache on a shared file system is writable by others: one `.npz` archive
of numpy arrays and a JSON document (the key itself and every value that is not an array), read with
`arena.array_files.read_npz` (no pickles, declared sizes checked first). An entry whose key is not the one asked
for, or that cannot be read, is rejected: the job is computed again and the entry replaced. Each entry is written
to a temporary file and renamed into place, under a lock of its own (`arena.locks.exclusive`): an interrupted run
leaves only finished entries, and two runs that need the same entry at once compute it once, the second waiting
for the first's result.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

import arena
from arena.array_files import NUMBER_KINDS, ArrayFileError, read_npz, write_npz
from arena.errors import ArenaError
from arena.files import TEMPORARY
from arena.locks import exclusive

ROOT = Path(__file__).resolve().parent.parent
# the code that produces numbers: the worlds, the learners and policies, the tournaments (not the CLI or reports)
SOURCES = ("arena", "agents", "tournaments")
EXCLUDED = (Path("arena/cli"), Path("arena/display.py"))
DEFAULT_CACHE = Path("runs") / "cache"
DOCUMENT = "document"  # the archive member holding the JSON document
ARRAY = "__array__"  # in the document, {ARRAY: name} stands for the archive's array `name`
ENTRY_LIMIT = 256 << 20  # bytes of arrays one entry may declare (a disruptor run holds well under 1 MB)


class CacheError(ArenaError):
    """A cache entry that cannot be used: not a data-only archive, damaged, or stored under another key."""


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


def encode(value: Any, arrays: dict[str, np.ndarray]) -> Any:
    """`value` as JSON, its numpy arrays moved into `arrays`; TypeError for anything else that JSON lacks."""
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in NUMBER_KINDS:
            raise TypeError(f"cannot store an array of {value.dtype} in the cache (numbers only)")
        name = f"a{len(arrays)}"
        arrays[name] = value
        return {ARRAY: name}
    if isinstance(value, dict):
        if not all(isinstance(key, str) for key in value) or ARRAY in value:
            raise TypeError(f"cannot store a dict with keys {sorted(map(str, value))[:3]}")
        return {key: encode(item, arrays) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [encode(item, arrays) for item in value]
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f"cannot store a {type(value).__name__} in the cache (arrays and JSON values only)")


def decode(value: Any, arrays: dict[str, np.ndarray]) -> Any:
    if isinstance(value, dict):
        if set(value) == {ARRAY}:
            return arrays[value[ARRAY]]
        return {key: decode(item, arrays) for key, item in value.items()}
    if isinstance(value, list):
        return [decode(item, arrays) for item in value]
    return value


def canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=True)


@dataclass(frozen=True)
class CachedFunction:
    """`function` memoised in `location`: its keyword arguments but `ignore` are the key. Picklable (the function
    goes by reference), so workers compute and store entries themselves."""

    function: Callable[..., Any]
    location: Path
    ignore: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        return f"{self.function.__module__}.{self.function.__qualname__}"

    def key(self, kwargs: dict[str, Any]) -> dict[str, Any]:
        arguments = {name: value for name, value in kwargs.items() if name not in self.ignore}
        key = {"function": self.name, "arguments": arguments}
        arrays: dict[str, np.ndarray] = {}
        encode(key, arrays)
        if arrays:
            raise TypeError(f"{self.name}: a cache key holds JSON values only, not arrays")
        return json.loads(canonical(key))  # as it will read back: tuples become lists

    def path(self, kwargs: dict[str, Any]) -> Path:
        digest = hashlib.sha256(canonical(self.key(kwargs)).encode()).hexdigest()
        return self.location / self.name / digest[:2] / f"{digest}.npz"

    def contains(self, kwargs: dict[str, Any]) -> bool:
        return self.path(kwargs).is_file()

    def load(self, kwargs: dict[str, Any]) -> Any:
        """The stored result; CacheError naming the entry if it is missing, damaged or holds another key."""
        path = self.path(kwargs)
        if path.is_symlink():
            raise CacheError(f"{path}: a symlink, not an entry this cache wrote")
        if not path.is_file():
            raise CacheError(f"{path}: no such entry")
        try:
            arrays = read_npz(path, ENTRY_LIMIT)
        except ArrayFileError as error:
            raise CacheError(str(error)) from None
        document = arrays.pop(DOCUMENT, None)
        try:
            if document is None or document.dtype != np.uint8 or document.ndim != 1:
                raise ValueError("no JSON document")
            stored = json.loads(document.tobytes().decode("utf-8"))
            if not isinstance(stored, dict) or stored.get("key") != self.key(kwargs):
                raise ValueError("it was stored under another key")
            return decode(stored["result"], arrays)
        except (ValueError, KeyError, TypeError, RecursionError) as error:
            raise CacheError(f"{path}: not an entry of this job ({error})") from None

    def store(self, kwargs: dict[str, Any], result: Any) -> Any:
        """Write the entry of `result`; returns the result as a later `load` gives it back."""
        arrays: dict[str, np.ndarray] = {}
        document = {"key": self.key(kwargs), "result": encode(result, arrays)}
        text = canonical(document).encode()
        write_npz(self.path(kwargs), {**arrays, DOCUMENT: np.frombuffer(text, dtype=np.uint8)})
        return decode(json.loads(text)["result"], arrays)

    def compute(self, kwargs: dict[str, Any], overwrite: bool = False) -> tuple[Any, bool]:
        """In a worker: (the result, True) computed and stored, or (the result, False) if, without `overwrite`,
        another run stored it while this one waited for the entry's lock."""
        path = self.path(kwargs)
        with exclusive(path.with_suffix(".lock")):
            for stale in path.parent.glob(f".{path.name}.*{TEMPORARY}"):  # left by a run killed while writing it
                stale.unlink(missing_ok=True)
            if not overwrite and path.is_file():
                try:
                    return self.load(kwargs), False
                except CacheError:
                    pass  # damaged: computed again below, and replaced
            return self.store(kwargs, self.function(**kwargs)), True


def cached(function: Callable[..., Any], location: str | Path, ignore: list[str]) -> CachedFunction:
    """`function` memoised on disk in `location`, its arguments in `ignore` left out of the key."""
    return CachedFunction(function, Path(location), tuple(ignore))
