"""A Bayesian rating: openskill's Plackett-Luce model, per role, over matches of one opponent on one block of
configurations in which the role's teams are ranked by their mean return; the rating is the posterior mean mu
(prior 25, sigma 25/3). Matches are played in a fixed order: opponent by opponent, block by block."""

from __future__ import annotations

import numpy as np
from openskill.models import PlackettLuce

from results.ratings import Rating, register
from results.ratings.game import ROLES, Game


class OpenSkill(Rating):
    name = "openskill"
    title = "openskill mu"
    meaning = ("openskill's Plackett-Luce posterior mean, from matches of one opponent on one block of "
               "configurations that rank a role's teams by their mean return")

    def undefined(self, game: Game) -> str | None:
        found = super().undefined(game)
        if found is None and not any(np.isfinite(m).sum() > 1 for r in ROLES for m in game.matches[r]):
            return "no match with two or more teams of a role"
        return found

    def rate(self, game: Game) -> dict[str, np.ndarray]:
        model = PlackettLuce()
        rated = {}
        for role in ROLES:
            players = [model.rating() for _ in range(game.size(role))]
            for scores in game.matches[role]:
                playing = np.flatnonzero(np.isfinite(scores))
                if len(playing) < 2:
                    continue
                outcome = model.rate([[players[i]] for i in playing], scores=[float(s) for s in scores[playing]])
                for i, team in zip(playing, outcome, strict=True):
                    players[i] = team[0]
            rated[role] = np.array([p.mu for p in players])
        return rated


register(OpenSkill())
