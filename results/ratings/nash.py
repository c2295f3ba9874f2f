"""Nash averaging in its agent-versus-task form (Balduzzi et al. 2018, OpenSpiel's
`nash_averaging_avt_matrix`): normal teams are the agents and adversaries the tasks, scored by the normal team's
return min-max normalised per adversary; the maximum-entropy Nash of that zero-sum meta-game weighs them, and a
normal team's rating is its normalised return against the Nash mixture of adversaries, an adversary's minus the
return it concedes to the Nash mixture of normal teams.

The convex program is OpenSpiel's, written with the score matrix as a cvxpy parameter and its n x m
no-profitable-deviation constraints as one matrix inequality, so it is compiled once per game size and
re-solved for every resampled game (OpenSpiel's builds the problem anew, about 0.3 s a solve at 10 x 10;
`tests/test_ratings.py` checks both give the same Nash on the record's matrix). Unlike OpenSpiel's, a solution
is taken only if it is a Nash, its equilibrium gap checked to within GAP: cvxpy takes a stalled solve as
"optimal, inaccurate", and such a one, where it is no Nash, leaves the game unrated rather than rated wrongly."""

from __future__ import annotations

import warnings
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


# the largest equilibrium gap a solution may leave on scores normalised to [0, 1]: Clarabel's optimal solutions
# left 1e-9 to 6e-9 on 28 of thirty degenerate 28 x 28 games (5 duplicated rows, five score levels; it failed on two)
GAP = 1e-6
# Clarabel, cvxpy's default here, fails on some degenerate games; then SCS, held to 1e-8 (at its default 1e-4 it
# left a gap of 2.5e-6 on a degenerate 28 x 28 game, where at 1e-8 it leaves about 1e-11)
SOLVERS: tuple[tuple[str, dict[str, float]], ...] = (
    (cp.CLARABEL, {}), (cp.SCS, {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iters": 100_000}))


def equilibrium_gap(scores: np.ndarray, agents: np.ndarray, tasks: np.ndarray) -> float:
    """How far the mixtures are from a Nash of the agent-versus-task game: the best pure agent's score against
    `tasks` less the score the worst pure task concedes to `agents` (0 at a Nash, positive elsewhere)."""
    return float((scores @ tasks).max() - (scores.T @ agents).min())


def max_entropy_nash(scores: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The maximum-entropy Nash (agents' mixture, tasks' mixture) of the agent-versus-task game of `scores`
    (agents x tasks, already normalised); NaN where no solver finds a Nash to within GAP."""
    problem, parameter, x, y = _program(*scores.shape)
    parameter.value = scores
    for solver, options in SOLVERS:
        try:
            with warnings.catch_warnings():  # "may be inaccurate": the solution's own gap decides below
                warnings.simplefilter("ignore", UserWarning)
                problem.solve(solver=solver, **options)
        except cp.error.SolverError:
            continue
        if x.value is None or y.value is None:
            continue
        agents, tasks = on_simplex(x.value), on_simplex(y.value)
        if equilibrium_gap(scores, agents, tasks) <= GAP:
            return agents, tasks
    return np.full(scores.shape[0], np.nan), np.full(scores.shape[1], np.nan)


def on_simplex(mixture: np.ndarray) -> np.ndarray:
    """A solver's mixture with its round-off below zero removed and its sum made 1 again."""
    clipped = np.clip(mixture, 0.0, None)
    return clipped / clipped.sum()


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
        if found is None and np.isnan(max_entropy_nash(normalised(game.payoffs["normal"]))[0]).any():
            return f"no solver found the game's Nash to within an equilibrium gap of {GAP:g}"
        return found

    def rate(self, game: Game) -> dict[str, np.ndarray]:
        scores = game.payoffs["normal"]
        if np.isnan(scores).any() or (np.ptp(scores, axis=0) == 0).any():
            return {"normal": np.full(scores.shape[0], np.nan), "adversary": np.full(scores.shape[1], np.nan)}
        unit = normalised(scores)
        agents, tasks = max_entropy_nash(unit)
        return {"normal": unit @ tasks, "adversary": -unit.T @ agents}


register(NashAveraging())
