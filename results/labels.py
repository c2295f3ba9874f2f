"""Display names, orders and plot styles for algorithms and scenarios, as the M3DDPG paper shows them.

Names not listed here (a user's own algorithm, a new scenario) are shown as given and sorted after the known
ones, so any result table can be plotted without code changes.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

ALGORITHM_LABELS = {"m3ddpg": "Minimax", "maddpg": "MA", "ddpg": "DDPG", "random": "Random"}
ALGORITHMS = list(ALGORITHM_LABELS)  # the known algorithms, in plotting order
BASELINES = ("random",)  # untrained teams (agents.baselines): in tables beside the trained ones, not normalised

SCENARIO_LABELS = {
    "covert-communication": "Covert communication",
    "keep-away": "Keep-away",
    "physical-deception": "Physical deception",
    "predator-prey": "Predator-prey",
}
SCENARIOS = list(SCENARIO_LABELS)  # the paper's panel order (Figures 2 and 3, left to right)

# M3DDPG red and MADDPG blue as in the paper's Figure 3; the red is light and the blue dark so that they stay
# apart in greyscale (brightness about 51% and 24%), and every algorithm also has its own line style, marker and
# hatch.
KNOWN_STYLES: dict[str, dict[str, Any]] = {
    "m3ddpg": {"color": "#e45a4f", "linestyle": "-", "marker": "o", "hatch": ""},
    "maddpg": {"color": "#1c3f94", "linestyle": "--", "marker": "s", "hatch": "////"},
    "random": {"color": "#8c8c8c", "linestyle": ":", "marker": "x", "hatch": ""},  # the baseline, in the ratings
}
# DDPG takes the first entry, other algorithms the next ones in order. The first three have brightnesses of their
# own in greyscale (about 73%, 10% and 42%); beyond that, line style, marker and hatch keep the series apart.
STYLE_CYCLE: list[dict[str, Any]] = [
    {"color": "#f3b14b", "linestyle": "-.", "marker": "^", "hatch": "...."},
    {"color": "#1a1a1a", "linestyle": ":", "marker": "D", "hatch": "xxxx"},
    {"color": "#009e73", "linestyle": (0, (5, 1, 1, 1, 1, 1)), "marker": "v", "hatch": "\\\\\\\\"},
    {"color": "#56b4e9", "linestyle": (0, (8, 2)), "marker": "P", "hatch": "++"},
    {"color": "#cc79a7", "linestyle": (0, (3, 1, 1, 1, 1, 1, 1, 1)), "marker": "X", "hatch": "oo"},
]


def algorithm_label(name: str) -> str:
    """'m3ddpg' -> 'Minimax', 'maddpg' -> 'MA', 'ddpg' -> 'DDPG', 'm3ddpg@0.1' -> 'Minimax@0.1' (one alpha of
    several, `results.alpha_sensitivity`); any other name as given."""
    if not isinstance(name, str):  # a missing label (NaN) in a table column stays missing
        return name
    base, at, rest = name.partition("@")
    return ALGORITHM_LABELS.get(base, base) + at + rest


def scenario_label(name: str) -> str:
    """'keep-away' -> 'Keep-away' etc., the engine's other scenarios by their titles ('Cooperative
    navigation'); an unknown scenario as given."""
    from arena.scenarios import SCENARIOS as ENGINE

    return SCENARIO_LABELS.get(name) or (ENGINE[name].title if name in ENGINE else name)


def _ordered(names: Iterable[str], known: list[str]) -> list[str]:
    unique = {str(name) for name in names}
    return [name for name in known if name in unique] + sorted(unique - set(known))


def algorithm_order(names: Iterable[str]) -> list[str]:
    """The distinct `names`: m3ddpg, maddpg, ddpg, then the others alphabetically."""
    return _ordered(names, ALGORITHMS)


def scenario_order(names: Iterable[str]) -> list[str]:
    """The distinct `names` in the paper's order, unknown scenarios after them alphabetically."""
    return _ordered(names, SCENARIOS)


def style(algorithm: str, among: Iterable[str] = ()) -> dict[str, Any]:
    """Matplotlib style of `algorithm`: color, linestyle, marker and hatch.

    Known algorithms always look the same. An unknown one takes the cycle entry after DDPG's that matches its
    place among the unknown names in `among` (the algorithms of one figure), so that two user algorithms in the
    same figure never share a style; without `among` it takes the first such entry.
    """
    if algorithm in KNOWN_STYLES:
        return dict(KNOWN_STYLES[algorithm])
    if algorithm == "ddpg":
        return dict(STYLE_CYCLE[0])
    others = [name for name in algorithm_order([*among, algorithm]) if name not in ALGORITHMS]
    return dict(STYLE_CYCLE[1 + others.index(algorithm) % (len(STYLE_CYCLE) - 1)])
