"""Team policies loaded from checkpoints: observations in, actions out, outside any training code."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import torch
from torch import Tensor

from agents.checkpoint import Checkpoint, CheckpointError, load_checkpoint
from agents.ensemble import EnsembleMLP
from agents.sampling import gumbel_softmax, softmax

if TYPE_CHECKING:
    from agents.onnx_team import OnnxTeam

SIDES = ("normal", "adversary", "all")


class TeamPolicy:
    """The actors of one side of a checkpoint (or all its agents) as one stacked ensemble.

    `act(obs)` maps a dict agent -> (B, obs_dim) to a dict agent -> (B, act_dim) of Gumbel-softmax samples, the
    original evaluation's actions, drawn from `generator`; `deterministic=True` gives softmax(logits) instead.
    The networks of an imported team that act directly (`outputs_actions`) give the actions themselves.
    """

    def __init__(self, checkpoint: Checkpoint, side: str = "all", dtype: torch.dtype = torch.float32,
                 device: str | torch.device = "cpu") -> None:
        if side not in SIDES:
            raise ValueError(f"side must be one of {', '.join(SIDES)}, got {side!r}")
        if checkpoint.models:
            raise CheckpointError(f"{checkpoint.path}: its actors are ONNX models for onnxruntime, not weights; "
                                  "take its team with agents.policy.team_policy")
        self.checkpoint = checkpoint
        self.side = side
        self.agents = [a.name for a in checkpoint.agents if side == "all" or a.role == side]
        self.outputs_actions = checkpoint.outputs_actions(self.agents)
        self.obs_dims = {a.name: a.obs_dim for a in checkpoint.agents}
        self.max_obs = max(self.obs_dims[agent] for agent in self.agents)
        self.network = EnsembleMLP(len(self.agents), self.max_obs, checkpoint.hidden, checkpoint.spec.act_dim,
                                   dtype=dtype, device=device).requires_grad_(False)
        for k, agent in enumerate(self.agents):
            for layer, (weight, bias) in enumerate(checkpoint.layers(agent)):
                self.network.weights[layer][k].zero_()[: weight.shape[0]] = weight.to(dtype)
                self.network.biases[layer][k, 0] = bias.to(dtype)

    @property
    def algorithm(self) -> str:
        return self.checkpoint.algorithm(self.side) if self.side != "all" else "mixed"

    def logits(self, obs: dict[str, Tensor]) -> Tensor:
        """(K, B, act_dim) for the team's K agents."""
        padded = torch.stack([torch.nn.functional.pad(obs[agent], (0, self.max_obs - obs[agent].shape[-1]))
                              for agent in self.agents])
        return self.network(padded)

    @torch.no_grad()
    def act(self, obs: dict[str, Tensor], generator: torch.Generator | None = None,
            deterministic: bool = False) -> dict[str, Tensor]:
        return dict(zip(self.agents, actions_of(self.logits(obs), self.outputs_actions, generator, deterministic),
                        strict=True))


def actions_of(outputs: Tensor, outputs_actions: bool, generator: torch.Generator | None,
               deterministic: bool) -> Tensor:
    """A team's actions from its networks' outputs: Gumbel-softmax samples or softmax of logits, or the outputs
    themselves where the networks act directly."""
    if outputs_actions:
        return outputs
    return softmax(outputs) if deterministic else gumbel_softmax(outputs, generator)


def team_policy(checkpoint: Checkpoint, side: str = "all", dtype: torch.dtype = torch.float32,
                device: str | torch.device = "cpu") -> TeamPolicy | OnnxTeam:
    """The team of any checkpoint: stacked weights (ours, and imported plain MLPs) as a TeamPolicy, imported
    ONNX models of other graphs as an `agents.onnx_team.OnnxTeam` run by onnxruntime."""
    if checkpoint.models:
        from agents.onnx_team import OnnxTeam  # onnxruntime loads only for such teams

        return OnnxTeam(checkpoint, side, dtype, device)
    return TeamPolicy(checkpoint, side, dtype, device)


def load_policy(path: str | Path, side: str = "all", dtype: torch.dtype = torch.float32,
                device: str | torch.device = "cpu") -> TeamPolicy | OnnxTeam:
    """A checkpoint's normal team, adversary team or all agents (validated on load), as `team_policy` makes it."""
    return team_policy(load_checkpoint(path), side, dtype, device)
