"""The batched cross-play evaluator against the same evaluation written the obvious way on mpe2's PettingZoo env
(tournaments/reference.py), with real untrained checkpoints: the normal side of one against the adversary side of
another, on the first configurations of every scenario."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from arena.scenarios import NAMES
from tests.checkpoints import make_checkpoint
from tournaments.evaluation import EpisodeReturns, EvaluationSettings, evaluate
from tournaments.population import Member, load_population
from tournaments.reference import reference_evaluate

COUNT = 20
FLOAT64_ATOL = 1e-6
# float32 engine (physics, rewards, policies) against mpe2's float64 physics with float32 policies. Measured on
# these checkpoints: at most 3.2e-5 over the first 100 configurations (predator-prey; about 1e-5 elsewhere) on
# returns of 10 to 110, i.e. a few float32 ulps of the return after 25 chaotic steps. Against a float64
# evaluation the float32 one stays under 5e-4 on all 2500 configurations of every scenario for three pairs of
# checkpoints, with no catch or contact flipped. 1e-4 leaves a 3x margin on the configurations tested here and
# is still far below what a wrong noise row, agent or step would change (differences of order 1, see below).
FLOAT32_ATOL = 1e-4


@pytest.fixture(scope="module")
def pairs(tmp_path_factory) -> dict[str, tuple[Member, Member]]:
    root = tmp_path_factory.mktemp("reference")
    made = {}
    for name in NAMES:
        first = make_checkpoint(root / f"{name}-1", name, "maddpg", seed=1)
        second = make_checkpoint(root / f"{name}-2", name, "m3ddpg", seed=2)
        made[name] = tuple(load_population([first, second]))
    return made


def teams(pair: tuple[Member, Member], dtype: str) -> tuple:
    return pair[0].team("normal", getattr(torch, dtype)), pair[1].team("adversary", getattr(torch, dtype))


@pytest.fixture(scope="module")
def reference(pairs):
    """reference(name, deterministic, dtype): the reference returns on the first COUNT configurations, each
    computed once per module (they are the slow part)."""
    done = {}

    def get(name: str, deterministic: bool = False, dtype: str = "float64") -> EpisodeReturns:
        if (name, deterministic, dtype) not in done:
            done[name, deterministic, dtype] = reference_evaluate(name, *teams(pairs[name], dtype), COUNT,
                                                                  deterministic=deterministic, dtype=dtype)
        return done[name, deterministic, dtype]

    return get


def assert_returns_close(actual, expected, atol: float, what: str) -> None:
    np.testing.assert_array_equal(actual.config, expected.config)
    np.testing.assert_allclose(actual.normal, expected.normal, rtol=0, atol=atol, err_msg=f"{what}: normal team")
    np.testing.assert_allclose(actual.adversary, expected.adversary, rtol=0, atol=atol,
                               err_msg=f"{what}: adversary team")


def largest_difference(a: EpisodeReturns, b: EpisodeReturns) -> float:
    return float(max(np.abs(a.normal - b.normal).max(), np.abs(a.adversary - b.adversary).max()))


@pytest.mark.parametrize("deterministic", [False, True], ids=["sampled", "deterministic"])
@pytest.mark.parametrize("name", NAMES)
def test_float64_equals_reference(pairs, reference, name: str, deterministic: bool) -> None:
    settings = EvaluationSettings(count=COUNT, deterministic=deterministic, dtype="float64")
    assert_returns_close(evaluate(name, *teams(pairs[name], "float64"), settings),
                         reference(name, deterministic), FLOAT64_ATOL, name)


@pytest.mark.parametrize("name", NAMES)
def test_float32_tracks_reference(pairs, reference, name: str) -> None:
    assert_returns_close(evaluate(name, *teams(pairs[name], "float32"), EvaluationSettings(count=COUNT)),
                         reference(name, dtype="float32"), FLOAT32_ATOL, name)


@pytest.mark.parametrize("name", NAMES)
def test_comparison_can_fail(pairs, reference, name: str) -> None:
    """The agreement above is not vacuous: another noise stream, or deterministic actions, change the returns
    by far more than either tolerance."""
    other_noise = evaluate(name, *teams(pairs[name], "float64"),
                           EvaluationSettings(count=COUNT, noise_seed=1, dtype="float64"))
    assert largest_difference(other_noise, reference(name)) > 1000 * FLOAT32_ATOL
    assert largest_difference(reference(name, deterministic=True), reference(name)) > 1000 * FLOAT32_ATOL
