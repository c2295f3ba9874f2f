"""Locks that keep two runs from writing the same output folder, or computing the same cache entry, at once.

They are `fcntl.flock` locks on small files: the kernel releases them when their process ends, however it ends,
so a killed run never leaves a stale lock behind. A lock file is removed by its holder on release; a file left
by a killed holder is locked afresh by the next run. `output_folder` refuses at once with a message naming the
holder; `exclusive` waits (a second run computing the same cache entry waits for the first one's result).
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from arena.files import OutputError, unwritable

FOLDER_LOCK = ".arena.lock"


def _acquire(path: Path, wait: bool) -> int | None:
    """A descriptor of `path` holding its lock, or None if another holds it and `wait` is false."""
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
        except OSError as error:
            raise unwritable(f"the lock {path}", error) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            os.close(fd)
            return None
        # the previous holder removes the file on release: if it did so after we opened it, we hold the lock of a
        # file nobody else will open, so start again on the file now at `path`
        try:
            current = os.stat(path, follow_symlinks=False).st_ino
        except FileNotFoundError:
            current = None
        if current == os.fstat(fd).st_ino:
            return fd
        os.close(fd)


def _release(path: Path, fd: int) -> None:
    path.unlink(missing_ok=True)
    os.close(fd)


@contextmanager
def exclusive(path: Path) -> Iterator[None]:
    """Hold the lock of `path`, waiting while another process holds it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = _acquire(path, wait=True)
    assert fd is not None
    try:
        yield
    finally:
        _release(path, fd)


@contextmanager
def output_folder(folder: Path) -> Iterator[Path]:
    """Hold `folder` (made if missing) for one run; OutputError at once if another run holds it."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise unwritable(f"to the output folder {folder}", error) from None
    path = folder / FOLDER_LOCK
    fd = _acquire(path, wait=False)
    if fd is None:
        try:
            holder = json.loads(path.read_text())
            who = f" (pid {holder['pid']} on {holder['host']}, since {holder['since']})"
        except (OSError, ValueError, KeyError, TypeError):
            who = ""
        raise OutputError(f"{folder} is in use by another arena run{who}; wait for it to finish or choose another "
                          "output folder")
    try:
        os.ftruncate(fd, 0)
        os.write(fd, json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                                 "since": time.strftime("%Y-%m-%dT%H:%M:%S%z")}).encode())
        yield folder
    finally:
        _release(path, fd)
