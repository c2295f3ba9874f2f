"""Elo, OpenSpiel's implementation (Bradley-Terry fitted by Hunter's MM algorithm, on the Elo scale), per role
from the per-configuration comparisons: team e beats team f when it scores above f against the same opponent on
the same configuration, and draws when level. Ratings are relative within a role."""

from __future__ import annotations

import numpy as np
from open_spiel.python.algorithms import elo

from results.ratings import Rating, register
from results.ratings.game import ROLES, Game


class Elo(Rating):
    name = "elo"
    title = "Elo"
    meaning = ("Elo points from every per-configuration comparison of two teams of a role against the same "
               "opponent (OpenSpiel's Bradley-Terry fit); 400 points are 10:1 odds")

    def undefined(self, game: Game) -> str | None:
        found = super().undefined(game)
        if found is None and not any((game.wins[r] + game.draws[r]).any() for r in ROLES):
            return "no two teams of a role met the same opponent on the same configuration"
        return found

    def rate(self, game: Game) -> dict[str, np.ndarray]:
        rated = {}
        for role in ROLES:
            wins, draws = game.wins[role].astype(np.int64), game.draws[role].astype(np.int64)
            if not (wins + draws).any():
                rated[role] = np.full(game.size(role), np.nan)
                continue
            rated[role] = elo.compute_ratings_from_matrices(wins, draws)
        return rated


register(Elo())
