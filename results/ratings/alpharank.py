"""alpha-Rank over both roles (Omidshafiei et al. 2019), OpenSpiel's implementation: the two-population
Markov chain over (normal team, adversary team) profiles, each side with its own payoff; a team's rating is
the stationary mass of the profiles it plays in. The selection intensity alpha is OpenSpiel's sweep's: raised
until the stationary distribution stops changing (the ranking at large alpha), then held fixed while the game
is resampled."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
from open_spiel.python.egt import alpharank

from results.ratings import Rating, missing_payoffs, register
from results.ratings.game import Game

POPULATION = 50  # alpha-Rank's m, OpenSpiel's default
SWEEP_POINTS = 13  # alphas drawn in the sweep figure, log-spaced up to the chosen one


class AlphaRank(Rating):
    name = "alpha-rank"
    title = "alpha-Rank mass"
    meaning = ("the stationary mass of the profiles a team plays in, in the two-population alpha-Rank chain "
               "(each side with its own payoff), at the selection intensity where OpenSpiel's sweep converges")
    bounds = (0.0, 1.0)

    def __init__(self, alpha: float | None = None) -> None:
        self.alpha = alpha

    def undefined(self, game: Game) -> str | None:
        return missing_payoffs(game)

    @staticmethod
    def _tables(game: Game) -> list[np.ndarray]:
        return [game.payoffs["normal"], game.payoffs["adversary"]]

    def calibrated(self, game: Game) -> AlphaRank:
        with warnings.catch_warnings(), np.errstate(over="ignore"):  # exp overflows on the way to large alpha
            warnings.simplefilter("ignore", RuntimeWarning)
            # started where alpha times the payoffs' spread is one, not at OpenSpiel's 1e-4: fewer steps, same end
            spread = max(float(np.ptp(table)) for table in self._tables(game)) or 1.0
            _, alpha = alpharank.sweep_pi_vs_alpha(self._tables(game), warm_start_alpha=1 / spread,
                                                   return_alpha=True, m=POPULATION)
        return AlphaRank(float(alpha))

    def masses(self, game: Game, alpha: float) -> dict[str, np.ndarray]:
        n, m = game.size("normal"), game.size("adversary")
        try:
            with warnings.catch_warnings(), np.errstate(over="ignore"):
                warnings.simplefilter("ignore", RuntimeWarning)
                pi = alpharank.compute(self._tables(game), alpha=alpha, m=POPULATION)[2]
        except ValueError:  # the chain has several stationary distributions at this alpha
            return {"normal": np.full(n, np.nan), "adversary": np.full(m, np.nan)}
        joint = np.asarray(pi).reshape((n, m), order="F")  # OpenSpiel's profile id: the first population varies fastest
        return {"normal": joint.sum(1), "adversary": joint.sum(0)}

    def rate(self, game: Game) -> dict[str, np.ndarray]:
        return self.masses(game, self.alpha if self.alpha is not None else self.calibrated(game).alpha or 1.0)

    def details(self, game: Game) -> pd.DataFrame:
        """The sweep: each entity's mass against alpha, up to the chosen one."""
        top = self.alpha if self.alpha is not None else self.calibrated(game).alpha or 1.0
        rows = []
        for alpha in np.logspace(-2, np.log10(top), SWEEP_POINTS) if top > 1e-2 else [top]:
            for role, masses in self.masses(game, float(alpha)).items():
                rows += [{"alpha": float(alpha), "role": role, "entity": name, "algo": algo, "mass": mass}
                         for name, algo, mass in zip(game.names[role], game.algos[role], masses, strict=True)]
        return pd.DataFrame(rows)


register(AlphaRank())
