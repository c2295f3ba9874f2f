"""The rating registry: population ratings of a scenario's empirical two-role game (`results.ratings.game`).

A rating takes a `Game` (one weighting of the game, at the level of teams or of algorithms) and gives a value
per entity of each role, higher better. `undefined` says why a game cannot be rated (one line, shown in the
tables as "not defined: ..."), `calibrated` fixes what a rating chooses from the full data once (alpha-Rank's
selection intensity) before the game is resampled, and `details` gives any further table a rating draws (the
alpha-Rank sweep). A new rating is a module that subclasses `Rating` and calls `register`; `arena rate` and the
report iterate `RATINGS` and have no branch per rating.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pandas as pd

from results.ratings.game import ROLES, Game


class Rating:
    name: ClassVar[str]
    title: ClassVar[str]  # for tables and figures
    meaning: ClassVar[str]  # one sentence for REPORT.md: what the value is
    bounds: ClassVar[tuple[float, float] | None] = None  # the values' range (intervals are clipped to it)

    def undefined(self, game: Game) -> str | None:
        """Why this game cannot be rated, or None. The default: each role needs two or more entities."""
        lone = [role for role in ROLES if game.size(role) < 2]
        return f"one {lone[0]} team: a rating ranks two or more" if lone else None

    def calibrated(self, game: Game) -> Rating:
        """The rating with what it chooses from the full data fixed (the default chooses nothing)."""
        return self

    def rate(self, game: Game) -> dict[str, np.ndarray]:
        """Per role, a value per entity (NaN where this weighting leaves it undefined)."""
        raise NotImplementedError

    def details(self, game: Game) -> pd.DataFrame:
        """Further results of the full game, tidy (none by default)."""
        return pd.DataFrame()


def missing_payoffs(game: Game, roles: tuple[str, ...] = ROLES) -> str | None:
    """Why a game-theoretic rating is not defined here: cells of the game without results, in either role."""
    for role in roles:
        empty = int(np.isnan(game.payoffs[role]).sum())
        if empty:
            return f"{empty} cells of the game have no {role} results (every normal team must meet every adversary)"
    return None


RATINGS: dict[str, Rating] = {}


def register(rating: Rating) -> Rating:
    """Make `rating` one of the ratings `arena rate` and the report compute."""
    if rating.name in RATINGS and type(RATINGS[rating.name]) is not type(rating):
        raise ValueError(f"a rating named {rating.name!r} is registered already")
    RATINGS[rating.name] = rating
    return rating


from results.ratings import alpharank, bayesian, elo, nash  # noqa: E402  the built-ins register themselves

__all__ = ["RATINGS", "Rating", "alpharank", "bayesian", "elo", "missing_payoffs", "nash", "register"]
