"""Running independent jobs (cross-play cells, disruptor runs) through joblib, on local processes or a dask cluster.

Jobs are calls of a cached function (see `tournaments.caching`). Those already in the cache are loaded in the
calling process and never shipped; an entry the cache rejects is computed again. The rest run through
`joblib.Parallel`, with the loky backend (local processes, `jobs` of them, each with its share of the cores) or
joblib's dask backend on the `distributed.Client` of `scheduler` (e.g. ``tcp://host:8786``). Workers store each
result in the cache as soon as it is finished, so on a cluster the cache folder must be on a file system every
worker sees; a job lost with its worker is run again by dask on another.
"""

from __future__ import annotations

import json
import os
import tempfile
import threading
import warnings
from collections.abc import Callable, Hashable, Iterator, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Generic, TypeVar

from joblib import Parallel, delayed, parallel_config

from arena.errors import SchedulerError, SettingsError
from arena.files import atomic_write_bytes
from arena.processes import local_processes
from arena.settings import setting
from tournaments.caching import DEFAULT_CACHE, CachedFunction, CacheError

BACKENDS = ("loky", "dask")
Id = TypeVar("Id", bound=Hashable)  # what the caller knows a job as (CellId, RunId)


@dataclass(frozen=True)
class Execution:
    """Where and how a tournament's jobs run; nothing here changes a number."""

    jobs: int | None = setting(None, "Parallel jobs (local processes); default all cores.")
    backend: str = setting("loky", "loky (local processes) or dask (a dask.distributed cluster, see --scheduler).")
    scheduler: str | None = setting(None, "Address of the dask scheduler, e.g. tcp://HOST:8786 (with --backend "
                                          "dask).")
    cache: Path = setting(DEFAULT_CACHE, "Folder of finished cells and runs, keyed by their content; re-runs "
                                         "skip what is there.")
    force: bool = setting(False, "Recompute everything, ignoring the cache.")
    batch: int = setting(9, "Training runs (zoo members, disruptors) trained as one batch in a process: one "
                             "stacked learner and env; each run equals its lone run.")

    def __post_init__(self) -> None:
        object.__setattr__(self, "cache", Path(self.cache))
        check_backend(self.backend, self.scheduler, self.n_jobs)
        if not isinstance(self.batch, int) or self.batch < 1:
            raise SettingsError(f"--batch must be a positive integer, got {self.batch!r}")

    @property
    def n_jobs(self) -> int:
        return self.jobs if self.jobs is not None else os.cpu_count() or 1


@dataclass(frozen=True)
class Job(Generic[Id]):
    """One call of a cached function: `function(**kwargs)`, known to the caller as `id`."""

    id: Id
    function: CachedFunction
    kwargs: dict[str, Any] = field(default_factory=dict)

    def is_cached(self) -> bool:
        return self.function.contains(self.kwargs)


def _execute(index: int, function: Callable[..., Any], args: Sequence[Any], threads: int | None
             ) -> tuple[int, Any]:
    """In a worker: the call's result, tagged with its index because results come back unordered."""
    if threads is not None:
        import torch

        torch.set_num_threads(threads)
    return index, function(*args)


def check_backend(backend: str, scheduler: str | None, jobs: int) -> None:
    """ValueError with an actionable message for settings that cannot run."""
    if backend not in BACKENDS:
        raise SettingsError(f"unknown backend {backend!r}; choose from {', '.join(BACKENDS)}")
    if backend == "dask" and not scheduler:
        raise SettingsError("--backend dask needs --scheduler tcp://HOST:PORT (the address of a running dask "
                         "scheduler)")
    if backend == "loky" and scheduler:
        raise SettingsError("--scheduler is only used with --backend dask")
    if jobs < 1:
        raise SettingsError(f"--jobs must be at least 1, got {jobs}")


def run_jobs(jobs: Sequence[Job[Id]], execution: Execution) -> Iterator[tuple[Id, Any, bool]]:
    """Yield (job id, result, whether it was computed now) for every job: cached ones first, the others as
    they finish, in any order (one that another run stored meanwhile counts as cached). `execution.force`
    recomputes (and re-stores) every job."""
    pending: list[tuple[Job[Id], bool]] = []  # (job, whether to overwrite its cache entry)
    yield from _cached_results(jobs, execution.force, pending)
    calls = [(_cached_call, (job.function, job.kwargs, overwrite)) for job, overwrite in pending]
    for i, (result, computed) in run_calls(calls, execution):
        yield pending[i][0].id, result, computed


