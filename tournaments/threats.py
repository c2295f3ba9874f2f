"""Threats beyond opponents: perturbations of one side's observations, actions, agents or physics, at a strength.

A threat is one class, registered under its name (`register`): its strengths' meaning and range, the scenarios
it applies to (`check`), and hooks the evaluator (`tournaments.evaluation.evaluate`) calls in every block of
worlds: `dynamics` (the physics, before the episode), `observe` (the observations the teams see, every step)
and `act` (the actions the env receives, every step). The evaluator takes a list of threat instances; a new
threat is a subclass with `@register` in any module, and nothing else changes.

Common random numbers. Every random draw a threat makes comes from a fixed stream per configuration: row c of
a (configurations, steps, agents, width) tensor drawn once from the evaluation's noise seed and the stream's
name (`Episode.draws`), as the evaluator's Gumbel noise is. So every team, every strength and every threat
that shares a stream sees the same draws on a configuration, strengths scale the same draws, and a
configuration's numbers do not depend on which others are evaluated with it.

Strength 0 is no perturbation, and gives the unperturbed evaluation's numbers to the bit: noise scaled by 0
adds exact zeros, a probability of 0 never fires, and physics factors of 1 are exact
(`tests/test_stress.py`).
"""

from __future__ import annotations

import hashlib
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace
from functools import lru_cache
from typing import TYPE_CHECKING, Any, ClassVar

import torch
from torch import Tensor

from agents.teams import Team
from arena.configs import SET_SIZE
from arena.envs import MAX_CYCLES
from arena.errors import ArenaError
from arena.physics import Dynamics
from arena.scenarios import ScenarioSpec, get

if TYPE_CHECKING:
    from tournaments.evaluation import EvaluationSettings
    from tournaments.population import Member
    from tournaments.scheduling import Execution

SIDES = ("normal", "adversary")


class ThreatError(ArenaError):
    """An unknown threat, a strength outside its range, or a threat that does not apply to a scenario or team."""


def stream(scenario: str, noise_seed: int, name: str, width: int, kind: str) -> Tensor:
    """The fixed draws of stream `name`: (SET_SIZE, MAX_CYCLES, agents, width) float64, standard normal or
    uniform on [0, 1), from a seed made of the noise seed and the name (so streams are independent). Not cached:
    evaluations read them through `stream_steps`, which is."""
    spec = get(scenario)
    digest = hashlib.sha256(f"threat-stream:{noise_seed}:{name}:{kind}".encode()).digest()
    generator = torch.Generator().manual_seed(int.from_bytes(digest[:8], "little") >> 1)
    shape = (SET_SIZE, MAX_CYCLES, spec.num_agents, width)
    if kind == "normal":
        return torch.randn(shape, generator=generator, dtype=torch.float64)
    return torch.rand(shape, generator=generator, dtype=torch.float64)


@dataclass
class Episode:
    """One block of worlds being evaluated, as the threats see it: configurations `lo` .. `hi` - 1 of the fixed
    set, the step under way, the teams, and, within a step, the observations the teams saw and the Gumbel noise
    of their actions (None when acting deterministically). `memory` keeps what a threat carries between steps."""

    spec: ScenarioSpec
    lo: int
    hi: int
    noise_seed: int
    dtype: torch.dtype
    device: torch.device
    teams: dict[str, Team]
    step: int = 0
    obs: dict[str, Tensor] = field(default_factory=dict)
    noise: Tensor | None = None  # (N, B, W) this step's Gumbel noise, at the logits' width
    memory: dict[Any, Any] = field(default_factory=dict)  # keyed by what a threat remembers per block

    def rows(self, agents: Sequence[str]) -> list[int]:
        """The rows of `agents` in the stacked (N, B, A) actions: the scenario's agent order."""
        return [self.spec.agents.index(agent) for agent in agents]

    def mask(self, agents: Sequence[str]) -> Tensor:
        """(N, 1, 1), True on the rows of `agents`: picks them out of an (N, B, ...) tensor in one `torch.where`,
        without the copies of indexing by rows (made once per block)."""
        key = ("rows mask", tuple(agents))
        if key not in self.memory:
            self.memory[key] = torch.zeros(self.spec.num_agents, 1, 1, dtype=torch.bool, device=self.device)
            self.memory[key][self.rows(agents)] = True
        mask: Tensor = self.memory[key]
        return mask

    def draws(self, name: str, width: int, kind: str = "normal") -> Tensor:
        """This step's draws of stream `name` for this block's configurations: (N, B, width)."""
        steps = stream_steps(self.spec.name, self.noise_seed, name, width, kind, self.lo, self.hi, self.dtype,
                             self.device)
        return steps[self.step]


