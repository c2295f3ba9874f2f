"""The team of an imported checkpoint whose actors are ONNX graphs other than plain MLPs, run by onnxruntime.

All the team's models are merged into one graph (each model once per agent it acts for, its names prefixed),
so a step of the whole batch of worlds is one onnxruntime call for the team: the evaluator's one call per step
and side (models of different ONNX versions, which cannot merge, take one call per version). Observations go
in as the models' float type, outputs come back as the evaluation's dtype on its device; onnxruntime uses as
many threads as torch has, so parallel jobs keep their share of the cores.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor

from agents.checkpoint import Checkpoint
from agents.onnx_models import read_actor
from agents.sampling import actions_of


class Copy(NamedTuple):
    """One model in the merged graph, for one agent or a side's agents."""

    input: str  # prefixed names
    output: str
    agents: list[str]  # stacked in this order for a side model
    side_model: bool
    dtype: np.dtype[Any]  # of its input


class OnnxTeam:
    """Like `agents.teams.TeamPolicy`: `agents`, `logits(obs)` (K, B, width) in `agents` order (the actions
    where `outputs_actions`), `discrete_agents` and `act(obs)`."""

    def __init__(self, checkpoint: Checkpoint, side: str = "all", dtype: torch.dtype = torch.float32,
                 device: str | torch.device = "cpu") -> None:
        import onnx
        import onnx.compose
        import onnxruntime

        self.checkpoint, self.side, self.dtype, self.device = checkpoint, side, dtype, torch.device(device)
        self.agents = checkpoint.side_agents(side)
        self.outputs_actions = checkpoint.outputs_actions(self.agents)
        self.discrete_agents = [agent for agent in self.agents if checkpoint.discrete(agent)]
        self.obs_dims = {a.name: a.obs_dim for a in checkpoint.agents}
        # (K, 1, width), where the agents' outputs differ in width
        self.width, self.padding = checkpoint.output_layout(self.agents, self.device)
        # models of one IR and opset version merge into one graph: one onnxruntime call per step for all of them
        merged: dict[tuple[object, ...], tuple[Any, list[Copy]]] = {}
        for entry in checkpoint.meta["onnx_models"]:
            side_model = entry["layout"] == "side"
            groups = ([entry["agents"]] if set(entry["agents"]) <= set(self.agents) else []) if side_model else [
                [agent] for agent in entry["agents"] if agent in self.agents]
            if not groups:
                continue
            dims = [self.obs_dims[agent] for agent in entry["agents"]]
            actor = read_actor(checkpoint.path / entry["file"], max(dims), checkpoint.output_width(entry["agents"][0]),
                               len(dims) if side_model else None, data=checkpoint.models[entry["file"]])
            model = onnx.load_model_from_string(actor.data)
            version = (model.ir_version, *sorted((o.domain or "ai.onnx", o.version) for o in model.opset_import))
            for group in groups:
                prefix = f"m{sum(len(copies) for _, copies in merged.values())}_"
                copy = onnx.compose.add_prefix(model, prefix)
                graph, copies = merged.get(version, (None, []))
                merged[version] = (copy if graph is None else onnx.compose.merge_models(graph, copy, io_map=[]),
                                   [*copies, Copy(prefix + actor.input, prefix + actor.output, group, side_model,
                                                  np.dtype(actor.dtype))])
        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = torch.get_num_threads()
        options.inter_op_num_threads = 1
        options.log_severity_level = 3  # shared batch dimension names make it warn about buffer reuse
        self.sessions = [(onnxruntime.InferenceSession(graph.SerializeToString(), options,
                                                       providers=["CPUExecutionProvider"]), copies)
                         for graph, copies in merged.values()]

    @property
    def algorithm(self) -> str:
        return self.checkpoint.algorithm(self.side) if self.side != "all" else "mixed"

    def _input(self, obs: dict[str, Tensor], copy: Copy) -> np.ndarray[Any, Any]:
        """(B, obs) for an agent's model, (B, K, obs) zero-padded to the side's widest for a side model."""
        if copy.side_model:
            width = max(self.obs_dims[agent] for agent in copy.agents)
            batch = torch.stack([torch.nn.functional.pad(obs[agent], (0, width - obs[agent].shape[-1]))
                                 for agent in copy.agents], 1)
        else:
            batch = obs[copy.agents[0]]
        return batch.detach().cpu().numpy().astype(copy.dtype, copy=False)

    def logits(self, obs: dict[str, Tensor]) -> Tensor:
        """(K, B, width) for the team's K agents (`Checkpoint.output_layout`): one onnxruntime call for all."""
        by_agent: dict[str, np.ndarray[Any, Any]] = {}
        for session, copies in self.sessions:
            results = session.run([copy.output for copy in copies], {copy.input: self._input(obs, copy)
                                                                     for copy in copies})
            for copy, result in zip(copies, results, strict=True):
                for k, agent in enumerate(copy.agents):
                    by_agent[agent] = result[:, k] if copy.side_model else result
        if self.padding is None:
            stacked = np.stack([by_agent[agent] for agent in self.agents])
            return torch.from_numpy(stacked).to(dtype=self.dtype, device=self.device)
        # agents of different widths: each one's outputs in the first entries of the widest, padding at -inf
        logits = torch.zeros(len(self.agents), len(obs[self.agents[0]]), self.width, dtype=self.dtype,
                             device=self.device)
        for k, agent in enumerate(self.agents):
            logits[k, :, : by_agent[agent].shape[-1]] = torch.from_numpy(by_agent[agent])
        return logits.masked_fill(self.padding, -math.inf)

    @torch.no_grad()
    def act(self, obs: dict[str, Tensor], generator: torch.Generator | None = None,
            deterministic: bool = False) -> dict[str, Tensor]:
        return actions_of(self.agents, self.logits(obs), self.outputs_actions, self.discrete_agents, generator,
                          deterministic)
