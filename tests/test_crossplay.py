"""Cross-play: results independent of how cells are scheduled, content-keyed caching, resumption, tables."""

from __future__ import annotations

import shutil

import numpy as np
import pandas as pd
import pytest

from agents.training import untrained_checkpoint
from tournaments.crossplay import algorithm_table, crossplay, matrix_table, plan
from tournaments.evaluation import EvaluationSettings, evaluate
from tournaments.population import PopulationError, default_population, find_checkpoints, load_population, require_teams
from tournaments.scheduling import Execution


@pytest.fixture(scope="module")
def zoo(tmp_path_factory):
    """Two keep-away and two predator-prey checkpoints of different algorithms, as a folder of runs."""
    root = tmp_path_factory.mktemp("zoo")
    untrained_checkpoint(root / "ka-maddpg-s0", "keep-away", "maddpg", seed=0)
    untrained_checkpoint(root / "ka-m3ddpg-s1", "keep-away", "m3ddpg", seed=1)
    untrained_checkpoint(root / "pp-maddpg-s0", "predator-prey", "maddpg", seed=0)
    untrained_checkpoint(root / "pp-m3ddpg-s1", "predator-prey", "m3ddpg", "ddpg", seed=1)
    untrained_checkpoint(root / "pp-m3ddpg-s1" / "intermediate" / "episode-0000100", "predator-prey", "m3ddpg", seed=9)
    return root


def serial(cache, force=False) -> Execution:
    return Execution(jobs=1, cache=cache, force=force)


def population(root, scenarios=("keep-away", "predator-prey")):
    return require_teams(load_population([root]), scenarios)


def test_population_search_labels_and_skips_snapshots(zoo) -> None:
    members = load_population([zoo])
    assert sorted(m.label.rsplit("/", 1)[-1] for m in members) == ["ka-m3ddpg-s1", "ka-maddpg-s0",
                                                                   "pp-m3ddpg-s1", "pp-maddpg-s0"]
    mixed = next(m for m in members if m.label.endswith("pp-m3ddpg-s1"))
    assert (mixed.algorithm("normal"), mixed.algorithm("adversary")) == ("m3ddpg", "ddpg")
    # a snapshot counts when it is named directly, and the same weights given twice count once
    assert len(load_population([zoo / "pp-m3ddpg-s1" / "intermediate" / "episode-0000100"])) == 1
    assert len(load_population([zoo / "ka-maddpg-s0", zoo / "ka-maddpg-s0", zoo])) == 4
    with pytest.raises(PopulationError, match="no team for covert-communication"):
        require_teams(members, ["covert-communication", "keep-away"])
    with pytest.raises(PopulationError, match="does not exist"):
        find_checkpoints(zoo / "missing")


def test_empty_zoo_says_how_to_get_a_population(tmp_path) -> None:
    with pytest.raises(PopulationError, match="arena zoo train"):
        default_population(zoo=tmp_path / "zoo")


def test_a_configuration_result_does_not_depend_on_how_many_are_asked_for(zoo) -> None:
    members = load_population([zoo / "pp-maddpg-s0", zoo / "pp-m3ddpg-s1"])
    normal, adversary = members[0].team("normal"), members[1].team("adversary")
    full = evaluate("predator-prey", normal, adversary, EvaluationSettings())
    # bit for bit on one machine: every count is played in the same aligned blocks, the same code on the same
    # shapes (a batch of another size would round differently, tournaments/evaluation.py)
    for count in (1, 37, 700):
        part = evaluate("predator-prey", normal, adversary, EvaluationSettings(count=count))
        assert np.array_equal(part.normal, full.normal[:count]) and np.array_equal(part.config, np.arange(count))
    # the noise matters (sampled actions), the policies matter, and deterministic play ignores the noise
    other_noise = evaluate("predator-prey", normal, adversary, EvaluationSettings(count=200, noise_seed=1))
    assert not np.array_equal(other_noise.normal, full.normal[:200])
    swapped = evaluate("predator-prey", members[1].team("normal"), adversary, EvaluationSettings(count=200))
    assert not np.array_equal(swapped.normal, full.normal[:200])
    greedy = [evaluate("predator-prey", normal, adversary, EvaluationSettings(count=200, deterministic=True,
                                                                              noise_seed=s)) for s in (0, 1)]
    assert np.array_equal(greedy[0].normal, greedy[1].normal)
    assert not np.array_equal(greedy[0].normal, full.normal[:200])


def test_cells_are_identical_whatever_the_order_and_the_number_of_jobs(zoo, tmp_path) -> None:
    cells = plan(population(zoo))
    assert len(cells) == 8
    settings = EvaluationSettings(count=300)
    one_job = crossplay(cells, settings, serial(tmp_path / "a"))
    parallel = crossplay(cells[::-1], settings, Execution(jobs=2, cache=tmp_path / "b"))
    key = ["env", "normal_checkpoint", "adversary_checkpoint", "config"]
    pd.testing.assert_frame_equal(one_job.sort_values(key, ignore_index=True),
                                  parallel.sort_values(key, ignore_index=True), check_exact=True)
    assert len(one_job) == 8 * 300 and not one_job.isna().any().any()


