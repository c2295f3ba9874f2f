"""Local worker processes for joblib, which leave Ctrl-C to the process that started them.

A terminal's Ctrl-C reaches the whole process group. A loky worker caught between two jobs would raise
KeyboardInterrupt outside any job and print its own traceback beneath the command's one-line message. Workers
ignore SIGINT from their start instead: the parent's KeyboardInterrupt makes joblib terminate them, and what they
were writing is written atomically, so nothing half-written stays.
"""

from __future__ import annotations

import signal

from joblib import Parallel, parallel_config


def ignore_interrupts() -> None:
    """The initializer of every local worker: SIGINT is the parent's to handle."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def local_processes(n_jobs: int) -> Parallel:
    """`joblib.Parallel` on `n_jobs` local loky processes that ignore SIGINT, yielding results as they finish.
    joblib binds the backend when the Parallel is made, so the configuration need not outlive this call."""
    with parallel_config(backend="loky", initializer=ignore_interrupts):
        return Parallel(n_jobs=n_jobs, return_as="generator_unordered")