@lru_cache(maxsize=6)
def stream_steps(scenario: str, noise_seed: int, name: str, width: int, kind: str, lo: int, hi: int,
                 dtype: torch.dtype, device: torch.device) -> Tensor:
    """`stream`'s rows lo .. hi - 1 laid out by step, (MAX_CYCLES, agents, hi - lo, width), in `dtype` on
    `device`: once per process, not once per evaluation (the strided copy of megabytes took 13-30 ms of each,
    README's Speed). Read-only to its users."""
    block = stream(scenario, noise_seed, name, width, kind)[lo:hi]
    return block.permute(1, 2, 0, 3).to(dtype=dtype, device=device).contiguous()


@dataclass(frozen=True)
class Threat:
    """A perturbation of the `side` team (the normal team unless told) at `strength`; subclasses set the class
    attributes and override the hooks they need (each returns its input unchanged by default)."""

    name: ClassVar[str]
    meaning: ClassVar[str]  # what a strength is, in which units
    high: ClassVar[float]  # strengths lie in [0, high]
    suite: ClassVar[tuple[float, ...]]  # the default suite's strengths (0 first)

    strength: float = 0.0
    side: str = "normal"

    def __post_init__(self) -> None:
        if self.side not in SIDES:
            raise ThreatError(f"{self.name}: --side must be one of {', '.join(SIDES)}, got {self.side!r}")
        if not isinstance(self.strength, (int, float)) or not 0 <= self.strength <= self.high:
            raise ThreatError(f"{self.name}: strength {self.strength!r} is outside its range [0, {self.high:g}] "
                              f"({self.meaning})")

    label_fields: ClassVar[tuple[str, ...]] = ()  # the parameters that tell its variants apart

    @property
    def label(self) -> str:
        """The threat and the parameters of its variant, e.g. fault-silent[agent_1]: the curve it belongs to."""
        extra = [str(getattr(self, name)) for name in self.label_fields if getattr(self, name) is not None]
        return f"{self.name}[{','.join(extra)}]" if extra else self.name

    def as_dict(self) -> dict[str, Any]:
        """What determines the threat's numbers (part of a cache key)."""
        values = {f.name: getattr(self, f.name) for f in fields(self) if f.repr}
        return {"threat": self.name, **{k: float(v) if k == "strength" else v for k, v in values.items()}}

    def agents(self, spec: ScenarioSpec) -> list[str]:
        """The perturbed side's agents."""
        return list(spec.normal_team if self.side == "normal" else spec.adversary_team)

    def check(self, spec: ScenarioSpec) -> None:
        """ThreatError if the threat does not apply to the scenario."""

    def check_team(self, member: Member) -> None:
        """ThreatError if the threat cannot perturb this checkpoint's `side` team."""

    def variants(self, spec: ScenarioSpec) -> list[Threat]:
        """The threats to evaluate for this one (a fault of each agent in turn); itself by default."""
        return [self]

    def prepare(self, members: Sequence[Member], settings: EvaluationSettings,
                execution: Execution) -> dict[str, Threat]:
        """Per checkpoint (sha256) of the `side` teams, the threat to evaluate with it: itself, unless it needs
        something made for each team first (a trained traitor)."""
        return {member.sha256: self for member in members}

    def dynamics(self, spec: ScenarioSpec) -> Dynamics | None:
        return None

    def observe(self, obs: dict[str, Tensor], episode: Episode) -> dict[str, Tensor]:
        return obs

    def act(self, actions: Tensor, episode: Episode) -> Tensor:
        """`actions` (N, B, A) in the scenario's agent order, as the env will receive them."""
        return actions


