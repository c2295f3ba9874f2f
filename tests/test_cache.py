"""The result cache holds data, never code: entries are .npz archives read without pickles, so a planted entry is
rejected and recomputed, never executed; entries are checked against their key and their declared sizes, and
two runs that need one entry compute it once."""

from __future__ import annotations

import io
import pickle
import threading
import time
import zipfile

import numpy as np
import pandas as pd
import pytest

from agents.training import untrained_checkpoint
from arena.array_files import ArrayFileError, read_npz
from arena.files import TEMPORARY
from arena.locks import exclusive
from tournaments.caching import CacheError, cached
from tournaments.crossplay import crossplay, plan
from tournaments.evaluation import EvaluationSettings
from tournaments.population import load_population, require_teams
from tournaments.scheduling import Execution, Job, run_jobs


class Payload:
    """A pickle whose loading creates `marker`: if the marker exists, the cache executed code from disk."""

    def __init__(self, marker) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return open, (self.marker, "w")


@pytest.fixture(scope="module")
def cells(tmp_path_factory):
    root = tmp_path_factory.mktemp("zoo")
    untrained_checkpoint(root / "ka-0", "keep-away", "maddpg", seed=0)
    return plan(require_teams(load_population([root]), ["keep-away"]))[:1]


SETTINGS = EvaluationSettings(count=20)


def entries(cache):
    return sorted(cache.rglob("*.npz"))


def planted(marker) -> list[tuple[str, bytes]]:
    """Pickle payloads where a pickle-reading cache would execute them: as the entry itself, and as an object
    array inside a well-formed archive."""
    buffer = io.BytesIO()
    np.savez(buffer, document=np.frombuffer(b"{}", np.uint8), a0=np.array([Payload(marker)], dtype=object))
    return [("pickle as the entry", pickle.dumps(Payload(marker))), ("object array", buffer.getvalue())]


def test_a_planted_pickle_is_rejected_never_executed(cells, tmp_path) -> None:
    cache, marker = tmp_path / "cache", tmp_path / "executed"
    first = crossplay(cells, SETTINGS, Execution(jobs=1, cache=cache))
    entry = entries(cache)[0]
    legacy = cache / "joblib" / "tournaments" / "crossplay" / "play_cell" / "0123abcd" / "output.pkl"
    legacy.parent.mkdir(parents=True)
    legacy.write_bytes(pickle.dumps(Payload(marker)))
    for what, content in planted(marker):
        entry.write_bytes(content)
        with pytest.warns(UserWarning, match="rejected"):
            again = crossplay(cells, SETTINGS, Execution(jobs=1, cache=cache))
        assert not marker.exists(), f"{what}: the cache ran code from disk"
        pd.testing.assert_frame_equal(again, first, check_exact=True)
        assert zipfile.is_zipfile(entry)  # replaced by a good entry, which the next run uses
        computed: list[bool] = []
        crossplay(cells, SETTINGS, Execution(jobs=1, cache=cache), lambda cell, was, seen=computed: seen.append(was))
        assert computed == [False], what
    assert pickle.loads(legacy.read_bytes()) is not None and marker.exists()  # the payload was a working one


def double(x: int, note: str = "") -> dict:
    calls.append(x)
    return {"x": x, "twice": np.arange(x) * 2.0, "nested": [{"flag": True, "none": None}, (1.5, float("nan"))]}


calls: list[int] = []


def test_entries_round_trip_and_are_keyed_by_content(tmp_path) -> None:
    function = cached(double, tmp_path, ignore=["note"])
    stored, computed = function.compute({"x": 3, "note": "a"})
    assert computed
    loaded = function.load({"x": 3, "note": "ignored, not in the key"})
    assert loaded["x"] == 3 and loaded["nested"][0] == {"flag": True, "none": None}
    assert loaded["nested"][1][0] == 1.5 and np.isnan(loaded["nested"][1][1])
    assert loaded["twice"].dtype == np.float64 and np.array_equal(loaded["twice"], stored["twice"])
    assert isinstance(stored["nested"][1], list)  # a computed result is what a later load gives back
    # an entry stored under another key (copied to this key's file name) is rejected, not used
    function.compute({"x": 5})
    other = function.path({"x": 4})
    other.parent.mkdir(parents=True, exist_ok=True)
    other.write_bytes(function.path({"x": 5}).read_bytes())
    with pytest.raises(CacheError, match="another key"):
        function.load({"x": 4})
    calls.clear()
    with pytest.warns(UserWarning, match="rejected"):
        results = {job_id: (result["x"], computed)
                   for job_id, result, computed in run_jobs([Job(4, function, {"x": 4})], Execution(jobs=1))}
    assert results == {4: (4, True)} and calls == [4]
    with pytest.raises(TypeError, match="numbers only"):
        function.store({"x": 1}, {"text": np.array(["a"])})


def test_forged_sizes_are_refused_before_allocation(tmp_path) -> None:
    header = {"descr": "<f8", "fortran_order": False, "shape": (1 << 40,)}  # 8 TiB declared
    member = io.BytesIO()
    np.lib.format.write_array_header_1_0(member, header)
    with zipfile.ZipFile(tmp_path / "forged.npz", "w") as archive:
        archive.writestr("a0.npy", member.getvalue() + b"\0" * 64)
    started = time.perf_counter()
    with pytest.raises(ArrayFileError, match="declares"):
        read_npz(tmp_path / "forged.npz", max_bytes=1 << 40)
    with pytest.raises(ArrayFileError, match="more than"):
        read_npz(tmp_path / "forged.npz", max_bytes=10)  # a zip entry that declares more than may be held
    assert time.perf_counter() - started < 1.0


def test_a_second_run_waits_for_the_entry_another_is_computing(tmp_path) -> None:
    function = cached(double, tmp_path, ignore=[])
    path = function.path({"x": 2})
    stale = path.parent / f".{path.name}.0a1b2c{TEMPORARY}"  # what a run killed while writing the entry leaves
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"half an archive")
    calls.clear()
    done = {}
    with exclusive(path.with_suffix(".lock")):  # another run is computing this entry
        def second_run() -> None:
            done["result"], done["computed"] = function.compute({"x": 2})

        waiter = threading.Thread(target=second_run)
        waiter.start()
        time.sleep(0.3)
        assert waiter.is_alive() and not done  # it waits for the entry rather than compute it too
        function.store({"x": 2}, double(2))  # the other run finishes
    waiter.join(10)
    assert calls == [2] and done["result"]["x"] == 2 and not done["computed"]  # computed once, by the other run
    assert not path.with_suffix(".lock").exists() and not stale.exists()
