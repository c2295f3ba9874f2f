"""The team interface: what a team is to the evaluator and the training loop, the sides a team is drawn from,
and the factory that builds one from any checkpoint.

A team is a set of a scenario's agents with one network per agent: `logits(obs)` gives the stacked outputs,
`act(obs)` the actions. Our checkpoints, imported plain MLPs and the untrained baselines (`agents.baselines`,
checkpoints of zero weights) play as stacked weights (`TeamPolicy`, here); imported ONNX graphs of any other
shape play through onnxruntime (`agents.onnx_team.OnnxTeam`, loaded only for such checkpoints). Both take their
side's agents from `Checkpoint.side_agents` and their actions from `agents.sampling.actions_of`.

An agent acts with Box actions (Gumbel-softmax samples of its logits, the paper's) or, if it is among
`discrete_agents` (an imported team trained on mpe2's discrete default), with a categorical sample of its logits
from the same noise: `act` gives that agent's action as an index (B,), which whoever steps the env turns into the
Box action mpe2 makes of it (`BatchedEnv.discrete_actions`, which follows the world's profile).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import torch
from torch import Tensor

from agents.checkpoint import SIDES, Checkpoint, CheckpointError, load_checkpoint
from agents.ensemble import EnsembleMLP
from agents.sampling import actions_of
from arena.errors import SettingsError

if TYPE_CHECKING:
    from agents.onnx_team import OnnxTeam


class Team(Protocol):
    """What the evaluator needs of a team: its agents (a subset of the scenario's) and their logits, or their
    actions where `outputs_actions` (imported networks that act directly; they are taken as they are)."""

    agents: list[str]
    outputs_actions: bool
    discrete_agents: list[str]  # those of `agents` that act with discrete actions

    def logits(self, obs: dict[str, Tensor]) -> Tensor:
        """(K, B, width) for the team's K agents, in `agents` order: the scenario's action width, or the widest
        discrete agent's Discrete(n) where that is wider (`Checkpoint.output_layout`)."""
        ...


class ActingTeam(Team, Protocol):
    """A team that also samples its own actions: what a training run's frozen members are."""

    def act(self, obs: dict[str, Tensor], generator: torch.Generator | None = None,
            deterministic: bool = False) -> dict[str, Tensor]:
        ...


def widened(logits: Tensor, width: int) -> Tensor:
    """Stacked outputs (K, B, A) laid out at `width` >= A, the entries added at -inf: teams of different widths
    (a discrete agent with more actions than its Box has entries, beside Box agents) stacked as one."""
    extra = width - logits.shape[-1]
    return torch.nn.functional.pad(logits, (0, extra), value=-math.inf) if extra else logits


class TeamPolicy:
    """The actors of one side of a checkpoint (or all its agents) as one stacked ensemble.

    `act(obs)` maps a dict agent -> (B, obs_dim) to a dict agent -> (B, act_dim) of Gumbel-softmax samples, the
    original evaluation's actions, drawn from `generator`; `deterministic=True` gives softmax(logits) instead.
    Discrete agents get indices (B,) (`agents.sampling.actions_of`). The networks of an imported team that act
    directly (`outputs_actions`) give the actions themselves.
    """

    def __init__(self, checkpoint: Checkpoint, side: str = "all", dtype: torch.dtype = torch.float32,
                 device: str | torch.device = "cpu", only: Sequence[str] | None = None) -> None:
        """`only`: these agents of the side (a traitor's teammates), in the side's order."""
        self.agents = [a for a in checkpoint.side_agents(side) if only is None or a in only]
        if not self.agents:
            raise SettingsError(f"{checkpoint.path}: no agent of its {side} side among {list(only or ())}")
        if checkpoint.models:
            raise CheckpointError(f"{checkpoint.path}: its actors are ONNX models for onnxruntime, not weights; "
                                  "take its team with agents.teams.team_policy")
        self.checkpoint = checkpoint
        self.side = side
        self.outputs_actions = checkpoint.outputs_actions(self.agents)
        self.discrete_agents = [agent for agent in self.agents if checkpoint.discrete(agent)]
        self.obs_dims = {a.name: a.obs_dim for a in checkpoint.agents}
        self.max_obs = max(self.obs_dims[agent] for agent in self.agents)
        # every agent's logits at the team's width (`Checkpoint.output_layout`), its own in the first entries
        self.width, self.padding = checkpoint.output_layout(self.agents, device)
        self.network = EnsembleMLP(len(self.agents), self.max_obs, checkpoint.hidden, self.width,
                                   dtype=dtype, device=device).requires_grad_(False)
        for k, agent in enumerate(self.agents):
            for layer, (weight, bias) in enumerate(checkpoint.layers(agent)):
                self.network.weights[layer][k].zero_()[: weight.shape[0], : weight.shape[1]] = weight.to(dtype)
                self.network.biases[layer][k].zero_()[0, : bias.shape[0]] = bias.to(dtype)

    @property
    def algorithm(self) -> str:
        return self.checkpoint.algorithm(self.side) if self.side != "all" else "mixed"

    def logits(self, obs: dict[str, Tensor]) -> Tensor:
        """(K, B, A) for the team's K agents, -inf on padding; differentiable in the observations (the weights
        are not)."""
        padded = torch.stack([torch.nn.functional.pad(obs[agent], (0, self.max_obs - obs[agent].shape[-1]))
                              for agent in self.agents])
        logits = self.network(padded)
        return logits if self.padding is None else logits.masked_fill(self.padding, -math.inf)

    @torch.no_grad()
    def act(self, obs: dict[str, Tensor], generator: torch.Generator | None = None,
            deterministic: bool = False) -> dict[str, Tensor]:
        return actions_of(self.agents, self.logits(obs), self.outputs_actions, self.discrete_agents, generator,
                          deterministic)


class Lineup:
    """Agents of several teams playing as one (a traitor among its frozen teammates, a training run's frozen
    teammates beside its frozen opponents): their outputs stacked and their actions merged, in the order given.
    The parts' networks must all give logits or all give actions."""

    def __init__(self, *parts: Team) -> None:
        kinds = {part.outputs_actions for part in parts}
        if len(kinds) != 1:
            raise SettingsError("a lineup needs teams whose networks all give logits or all give actions")
        self.parts = parts
        self.agents = [agent for part in parts for agent in part.agents]
        self.discrete_agents = [agent for part in parts for agent in part.discrete_agents]
        self.outputs_actions = kinds.pop()

    def logits(self, obs: dict[str, Tensor]) -> Tensor:
        parts = [part.logits(obs) for part in self.parts]
        return torch.cat([widened(part, max(p.shape[-1] for p in parts)) for part in parts])

    @torch.no_grad()
    def act(self, obs: dict[str, Tensor], generator: torch.Generator | None = None,
            deterministic: bool = False) -> dict[str, Tensor]:
        """Each part's actions in turn, drawn from one generator."""
        return actions_of(self.agents, self.logits(obs), self.outputs_actions, self.discrete_agents, generator,
                          deterministic)


class Seated:
    """Some of a team's agents, playing only their seats (a partner's agent beside another team's in a
    cooperative cross-play cell): the team's outputs for those agents, in the team's order."""

    def __init__(self, team: Team, agents: Sequence[str]) -> None:
        self.rows = [k for k, agent in enumerate(team.agents) if agent in agents]
        if len(self.rows) != len(set(agents)):
            raise SettingsError(f"a team of {team.agents} cannot play the seats {list(agents)}")
        self.team, self.outputs_actions = team, team.outputs_actions
        self.agents = [team.agents[k] for k in self.rows]
        self.discrete_agents = [agent for agent in self.agents if agent in team.discrete_agents]

    def logits(self, obs: dict[str, Tensor]) -> Tensor:
        return self.team.logits(obs)[self.rows]


class NoTeam:
    """The adversary side of a cooperative scenario, which has none: no agents, no outputs."""

    outputs_actions = False

    def __init__(self, act_dim: int) -> None:
        self.agents: list[str] = []
        self.discrete_agents: list[str] = []
        self.act_dim = act_dim

    def logits(self, obs: dict[str, Tensor]) -> Tensor:
        first = next(iter(obs.values()))
        return first.new_zeros(0, first.shape[0], self.act_dim)


def team_policy(checkpoint: Checkpoint, side: str = "all", dtype: torch.dtype = torch.float32,
                device: str | torch.device = "cpu") -> TeamPolicy | OnnxTeam:
    """The team of any checkpoint: stacked weights (ours, imported plain MLPs, the baselines) as a TeamPolicy,
    imported ONNX models of other graphs as an `agents.onnx_team.OnnxTeam` run by onnxruntime."""
    if checkpoint.models:
        from agents.onnx_team import OnnxTeam  # onnxruntime loads only for such teams

        return OnnxTeam(checkpoint, side, dtype, device)
    return TeamPolicy(checkpoint, side, dtype, device)


def load_policy(path: str | Path, side: str = "all", dtype: torch.dtype = torch.float32,
                device: str | torch.device = "cpu") -> TeamPolicy | OnnxTeam:
    """A checkpoint's normal team, adversary team or all agents (validated on load), as `team_policy` makes it."""
    return team_policy(load_checkpoint(path), side, dtype, device)


__all__ = ["SIDES", "ActingTeam", "Lineup", "NoTeam", "Seated", "Team", "TeamPolicy", "load_policy", "team_policy"]
