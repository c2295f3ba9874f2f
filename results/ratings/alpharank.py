"""alpha-Rank over both roles (Omidshafiei et al. 2019), OpenSpiel's implementation: the two-population
Markov chain over (normal team, adversary team) profiles, each side with its own payoff; a team's rating is
the stationary mass of the profiles it plays in, in OpenSpiel's infinite-alpha model (the limit its sweep over
alpha converges to, with its default tie noise). The sweep itself, the masses against alpha, is a detail drawn
in a figure: a finite-alpha chain per point, OpenSpiel's `compute` at each (each call builds the chain in
Python, a quarter of a second at 10 x 10 teams, so the ranking takes the limit directly rather than sweeping)."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
from open_spiel.python.egt import alpharank

from results.ratings import Rating, missing_payoffs, register
from results.ratings.game import Game

POPULATION = 50  # alpha-Rank's m, OpenSpiel's default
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
        tables = [game.payoffs["normal"], game.payoffs["adversary"]]
        try:
            with warnings.catch_warnings(), np.errstate(over="ignore"):  # exp overflows towards large alpha
                warnings.simplefilter("ignore", RuntimeWarning)
                pi = alpharank.compute(tables, m=POPULATION, alpha=alpha or 1.0, use_inf_alpha=alpha is None)[2]
        except ValueError:  # the chain has several stationary distributions at this alpha
            return {"normal": np.full(n, np.nan), "adversary": np.full(m, np.nan)}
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