def run_job_batches(jobs: Sequence[Job[Id]], execution: Execution, group: Callable[[Job[Id]], Hashable],
                    compute: Callable[[list[dict[str, Any]]], list[Any]]) -> Iterator[tuple[Id, Any, bool]]:
    """`run_jobs` for jobs that compute faster together: those not cached, in batches of at most
    `execution.batch` jobs of one `group`, each batch one call `compute(every job's kwargs)` that gives their
    results in order, stored in the cache one by one as the batch finishes."""
    pending: list[tuple[Job[Id], bool]] = []
    yield from _cached_results(jobs, execution.force, pending)
    groups: dict[Hashable, list[Job[Id]]] = {}
    for job, _ in pending:
        groups.setdefault(group(job), []).append(job)
    batches = [members[i:i + execution.batch] for members in groups.values()
               for i in range(0, len(members), execution.batch)]
    calls = [(_batch_call, (compute, [job.function for job in batch], [job.kwargs for job in batch]))
             for batch in batches]
    for i, results in run_calls(calls, execution):
        for job, result in zip(batches[i], results, strict=True):
            yield job.id, result, True


def _batch_call(compute: Callable[[list[dict[str, Any]]], list[Any]], functions: list[CachedFunction],
                kwargs: list[dict[str, Any]]) -> list[Any]:
    results = compute(kwargs)
    return [function.store(k, result) for function, k, result in zip(functions, kwargs, results, strict=True)]


def _cached_results(jobs: Sequence[Job[Id]], force: bool, pending: list[tuple[Job[Id], bool]]
                    ) -> Iterator[tuple[Id, Any, bool]]:
    """Yield the cached jobs' results; append the others to `pending`, with whether to overwrite their entry."""
    for job in jobs:
        if force or not job.is_cached():
            pending.append((job, force))
            continue
        try:
            result = job.function.load(job.kwargs)
        except CacheError as error:  # damaged or planted: never trusted, computed again and replaced
            warnings.warn(f"the cached result of {job.id} was rejected ({error}); recomputing it", stacklevel=2)
            pending.append((job, True))
            continue
        yield job.id, result, False


def _cached_call(function: CachedFunction, kwargs: dict[str, Any], overwrite: bool) -> tuple[Any, bool]:
    return function.compute(kwargs, overwrite)


def run_calls(calls: Sequence[tuple[Callable[..., Any], Sequence[Any]]], execution: Execution
              ) -> Iterator[tuple[int, Any]]:
    """Run `function(*args)` for every call on the execution's backend; yield (index in `calls`, result) as each
    finishes. Local processes get an equal share of the cores each; dask workers limit their own threads."""
    if not calls:
        return
    with ExitStack() as stack:
        if execution.backend == "dask":
            from distributed import Client

            try:
                stack.enter_context(Client(execution.scheduler, timeout="10s"))
            except OSError as error:
                raise SchedulerError(f"cannot reach the dask scheduler at {execution.scheduler}: {error}") from None
            stack.enter_context(parallel_config(backend="dask", wait_for_workers_timeout=60))
            n_jobs, threads = -1, None  # dask's workers limit their own threads (OMP_NUM_THREADS=1)
        else:
            n_jobs = min(execution.n_jobs, len(calls))
            threads = max(1, (os.cpu_count() or 1) // n_jobs) if n_jobs > 1 else None
        tasks = (delayed(_execute)(i, function, args, threads) for i, (function, args) in enumerate(calls))
        parallel = (Parallel(n_jobs=n_jobs, return_as="generator_unordered") if execution.backend == "dask"
                    else local_processes(n_jobs))
        yield from parallel(tasks)


class ProgressFile:
    """A progress callback that works from any process on this machine: each call atomically rewrites a small
    JSON file, which the caller polls (`read`). Picklable, unlike a closure over a progress bar."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def __call__(self, update: dict[str, Any]) -> None:
        atomic_write_bytes(self.path, json.dumps(update).encode())

    def read(self) -> dict[str, Any] | None:
        try:
            return json.loads(self.path.read_text())
        except (OSError, ValueError):
            return None


class ProgressWatch(Generic[Id]):
    """Progress from jobs in other processes: `callback(job id)` gives each job a ProgressFile, and while the
    watch is open a thread reads them every `interval` seconds and calls `report(job id, update)` with each
    update it has not reported yet."""

    def __init__(self, report: Callable[[Id, dict[str, Any]], None], interval: float = 0.5) -> None:
        self.report, self.interval = report, interval
        self.files: dict[Id, ProgressFile] = {}
        self.seen: dict[Id, dict[str, Any]] = {}
        self.stop = threading.Event()

    def __enter__(self) -> ProgressWatch[Id]:
        self.folder = tempfile.TemporaryDirectory(prefix="arena-progress-")
        self.thread = threading.Thread(target=self._poll, daemon=True)
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join()
        self.folder.cleanup()

    def callback(self, job_id: Id) -> ProgressFile:
        self.files[job_id] = ProgressFile(Path(self.folder.name) / f"{len(self.files)}.json")
        return self.files[job_id]

    def _poll(self) -> None:
        while not self.stop.wait(self.interval):
            for job_id, file in list(self.files.items()):
                update = file.read()
                if update is not None and update != self.seen.get(job_id):
                    self.seen[job_id] = update
                    self.report(job_id, update)