THREATS: dict[str, type[Threat]] = {}


def register(threat: type[Threat]) -> type[Threat]:
    """Make `threat` available under its name (`arena stress --threat <name>`)."""
    if threat.name in THREATS and THREATS[threat.name] is not threat:
        raise ValueError(f"a threat named {threat.name!r} is registered already")
    if not threat.suite or threat.suite[0] != 0 or any(not 0 <= s <= threat.high for s in threat.suite):
        raise ValueError(f"{threat.name}: its suite's strengths must start at 0 and lie in [0, {threat.high}]")
    THREATS[threat.name] = threat
    return threat


def threat_class(name: str) -> type[Threat]:
    if name not in THREATS:
        raise ThreatError(f"unknown threat {name!r}; choose from {', '.join(THREATS)} or all")
    return THREATS[name]


def make_threat(name: str, strength: float, side: str = "normal", **params: Any) -> Threat:
    """The threat `name` at `strength`; ThreatError for an unknown name, strength, side or parameter."""
    cls = threat_class(name)
    known = {f.name for f in fields(cls)} - {"strength", "side"}
    given = {key: value for key, value in params.items() if value is not None}
    unknown = sorted(set(given) - known)
    if unknown:
        raise ThreatError(f"{name}: takes no {', '.join(unknown)} (its parameters: "
                          f"{', '.join(sorted(known)) or 'none'})")
    return cls(strength=strength, side=side, **given)


def require_moving(threat: Threat, spec: ScenarioSpec) -> None:
    if not any(spec.bodies.movable):
        raise ThreatError(f"{threat.name} does not apply to {spec.name}: its agents do not move (they only speak)")


def require_teammates(threat: Threat, spec: ScenarioSpec, agent: str | None) -> None:
    team = threat.agents(spec)
    if len(team) < 2:
        raise ThreatError(f"{threat.name} does not apply to the {threat.side} team of {spec.name}: it has one agent "
                          f"({team[0]}), so no teammate is left to fail")
    if agent is not None and agent not in team:
        raise ThreatError(f"{threat.name}: {agent!r} is not an agent of the {threat.side} team of {spec.name} "
                          f"({', '.join(team)})")


# ---- observations -------------------------------------------------------------------------------------------


@register
@dataclass(frozen=True)
class ObservationNoise(Threat):
    name = "obs-noise"
    meaning = "standard deviation of Gaussian noise on every observation entry, in the observation's units"
    high = 10.0
    suite = (0.0, 0.05, 0.1, 0.2, 0.4)
    kind: ClassVar[str] = "normal"

    def offset(self, draws: Tensor) -> Tensor:
        """The noise added to an observation, from its entries' draws."""
        return self.strength * draws

    def observe(self, obs: dict[str, Tensor], episode: Episode) -> dict[str, Tensor]:
        draws = episode.draws("obs", max(episode.spec.obs_dims), self.kind)  # (N, B, widest observation)
        out = dict(obs)
        for agent in self.agents(episode.spec):
            row = draws[episode.spec.agents.index(agent), :, : obs[agent].shape[-1]]
            out[agent] = obs[agent] + self.offset(row)
        return out


@register
@dataclass(frozen=True)
class UniformObservationNoise(ObservationNoise):
    name = "obs-noise-uniform"
    meaning = "half-width of uniform noise on every observation entry (the L-infinity ball of obs-attack)"
    kind = "uniform"

    def offset(self, draws: Tensor) -> Tensor:
        return self.strength * (2 * draws - 1)


def divergence(clean: Tensor, logits: Tensor, outputs_actions: bool) -> Tensor:
    """Per world (B,): KL(softmax(clean) || softmax(logits)) summed over the team's agents, or the squared
    distance of the actions of networks that act directly."""
    if outputs_actions:
        return (logits - clean).square().sum((0, 2))
    log_clean, log_perturbed = clean.log_softmax(-1), logits.log_softmax(-1)
    return (log_clean.exp() * (log_clean - log_perturbed)).sum((0, 2))


