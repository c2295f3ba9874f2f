"""The paper's four scenarios, by canonical name, with mpe2 ids as aliases."""

from __future__ import annotations

from arena.errors import SettingsError
from arena.scenarios import covert_communication, keep_away, physical_deception, predator_prey
from arena.scenarios.base import Rules, ScenarioSpec, WorldState

RULES: dict[str, type[Rules]] = {
    rules.spec.name: rules
    for rules in (
        covert_communication.CovertCommunicationRules,
        keep_away.KeepAwayRules,
        physical_deception.PhysicalDeceptionRules,
        predator_prey.PredatorPreyRules,
    )
}
NAMES: tuple[str, ...] = tuple(RULES)  # the paper's order; what `--envs all` means
SCENARIOS: dict[str, ScenarioSpec] = {name: rules.spec for name, rules in RULES.items()}
ALIASES: dict[str, str] = {}
for _spec in SCENARIOS.values():
    ALIASES[_spec.mpe2_id] = _spec.name  # simple_tag_v3
    ALIASES[_spec.mpe2_id.rsplit("_v", 1)[0]] = _spec.name  # simple_tag
    ALIASES[_spec.name.replace("-", "_")] = _spec.name  # predator_prey


def canonical_name(name: str) -> str:
    """The canonical scenario name for a canonical name or an mpe2 id; ValueError listing the valid ones."""
    if name in SCENARIOS:
        return name
    if name in ALIASES:
        return ALIASES[name]
    valid = ", ".join(f"{n} ({SCENARIOS[n].mpe2_id})" for n in NAMES)
    raise SettingsError(f"unknown scenario {name!r}; valid scenarios: {valid}")


def get(name: str) -> ScenarioSpec:
    return SCENARIOS[canonical_name(name)]


def parse_list(names: str) -> list[str]:
    """`all` or a comma-separated list of scenario names or aliases, canonicalised, without repeats."""
    if names.strip() == "all":
        return list(NAMES)
    picked = [canonical_name(part.strip()) for part in names.split(",") if part.strip()]
    if not picked:
        raise SettingsError("no scenario given; use 'all' or a comma-separated list")
    return list(dict.fromkeys(picked))


__all__ = ["ALIASES", "NAMES", "RULES", "SCENARIOS", "Rules", "ScenarioSpec", "WorldState", "canonical_name",
           "get", "parse_list"]