def test_tables_hold_what_they_say(zoo, tmp_path) -> None:
    cells = plan(population(zoo))
    episodes = crossplay(cells, EvaluationSettings(count=50), serial(tmp_path))
    assert {"env", "normal_checkpoint", "normal_algo", "adversary_checkpoint", "adversary_algo", "config",
            "normal_reward", "adversary_reward"} <= set(episodes.columns)
    row = episodes[(episodes.env == "predator-prey") & episodes.normal_checkpoint.str.endswith("pp-m3ddpg-s1")
                   & episodes.adversary_checkpoint.str.endswith("pp-maddpg-s0")]
    assert len(row) == 50 and set(row.normal_algo) == {"m3ddpg"} and set(row.adversary_algo) == {"maddpg"}
    labels = [c for c in episodes.columns if c.endswith(("env", "checkpoint", "algo", "sha256"))]
    assert len(labels) == 7 and all(isinstance(episodes[c].dtype, pd.CategoricalDtype) for c in labels)  # codes,
    # not a string a row: at a record's size the strings would not fit in memory
    matrix = matrix_table(episodes)
    assert len(matrix) == 8 and set(matrix.configs) == {50}
    cell = matrix[(matrix.normal_checkpoint == row.normal_checkpoint.iloc[0])
                  & (matrix.adversary_checkpoint == row.adversary_checkpoint.iloc[0])]
    assert cell.normal_reward.item() == pytest.approx(row.normal_reward.mean())
    by_algo = algorithm_table(matrix)
    ka = by_algo[by_algo.env == "keep-away"]
    assert len(ka) == 4 and set(ka.cells) == {1}
    # predator-prey normal returns are +10 per predator-prey touch and step, averaged over the predators
    pp = episodes[episodes.env == "predator-prey"].normal_reward
    assert (pp >= 0).all() and np.allclose(pp % 10, 0)


def test_cache_skips_done_cells_keys_by_content_and_force_recomputes(zoo, tmp_path) -> None:
    cells = plan(population(zoo, ["keep-away"]))
    settings = EvaluationSettings(count=100)
    computed = []

    def record(cell, was_computed):
        computed.append(was_computed)

    first = crossplay(cells, settings, serial(tmp_path / "cache"), on_cell=record)
    assert computed == [True] * 4
    computed.clear()
    again = crossplay(cells, settings, serial(tmp_path / "cache"), on_cell=record)
    assert computed == [False] * 4
    pd.testing.assert_frame_equal(first, again, check_exact=True)
    # a moved checkpoint keeps its results: the key is its weights' hash, not its path
    moved = tmp_path / "moved"
    shutil.copytree(zoo / "ka-maddpg-s0", moved / "ka-maddpg-s0")
    shutil.copytree(zoo / "ka-m3ddpg-s1", moved / "ka-m3ddpg-s1")
    computed.clear()
    crossplay(plan(population(moved, ["keep-away"])), settings, serial(tmp_path / "cache"), record)
    assert computed == [False] * 4
    computed.clear()
    crossplay(cells, EvaluationSettings(count=100, deterministic=True), serial(tmp_path / "cache"), record)
    assert computed == [True] * 4
    computed.clear()
    forced = crossplay(cells, settings, serial(tmp_path / "cache", force=True), record)
    assert computed == [True] * 4
    pd.testing.assert_frame_equal(first, forced, check_exact=True)


def test_an_interrupted_run_keeps_its_finished_cells(zoo, tmp_path) -> None:
    cells = plan(population(zoo))
    settings = EvaluationSettings(count=100)
    done = []

    def interrupt_after_three(cell, was_computed):
        done.append(cell.id)
        if len(done) == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        crossplay(cells, settings, serial(tmp_path / "cache"), on_cell=interrupt_after_three)
    computed = {}
    resumed = crossplay(cells, settings, serial(tmp_path / "cache"),
                        on_cell=lambda cell, was_computed: computed.__setitem__(cell.id, was_computed))
    assert [cell_id for cell_id, was in computed.items() if not was] == done
    assert sum(computed.values()) == len(cells) - 3
    pd.testing.assert_frame_equal(resumed, crossplay(cells, settings, serial(tmp_path / "fresh")), check_exact=True)


def test_an_unreadable_cache_entry_is_recomputed(zoo, tmp_path) -> None:
    cells = plan(population(zoo, ["keep-away"]))[:1]
    settings = EvaluationSettings(count=20)
    first = crossplay(cells, settings, serial(tmp_path))
    outputs = list(tmp_path.rglob("*.npz"))
    assert len(outputs) == 1
    outputs[0].write_bytes(b"not an archive")
    with pytest.warns(UserWarning, match="rejected"):
        again = crossplay(cells, settings, serial(tmp_path))
    pd.testing.assert_frame_equal(first, again, check_exact=True)
