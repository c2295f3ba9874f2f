"""Arrays on disk as data only: `.npz` archives written atomically and read without pickles, their declared sizes
checked before anything is allocated.

`numpy.load(..., allow_pickle=False)` already refuses pickled objects, but it trusts an archive's headers: a
forged `.npy` header or zip entry can declare terabytes and make numpy allocate them (or raise MemoryError).
`read_npz` first checks every member against the bytes the archive may hold at most, then reads it; whatever is
wrong with a file comes out as one `ArrayFileError` naming it.
"""

from __future__ import annotations

import io
import math
import zipfile
import zlib
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from arena.errors import ArenaError
from arena.files import atomic_write_bytes

NUMBER_KINDS = "biuf"  # bool, signed and unsigned integers, floats: everything the arena stores
HEADER_LIMIT = 10_000  # bytes of a .npy header, numpy's own default limit


class ArrayFileError(ArenaError):
    """An array file that is not a plain-data .npz archive, or declares more than it may hold."""


def write_npz(path: Path, arrays: Mapping[str, np.ndarray], compressed: bool = False) -> None:
    buffer = io.BytesIO()
    if compressed:
        np.savez_compressed(buffer, allow_pickle=False, **arrays)
    else:
        np.savez(buffer, allow_pickle=False, **arrays)
    atomic_write_bytes(path, buffer.getvalue())


def _member(archive: zipfile.ZipFile, info: zipfile.ZipInfo, where: Path) -> np.ndarray:
    """One member, its header checked against its declared size before numpy allocates the array."""
    with archive.open(info) as member:
        version = np.lib.format.read_magic(member)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(member, max_header_size=HEADER_LIMIT)
        elif version == (2, 0):
            shape, _, dtype = np.lib.format.read_array_header_2_0(member, max_header_size=HEADER_LIMIT)
        else:
            raise ArrayFileError(f"{where}: {info.filename} has .npy format version {version}, expected 1.0 or 2.0")
        if dtype.hasobject or dtype.kind not in NUMBER_KINDS or dtype.fields is not None:
            raise ArrayFileError(f"{where}: {info.filename} holds {dtype}, not plain numbers")
        declared = math.prod(shape) * dtype.itemsize
        if member.tell() + declared != info.file_size:
            raise ArrayFileError(f"{where}: {info.filename} declares {shape} {dtype} ({declared} bytes), but its "
                                 f"entry holds {info.file_size - member.tell()} bytes")
    with archive.open(info) as member:
        return np.lib.format.read_array(member, allow_pickle=False, max_header_size=HEADER_LIMIT)


def read_npz(path: Path, max_bytes: int) -> dict[str, np.ndarray]:
    """Every array of the archive at `path`, refusing pickles, non-numeric dtypes and archives that declare more
    than `max_bytes` of arrays; ArrayFileError naming the file otherwise."""
    try:
        with zipfile.ZipFile(path) as archive:
            infos = archive.infolist()
            declared = sum(info.file_size for info in infos)
            if declared > max_bytes:
                raise ArrayFileError(f"{path}: declares {declared} bytes of arrays, more than the {max_bytes} it "
                                     "may hold")
            arrays: dict[str, np.ndarray] = {}
            for info in infos:
                name = info.filename.removesuffix(".npy")
                if name == info.filename or name in arrays:
                    raise ArrayFileError(f"{path}: unexpected or repeated entry {info.filename!r}")
                arrays[name] = _member(archive, info, path)
            return arrays
    except ArrayFileError:
        raise
    # what a damaged archive raises: zip structure, inflate data, unsupported or encrypted entries, .npy headers
    except (OSError, EOFError, ValueError, zipfile.BadZipFile, zlib.error, NotImplementedError, RuntimeError,
            SyntaxError, RecursionError) as error:
        raise ArrayFileError(f"{path}: not a readable .npz archive ({type(error).__name__}: {error})") from None
