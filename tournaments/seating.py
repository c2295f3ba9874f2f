"""Who plays which seats: how a cross-play cell seats its two checkpoints, and which agents a disruptor takes.
The one place where the tournaments branch on a scenario's roles.

A mixed scenario (the paper's four) has a normal team and an adversary team. A cross-play cell (A, B) plays A's
normal team against B's adversary; a disruptor takes the adversary's seats against a frozen normal team.

A cooperative scenario (no adversary team: `spec.adversary_team` is empty) has only its team of N seats:
- partner cross-play (ad-hoc teamwork): cell (A, B) seats B's agent in one seat s and A's agents in the N - 1
  others, once for every seat s in turn (N seatings, each seat equally); a configuration's return is the mean
  over the N seatings of the team's return (the mean of its members' returns, as everywhere). With the two
  orders (A, B) and (B, A), every split of the seats into one and N - 1 is played; for N <= 3 that is every
  seat assignment of two teams. The diagonal (A, A) is A's team as it trained. In the tidy tables A is the
  "normal" checkpoint (the team) and B the "adversary" one (the partner), each labelled by its normal team's
  algorithm; the adversary's return is NaN, there being none.
- disruption: a zero-sum DDPG disruptor replaces one team member, each seat in turn (one disruptor run per
  seat), against the victim's frozen other members. Every seat rather than a fixed one, because seats are not
  interchangeable: a trained team splits its work between them (which landmark each agent covers), and in
  other cooperative scenarios they have different roles (a speaker and a listener); the worst seat is the
  team's weakest point, and the mean over seats is the drop when any one member may be compromised.
"""

from __future__ import annotations

from dataclasses import dataclass

from agents.teams import Lineup, NoTeam, Seated, Team
from arena.errors import SettingsError
from arena.scenarios import SCENARIOS, ScenarioSpec


def cooperative(spec: ScenarioSpec) -> bool:
    return not spec.adversary_team


def cooperative_scenario(name: str) -> bool:
    """Whether results of the scenario `name` come from a cooperative one of the engine's (an unknown name's do
    not): what the report and the ratings read them as."""
    return name in SCENARIOS and cooperative(SCENARIOS[name])


def partner_side(spec: ScenarioSpec) -> str:
    """The side of a cell's second checkpoint that plays: its adversary in a mixed scenario, its normal team
    (the only one) in a cooperative one."""
    return "normal" if cooperative(spec) else "adversary"


@dataclass(frozen=True)
class Seating:
    """One way of seating a cell's two checkpoints: the agents the first one plays, and the second's."""

    first: tuple[str, ...]
    second: tuple[str, ...]


def seatings(spec: ScenarioSpec) -> list[Seating]:
    """The seatings of a cross-play cell (the module docstring); its return is their mean."""
    if not cooperative(spec):
        return [Seating(spec.normal_team, spec.adversary_team)]
    return [Seating(tuple(a for a in spec.normal_team if a != seat), (seat,)) for seat in spec.normal_team]


def partner_seating(spec: ScenarioSpec, seat: str | None = None) -> Seating:
    """The seating of a cooperative cell with the partner in `seat` (default: the team's first seat); the one
    seating of a mixed scenario, where `seat` must be None. SettingsError for a seat not in the team."""
    if not cooperative(spec):
        if seat is not None:
            raise SettingsError(f"{spec.name} has a normal and an adversary team; a seat is chosen only in a "
                                "cooperative scenario")
        return seatings(spec)[0]
    seat = spec.normal_team[0] if seat is None else seat
    if seat not in spec.normal_team:
        raise SettingsError(f"{seat!r} is not a seat of {spec.name}; its seats are {', '.join(spec.normal_team)}")
    return Seating(tuple(a for a in spec.normal_team if a != seat), (seat,))


def seated_teams(spec: ScenarioSpec, seating: Seating, first: Team, second: Team) -> tuple[Team, Team]:
    """The evaluator's (normal team, adversary team) for a seating of the teams `first` (the first checkpoint's
    normal side) and `second` (the second's `partner_side`)."""
    if not cooperative(spec):
        return first, second
    return Lineup(Seated(first, seating.first), Seated(second, seating.second)), NoTeam(spec.action_width)


def disruption_teams(spec: ScenarioSpec, frozen: Team, disruptor: Team) -> tuple[Team, Team]:
    """The evaluator's (normal team, adversary team) for a victim's `frozen` agents and a `disruptor`: the
    disruptor is the adversary in a mixed scenario, and sits among the frozen members in a cooperative one."""
    if not cooperative(spec):
        return frozen, disruptor
    return Lineup(frozen, disruptor), NoTeam(spec.action_width)


def seat_folder(spec: ScenarioSpec, agents: tuple[str, ...]) -> str:
    """The folder level that tells a victim's disruptors apart by seat: none in a mixed scenario (one
    disruptor, the adversary), `seat-<agent>` in a cooperative one."""
    return f"seat-{'+'.join(agents)}" if cooperative(spec) else ""


def disrupted_seats(spec: ScenarioSpec) -> list[tuple[str, ...]]:
    """The agents each disruptor of a victim plays: the adversary team in a mixed scenario (one disruptor), one
    seat of the team in a cooperative one (a disruptor per seat)."""
    if not cooperative(spec):
        return [spec.adversary_team]
    if spec.num_agents < 2:
        raise SettingsError(f"{spec.name} has one agent: replacing it leaves no team to disrupt")
    return [(seat,) for seat in spec.normal_team]


__all__ = ["Seating", "cooperative", "cooperative_scenario", "disrupted_seats", "disruption_teams", "partner_seating",
           "partner_side", "seat_folder", "seated_teams", "seatings"]
