"""The engine's scenarios, by canonical name, with mpe2 ids as aliases: the paper's four, which pit a normal team
against an adversary, then mpe2's others: cooperative ones, whose whole team is the normal team, and world
communication, whose predators are the normal team as in predator-prey."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

from arena.errors import SettingsError
from arena.scenarios import (
    cooperative_communication,
    cooperative_navigation,
    cooperative_reference,
    covert_communication,
    keep_away,
    physical_deception,
    predator_prey,
    simple,
    world_communication,
)
from arena.scenarios.base import Rules, ScenarioSpec, WorldState

PAPER_RULES: tuple[type[Rules], ...] = (
    covert_communication.CovertCommunicationRules,
    keep_away.KeepAwayRules,
    physical_deception.PhysicalDeceptionRules,
    predator_prey.PredatorPreyRules,
)
OTHER_RULES: tuple[type[Rules], ...] = (
    cooperative_navigation.CooperativeNavigationRules,
    simple.SimpleRules,
    cooperative_communication.CooperativeCommunicationRules,
    cooperative_reference.CooperativeReferenceRules,
    world_communication.WorldCommunicationRules,
)
RULES: dict[str, type[Rules]] = {rules.spec.name: rules for rules in (*PAPER_RULES, *OTHER_RULES)}
ENGINE_NAMES: tuple[str, ...] = tuple(RULES)  # every scenario the engine runs
# the paper's, in its order: what `--envs all` means, what training, cross-play and disruption take
NAMES: tuple[str, ...] = tuple(rules.spec.name for rules in PAPER_RULES)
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
    valid = ", ".join(f"{n} ({SCENARIOS[n].mpe2_id})" for n in ENGINE_NAMES)
    raise SettingsError(f"unknown scenario {name!r}; valid scenarios: {valid}")


def get(name: str) -> ScenarioSpec:
    return SCENARIOS[canonical_name(name)]


def parameters(name: str) -> tuple[str, ...]:
    """mpe2's scenario parameters a scenario takes: its sizes, and `local_ratio` where it has one."""
    rules = RULES[canonical_name(name)]
    return (*rules.sizes, *(("local_ratio",) if rules.spec.local_ratio is not None else ()))


def spec_with(name: str, values: Mapping[str, float]) -> ScenarioSpec:
    """A scenario's spec at some of mpe2's scenario parameters (the others at mpe2's defaults); ValueError naming
    the parameter otherwise. Every size is at least 1 and `local_ratio` in [0, 1], as mpe2 asserts."""
    rules = RULES[canonical_name(name)]
    sizes: dict[str, int] = {}
    for key, value in values.items():
        if key not in parameters(name):
            accepted = ", ".join(parameters(name)) or "none"
            raise SettingsError(f"{rules.spec.name} has no parameter {key!r}; its parameters: {accepted}")
        if key == "local_ratio":
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value <= 1:
                raise SettingsError(f"{rules.spec.name}: local_ratio must be a number in [0, 1], got {value!r}")
        elif not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise SettingsError(f"{rules.spec.name}: {key} must be a positive integer, got {value!r}")
        else:
            sizes[key] = value
    full = {**rules.sizes, **sizes}
    spec = rules.spec if full == dict(rules.sizes) or rules.make_spec is None else rules.make_spec(**full)
    if "local_ratio" in values and values["local_ratio"] != spec.local_ratio:
        spec = dataclasses.replace(spec, local_ratio=float(values["local_ratio"]))
    return spec


def parse_list(names: str) -> list[str]:
    """`all` or a comma-separated list of scenario names or aliases, canonicalised, without repeats."""
    if names.strip() == "all":
        return list(NAMES)
    picked = [canonical_name(part.strip()) for part in names.split(",") if part.strip()]
    if not picked:
        raise SettingsError("no scenario given; use 'all' or a comma-separated list")
    return list(dict.fromkeys(picked))


__all__ = ["ALIASES", "ENGINE_NAMES", "NAMES", "RULES", "SCENARIOS", "Rules", "ScenarioSpec", "WorldState",
           "canonical_name", "get", "parameters", "parse_list", "spec_with"]
