"""Nash averaging in its agent-versus-task form (Balduzzi et al. 2018, OpenSpiel's
`nash_averaging_avt_matrix`): normal teams are the agents and adversaries the tasks, scored by the normal team's
return min-max normalised per adversary; the maximum-entropy Nash of that zero-sum meta-game weighs them, and a
normal team's rating is its normalised return against the Nash mixture of adversaries, an adversary's minus the
return it concedes to the Nash mixture of normal teams.

The convex program is OpenSpiel's, written with the score matrix as a cvxpy parameter and its n x m
no-profitable-deviation constraints as one matrix inequality, so it is compiled once per game size and
re-solved for every resampled game (OpenSpiel's builds the problem anew, about 0.3 s a solve at 10 x 10;
`tests/test_ratings.py` checks both give the same Nash on the record's matrix)."""

from __future__ import annotations

from functools import lru_cache

import cvxpy as cp
import numpy as np

from results.ratings import Rating, missing_payoffs, register
from results.ratings.game import Game


@lru_cache(maxsize=16)
def _program(n: int, m: int) -> tuple[cp.Problem, cp.Parameter, cp.Variable, cp.Variable]:
    scores, x, y = cp.Parameter((n, m)), cp.Variable(n), cp.Variable(m)
    # no pure (agent, task) deviation gains: (S y)_a - (S^T x)_t <= 0 for every agent a and task t
    gains = cp.reshape(scores @ y, (n, 1), order="C") @ np.ones((1, m)) - \
        np.ones((n, 1)) @ cp.reshape(scores.T @ x, (1, m), order="C")
    problem = cp.Problem(cp.Maximize(cp.sum(cp.entr(x)) + cp.sum(cp.entr(y))),
                         [x >= 0, y >= 0, cp.sum(x) == 1, cp.sum(y) == 1, gains <= 0])
    return problem, scores, x, y


def max_entropy_nash(scores: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The maximum-entropy Nash (agents' mixture, tasks' mixture) of the agent-versus-task game of `scores`
    (agents x tasks, already normalised); NaN where no solver finds it."""
    problem, parameter, x, y = _program(*scores.shape)
    parameter.value = scores
    for solver in (cp.CLARABEL, cp.SCS):  # Clarabel, cvxpy's default here, fails on some degenerate games
        try:
            problem.solve(solver=solver)
        except cp.error.SolverError:
            continue
        if problem.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and x.value is not None and y.value is not None:
            return np.clip(x.value, 0.0, None), np.clip(y.value, 0.0, None)
    return np.full(scores.shape[0], np.nan), np.full(scores.shape[1], np.nan)


def normalised(scores: np.ndarray) -> np.ndarray:
    """Each task's (column's) scores min-max normalised, as OpenSpiel's Nash averaging does."""
    low = scores.min(axis=0)
    return (scores - low) / (scores.max(axis=0) - low)


class NashAveraging(Rating):
    name = "nash"
    title = "Nash-averaged score"
    meaning = ("a normal team's min-max normalised return against the maximum-entropy Nash mixture of adversaries "
               "(agent-versus-task Nash averaging); for an adversary, minus the normalised return it concedes to "
               "the Nash mixture of normal teams")
    bounds = (-1.0, 1.0)

    def undefined(self, game: Game) -> str | None:
        found = super().undefined(game) or missing_payoffs(game, ("normal",))
        if found is None and (np.ptp(game.payoffs["normal"], axis=0) == 0).any():
            return "an adversary against which every normal team scores the same (nothing to normalise by)"
        return found

    def rate(self, game: Game) -> dict[str, np.ndarray]:
        scores = game.payoffs["normal"]
        if np.isnan(scores).any() or (np.ptp(scores, axis=0) == 0).any():
            return {"normal": np.full(scores.shape[0], np.nan), "adversary": np.full(scores.shape[1], np.nan)}
        unit = normalised(scores)
        agents, tasks = max_entropy_nash(unit)
        return {"normal": unit @ tasks, "adversary": -unit.T @ agents}


register(NashAveraging())
