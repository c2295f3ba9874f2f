"""The torch device a run computes on, as a setting: its field and the check that it exists on this machine."""

from __future__ import annotations

from typing import Any

from arena.errors import SettingsError
from arena.settings import setting


def device_setting() -> Any:
    """The `device` field of a settings dataclass."""
    return setting("cpu", "cpu or cuda (cuda:N for one of several GPUs).")


def check_device(device: str) -> None:
    """ValueError, before any work, for a device torch cannot use here."""
    import torch

    try:
        kind = torch.device(device).type
    except RuntimeError:
        raise SettingsError(f"unknown device {device!r}; use cpu or cuda") from None
    if kind == "cuda" and not torch.cuda.is_available():
        raise SettingsError(f"device {device!r} was asked for but torch sees no CUDA device")


def check_compiler(device: str) -> None:
    """ValueError, before any work, when torch.compile on the CPU would find no C++ compiler to build with."""
    import os
    import shutil

    compiler = os.environ.get("CXX", "g++")  # where Inductor looks first
    if not device.startswith("cuda") and shutil.which(compiler) is None:
        raise SettingsError(f"compiling on CPU needs a C++ compiler and {compiler!r} is not on PATH; install g++ "
                         "(or set CXX), or train without --compile")


def free_memory(device: str) -> int:
    """Bytes a run could still take on `device`: free GPU memory, or the host's available memory."""
    import os

    import torch

    if torch.device(device).type == "cuda":
        return int(torch.cuda.mem_get_info(torch.device(device))[0])
    try:
        with open("/proc/meminfo") as handle:  # MemAvailable counts reclaimable caches, unlike free pages
            fields = dict(line.split(":", 1) for line in handle)
        return int(fields["MemAvailable"].split()[0]) * 1024
    except (OSError, KeyError, ValueError):
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