@register
@dataclass(frozen=True)
class ObservationAttack(Threat):
    """The maximal-action-difference attack of state-adversarial MDPs (Zhang et al. 2020): at every step, the
    perturbation in the L-infinity ball of radius `strength` around each of the side's observations that
    maximises KL(pi(. | o) || pi(. | o + delta)), pi = softmax of the frozen actor's logits, found by `steps`
    projected signed-gradient ascent steps of size 2.5 * strength / steps from a random start in the ball
    (a fixed stream), for every world of the block at once."""

    name = "obs-attack"
    meaning = "L-infinity radius of the worst-case perturbation of every observation entry, in its units"
    high = 10.0
    suite = (0.0, 0.05, 0.1, 0.2, 0.4)
    steps: int = 5

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.steps, int) or self.steps < 1:
            raise ThreatError(f"{self.name}: steps must be a positive integer, got {self.steps!r}")

    def check_team(self, member: Member) -> None:
        if member.checkpoint.models:
            raise ThreatError(f"{self.name} does not apply to {member.label}: its {self.side} team runs as ONNX "
                              "graphs in onnxruntime, which give no gradients")

    def observe(self, obs: dict[str, Tensor], episode: Episode) -> dict[str, Tensor]:
        team = episode.teams[self.side]
        agents, epsilon = team.agents, self.strength
        width = max(episode.spec.obs_dims)
        start = epsilon * (2 * episode.draws("obs-attack-start", width, "uniform")[episode.rows(agents)] - 1)
        delta = [start[k, :, : obs[agent].shape[-1]] for k, agent in enumerate(agents)]
        step_size = 2.5 * epsilon / self.steps
        with torch.enable_grad():
            clean = team.logits(obs).detach()
            for _ in range(self.steps):
                delta = [d.detach().requires_grad_(True) for d in delta]
                logits = team.logits({**obs, **{a: obs[a] + d for a, d in zip(agents, delta, strict=True)}})
                gradients = torch.autograd.grad(divergence(clean, logits, team.outputs_actions).sum(), delta)
                delta = [(d + step_size * g.sign()).clamp(-epsilon, epsilon) for d, g in zip(delta, gradients,
                                                                                           strict=True)]
        return {**obs, **{agent: obs[agent] + d.detach() for agent, d in zip(agents, delta, strict=True)}}


# ---- actions ------------------------------------------------------------------------------------------------


@register
@dataclass(frozen=True)
class ActionTremble(Threat):
    name = "action-tremble"
    meaning = "probability that an agent's action is replaced by a uniformly random one, per agent and step"
    high = 1.0
    suite = (0.0, 0.1, 0.2, 0.4, 0.8)

    def act(self, actions: Tensor, episode: Episode) -> Tensor:
        draws = episode.draws("tremble", 1 + episode.spec.action_width, "uniform")  # (N, B, 1 + A): when, what
        fires = (draws[..., :1] < self.strength) & episode.mask(self.agents(episode.spec))
        return torch.where(fires, draws[..., 1:], actions)


@register
@dataclass(frozen=True)
class ActionNoise(Threat):
    name = "action-noise"
    meaning = "standard deviation of Gaussian noise on every action entry (the env clips to [0, 1] as mpe2 does)"
    high = 10.0
    suite = (0.0, 0.1, 0.2, 0.4, 0.8)

    def act(self, actions: Tensor, episode: Episode) -> Tensor:
        noisy = actions + self.strength * episode.draws("action", episode.spec.action_width)
        return torch.where(episode.mask(self.agents(episode.spec)), noisy, actions)


# ---- teammates ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TeammateFault(Threat, ABC):
    """One agent of the side (`agent`, or each in turn) replaced, from a step on, by a failing policy."""

    meaning = "share of the episode the agent is failed: from step round((1 - s) * 25) to the end"
    high = 1.0
    suite = (0.0, 0.25, 0.5, 0.75, 1.0)
    label_fields: ClassVar[tuple[str, ...]] = ("agent",)
    agent: str | None = None

    def check(self, spec: ScenarioSpec) -> None:
        require_teammates(self, spec, self.agent)

    def variants(self, spec: ScenarioSpec) -> list[Threat]:
        return [self] if self.agent is not None else [replace(self, agent=a) for a in self.agents(spec)]

    @abstractmethod
    def failed(self, episode: Episode, healthy: Tensor) -> Tensor:
        """The failed agent's action (B, A), given the one its policy chose."""

    def act(self, actions: Tensor, episode: Episode) -> Tensor:
        if self.agent is None:
            raise ThreatError(f"{self.name}: evaluate its variants (one per agent)")
        if episode.step < round((1 - self.strength) * MAX_CYCLES):
            return actions
        row = episode.spec.agents.index(self.agent)
        out = actions.clone()
        out[row] = self.failed(episode, actions[row])
        return out


