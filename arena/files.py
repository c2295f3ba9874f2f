"""Every file the arena writes goes through here: atomically (a temporary file beside the target, then a rename),
so a reader, or a run killed half-way, never sees a half-written checkpoint, table or figure.

It is the bottom layer's module so that agents, tournaments and results share one implementation; it imports
nothing heavy (a CSV table is anything with pandas' `to_csv`).
"""

from __future__ import annotations

import csv
import io
import json
import os
import secrets
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from arena.errors import ArenaError

if TYPE_CHECKING:
    import pandas as pd


TEMPORARY = ".partial"  # the suffix of a file being written; never a finished result


class OutputError(ArenaError):
    """An output folder or file that cannot be used: it is a file, or it cannot be written (`reason`: why)."""

    def __init__(self, message: str, reason: str = "") -> None:
        super().__init__(message)
        self.reason = reason or message


def unwritable(what: str, error: OSError) -> OutputError:
    reason = error.strerror or str(error)
    return OutputError(f"cannot write {what}: {reason}", reason)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write to a temporary file beside `path`, then rename: readers never see a half-written file, and a write
    that fails (a full disk, no permission) leaves what was there before. The failure is an OutputError naming
    the file."""
    tmp = path.parent / f".{path.name}.{secrets.token_hex(6)}{TEMPORARY}"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        # created like any new file (mode 0666 less the umask), so others can read a shared cache or results
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    except OSError as error:
        raise unwritable(str(path), error) from None
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
        os.replace(tmp, path)
    except BaseException as error:
        tmp.unlink(missing_ok=True)
        if isinstance(error, OSError):
            raise unwritable(str(path), error) from None
        raise


def write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def write_json(data: Any, path: Path) -> None:
    """Indented JSON with a final newline; values JSON does not know (paths) are written as strings."""
    write_text(path, json.dumps(data, indent=2, default=str) + "\n")


def write_csv(frame: pd.DataFrame, path: Path) -> None:
    """A data frame without its index, lines ending in \\n on every platform."""
    write_text(path, frame.to_csv(index=False, lineterminator="\n"))


def write_parquet(frame: pd.DataFrame, path: Path) -> None:
    """A data frame as Parquet (pyarrow), without its index: a tenth of the CSV's size, read back in a fraction
    of its time, with its column types."""
    buffer = io.BytesIO()
    frame.to_parquet(buffer, index=False, engine="pyarrow")
    atomic_write_bytes(path, buffer.getvalue())


def relative_path(path: str | Path, start: str | Path = ".") -> str:
    """`path` relative to `start` (the working folder): what run files and labels record, so that committed
    results name no machine's folders."""
    return os.path.relpath(Path(path).absolute(), Path(start).absolute())


def write_rows(rows: Sequence[Mapping[str, object]], path: Path) -> None:
    """Rows of equal keys as CSV, the first row's keys as the header (no pandas needed)."""
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    write_text(path, text.getvalue())


def check_directory(path: Path) -> None:
    """Refuse an output folder that is a file before any work starts; the folder itself is made at the end."""
    if path.exists() and not path.is_dir():
        raise OutputError(f"output folder {path} is a file, not a directory")


def writable_directory(path: Path) -> Path:
    """`path` made as a directory we can write to, or an OutputError that says why not."""
    check_directory(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".arena-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as error:
        raise OutputError(f"cannot write to the output folder {path}: {error.strerror or error}") from None
    return path
