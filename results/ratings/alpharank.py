"""alpha-Rank over both roles (Omidshafiei et al. 2019): the two-population Markov chain over (normal team,
adversary team) profiles, each side with its own payoff; a team's rating is the stationary mass of the profiles
it plays in, in OpenSpiel's infinite-alpha model (the limit its sweep over alpha converges to, with its default
tie noise).

The rating builds that chain with arrays (`infinite_alpha_chain`) and solves for its stationary distribution
directly: OpenSpiel's `compute` builds it in a Python loop over profiles and takes every left and right
eigenvector of the dense chain, and a rating is recomputed for every deleted block and bootstrap draw. At the
record's 31 x 31 teams a call took 284 s there against 0.8 s here (random payoffs, a 2-core machine shared with
two training processes). The chain is OpenSpiel's, transition by transition (its rule: a mutant profile is
entered with eta (1 - eps) when its mover's payoff is higher, eta eps when lower, eta / 2 within `np.isclose`;
eta is one over the moves away), and `tests/test_ratings.py` holds both to agree. The sweep, the masses against
alpha, is a detail drawn in a figure on the few algorithms of a scenario: OpenSpiel's `compute` at each finite
alpha."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
from open_spiel.python.egt import alpharank

from results.ratings import Rating, missing_payoffs, register
from results.ratings.game import Game

POPULATION = 50  # alpha-Rank's m, OpenSpiel's default
NOISE = 0.01  # the infinite-alpha model's eps, OpenSpiel's default in `compute`
SWEEP = np.logspace(-2, 2, 9)  # the sweep's alphas, times the payoffs' spread (alpha x payoff difference)


class AlphaRank(Rating):
    name = "alpha-rank"
    title = "alpha-Rank mass"
    meaning = ("the stationary mass of the profiles a team plays in, in the two-population alpha-Rank chain "
               "(each side with its own payoff) at infinite alpha (OpenSpiel's limit model)")
    bounds = (0.0, 1.0)

    def undefined(self, game: Game) -> str | None:
        return super().undefined(game) or missing_payoffs(game)

    @staticmethod
    def masses(game: Game, alpha: float | None) -> dict[str, np.ndarray]:
        """Per role, each entity's stationary mass at `alpha` (None: infinite alpha)."""
        n, m = game.size("normal"), game.size("adversary")
        if alpha is None:
            pi = stationary(infinite_alpha_chain(game.payoffs["normal"], game.payoffs["adversary"]))
        else:
            try:
                with warnings.catch_warnings(), np.errstate(over="ignore"):  # exp overflows towards large alpha
                    warnings.simplefilter("ignore", RuntimeWarning)
                    pi = alpharank.compute([game.payoffs["normal"], game.payoffs["adversary"]], m=POPULATION,
                                           alpha=alpha)[2]
            except ValueError:  # the chain has several stationary distributions at this alpha
                pi = np.full(n * m, np.nan)
        joint = np.asarray(pi).reshape((n, m))  # OpenSpiel's profiles: the last population's strategy varies fastest
        return {"normal": joint.sum(1), "adversary": joint.sum(0)}

    def rate(self, game: Game) -> dict[str, np.ndarray]:
        return self.masses(game, None)

    def details(self, game: Game) -> pd.DataFrame:
        """The sweep: each entity's mass against alpha."""
        spread = max(float(np.ptp(game.payoffs[role])) for role in ("normal", "adversary")) or 1.0
        rows = []
        for alpha in SWEEP / spread:
            for role, masses in self.masses(game, float(alpha)).items():
                rows += [{"alpha": float(alpha), "role": role, "entity": name, "algo": algo, "mass": mass}
                         for name, algo, mass in zip(game.names[role], game.algos[role], masses, strict=True)]
        return pd.DataFrame(rows)


register(AlphaRank())


def infinite_alpha_chain(normal: np.ndarray, adversary: np.ndarray, noise: float = NOISE) -> np.ndarray:
    """OpenSpiel's infinite-alpha transition matrix over the (normal, adversary) profiles of two (n, m) payoff
    tables, profile i * m + j for teams (i, j): a move changes one side's team, compared in that side's payoff."""
    n, m = normal.shape
    if n == m == 1:  # one profile, no move
        return np.ones((1, 1))
    eta = 1.0 / ((n - 1) + (m - 1))

    def entered(mutant: np.ndarray, resident: np.ndarray) -> np.ndarray:
        higher = np.where(mutant > resident, eta * (1 - noise), eta * noise)
        return np.where(np.isclose(mutant, resident, atol=1e-14), eta * 0.5, higher)

    moves = np.zeros((n, m, n, m))
    rows, cols = np.arange(n), np.arange(m)
    # the normal side moves from (i, j) to (k, j): normal[k, j] against normal[i, j], as [i, j, k]
    normal_moves = entered(normal.T[None, :, :], normal[:, :, None])
    normal_moves[rows, :, rows] = 0.0
    moves[:, cols, :, cols] = normal_moves.transpose(1, 0, 2)
    # the adversary side moves from (i, j) to (i, l): adversary[i, l] against adversary[i, j], as [i, j, l]
    adversary_moves = entered(adversary[:, None, :], adversary[:, :, None])
    adversary_moves[:, cols, cols] = 0.0
    moves[rows, :, rows, :] = adversary_moves
    chain = moves.reshape(n * m, n * m)
    chain[np.diag_indices(n * m)] = 1.0 - chain.sum(axis=1)
    return chain


def stationary(chain: np.ndarray) -> np.ndarray:
    """The stationary distribution of an irreducible chain (every move above has mass at least eta eps): pi with
    pi (C - I) = 0 and sum(pi) = 1, one linear solve with the last balance equation replaced by the sum."""
    system = (chain - np.eye(len(chain))).T
    system[-1] = 1.0
    target = np.zeros(len(chain))
    target[-1] = 1.0
    return np.linalg.solve(system, target)
