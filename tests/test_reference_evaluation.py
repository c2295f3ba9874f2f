"""The batched cross-play evaluator against the same evaluation written the obvious way on mpe2's PettingZoo env
(tournaments/reference.py), with real untrained checkpoints: the normal side of one against the adversary side of
another, on the first configurations of every scenario."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from agents.training import untrained_checkpoint
from arena.scenarios import NAMES
from tournaments.evaluation import EpisodeReturns, EvaluationSettings, evaluate
from tournaments.population import Member, load_population
from tournaments.reference import reference_evaluate

COUNT = 20  # sampled float64, the main comparison
SHORT = 10  # deterministic and float32: the reference costs about 40 ms per configuration
# float64 on both sides: another CPU's kernels change only the last bits of each operation (~1e-16), which 25
# steps grow to 3e-13 here (tests/test_exactness.py: 3e-10 for the physics alone); 1e-6 is far above both
FLOAT64_ATOL = 1e-6
# float32 engine (physics, rewards, policies) against mpe2's float64 physics with float32 policies. Measured on
# these checkpoints over the first 100 configurations, sampled and deterministic: at most 3.2e-5 (predator-prey;
# about 1e-5 elsewhere) on returns of magnitude 10 to 110, i.e. a few float32 ulps of the return after 25 steps
# of contacts. The tail is wider over the whole set (1.9e-4 on keep-away's 2500 configurations; float32 against
# float64 evaluation under 5e-4 on all 2500 of every scenario for three pairs of checkpoints, no catch flipped),
# so 1e-4 holds for the first configurations tested here with a 3x margin, not for any configuration. It is
# still far below what another noise stream changes (over 0.1, checked below). Another CPU's float32 kernels
# round the policies and the engine differently: simulated by nudging every logit by up to 16 float32 ulps, the
# gap on these first 10 configurations stayed under 1.2e-5 (9.6e-6 unnudged).
FLOAT32_ATOL = 1e-4


@pytest.fixture(scope="module")
def pairs(tmp_path_factory) -> dict[str, tuple[Member, Member]]:
    root = tmp_path_factory.mktemp("reference")
    made = {}
    for name in NAMES:
        first = untrained_checkpoint(root / f"{name}-1", name, "maddpg", seed=1)
        second = untrained_checkpoint(root / f"{name}-2", name, "m3ddpg", seed=2)
        made[name] = tuple(load_population([first, second]))
    return made


def teams(pair: tuple[Member, Member], dtype: str) -> tuple:
    return pair[0].team("normal", getattr(torch, dtype)), pair[1].team("adversary", getattr(torch, dtype))


@pytest.fixture(scope="module")
def reference(pairs):
    """reference(name, count, deterministic, dtype): the reference returns on the first `count` configurations,
    each computed once per module (they are the slow part)."""
    done = {}

    def get(name: str, count: int, deterministic: bool = False, dtype: str = "float64") -> EpisodeReturns:
        key = name, count, deterministic, dtype
        if key not in done:
            done[key] = reference_evaluate(name, *teams(pairs[name], dtype), count, deterministic=deterministic,
                                           dtype=dtype)
        return done[key]

    return get


def assert_returns_close(actual, expected, atol: float, what: str) -> None:
    np.testing.assert_array_equal(actual.config, expected.config)
    np.testing.assert_allclose(actual.normal, expected.normal, rtol=0, atol=atol, err_msg=f"{what}: normal team")
    np.testing.assert_allclose(actual.adversary, expected.adversary, rtol=0, atol=atol,
                               err_msg=f"{what}: adversary team")


def largest_difference(a: EpisodeReturns, b: EpisodeReturns) -> float:
    return float(max(np.abs(a.normal - b.normal).max(), np.abs(a.adversary - b.adversary).max()))


@pytest.mark.parametrize(("deterministic", "count"), [(False, COUNT), (True, SHORT)], ids=["sampled", "deterministic"])
@pytest.mark.parametrize("name", NAMES)
def test_float64_equals_reference(pairs, reference, name: str, deterministic: bool, count: int) -> None:
    settings = EvaluationSettings(count=count, deterministic=deterministic, dtype="float64")
    assert_returns_close(evaluate(name, *teams(pairs[name], "float64"), settings),
                         reference(name, count, deterministic), FLOAT64_ATOL, name)


@pytest.mark.parametrize("name", NAMES)
def test_float32_tracks_reference(pairs, reference, name: str) -> None:
    assert_returns_close(evaluate(name, *teams(pairs[name], "float32"), EvaluationSettings(count=SHORT)),
                         reference(name, SHORT, dtype="float32"), FLOAT32_ATOL, name)


@pytest.mark.parametrize("name", NAMES)
def test_comparison_can_fail(pairs, reference, name: str) -> None:
    """The agreement above is not vacuous: another noise stream, or deterministic actions, change the returns
    by far more than either tolerance."""
    other_noise = evaluate(name, *teams(pairs[name], "float64"),
                           EvaluationSettings(count=COUNT, noise_seed=1, dtype="float64"))
    assert largest_difference(other_noise, reference(name, COUNT)) > 1000 * FLOAT32_ATOL
    sampled = reference(name, COUNT)
    short = type(sampled)(sampled.config[:SHORT], sampled.normal[:SHORT], sampled.adversary[:SHORT])
    assert largest_difference(reference(name, SHORT, deterministic=True), short) > 1000 * FLOAT32_ATOL