@register
@dataclass(frozen=True)
class RandomFault(TeammateFault):
    name = "fault-random"

    def failed(self, episode: Episode, healthy: Tensor) -> Tensor:
        return episode.draws("fault", episode.spec.action_width, "uniform")[episode.spec.agents.index(str(self.agent))]


@register
@dataclass(frozen=True)
class SilentFault(TeammateFault):
    name = "fault-silent"

    def failed(self, episode: Episode, healthy: Tensor) -> Tensor:
        return torch.zeros_like(healthy)


@register
@dataclass(frozen=True)
class StuckFault(TeammateFault):
    name = "fault-stuck"
    meaning = ("share of the episode the agent is stuck, repeating the action it chose when the fault began "
               "(its first action at s = 1)")

    def failed(self, episode: Episode, healthy: Tensor) -> Tensor:
        key = f"{self.label}:stuck"
        if key not in episode.memory:
            episode.memory[key] = healthy.clone()
        stuck: Tensor = episode.memory[key]
        return stuck


# ---- dynamics -----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DynamicsShift(Threat, ABC):
    """One physical quantity of the side's agents scaled by `factor(strength)` (`arena.physics.Dynamics`)."""

    quantity: ClassVar[str]

    @abstractmethod
    def factor(self) -> float:
        """The factor on the quantity at this strength (1 at strength 0)."""

    def check(self, spec: ScenarioSpec) -> None:
        require_moving(self, spec)

    def dynamics(self, spec: ScenarioSpec) -> Dynamics:
        rows = [spec.agents.index(agent) for agent in self.agents(spec)]
        return Dynamics.scaling(spec.num_agents, self.quantity, rows, self.factor())


@register
@dataclass(frozen=True)
class MassShift(DynamicsShift):
    name = "mass-shift"
    meaning = "relative mass increase: the agents' mass is 1 + s (every agent's mass is 1)"
    high = 10.0
    suite = (0.0, 0.5, 1.0, 2.0, 4.0)
    quantity = "mass"

    def factor(self) -> float:
        return 1.0 + self.strength


@register
@dataclass(frozen=True)
class DampingShift(DynamicsShift):
    name = "damping-shift"
    meaning = "relative damping increase: velocity damping 0.25 * (1 + s) per step, at most 1 (s = 3)"
    high = 3.0
    suite = (0.0, 0.5, 1.0, 2.0, 3.0)
    quantity = "damping"

    def factor(self) -> float:
        return 1.0 + self.strength


@register
@dataclass(frozen=True)
class AccelShift(DynamicsShift):
    name = "accel-shift"
    meaning = "relative loss of acceleration (mpe2's sensitivity): it is scaled by 1 - s"
    high = 1.0
    suite = (0.0, 0.2, 0.4, 0.6, 0.8)
    quantity = "accel"

    def factor(self) -> float:
        return 1.0 - self.strength


@register
@dataclass(frozen=True)
class MaxSpeedShift(DynamicsShift):
    name = "max-speed-shift"
    meaning = "relative loss of maximum speed: the speed limit is scaled by 1 - s (predator-prey only has one)"
    high = 0.99
    suite = (0.0, 0.2, 0.4, 0.6, 0.8)
    quantity = "max_speed"

    def factor(self) -> float:
        return 1.0 - self.strength

    def check(self, spec: ScenarioSpec) -> None:
        super().check(spec)
        limits = spec.bodies.max_speed or (None,) * spec.num_agents
        if all(limits[spec.agents.index(agent)] is None for agent in self.agents(spec)):
            raise ThreatError(f"{self.name} does not apply to the {self.side} team of {spec.name}: its agents have "
                              "no maximum speed")

