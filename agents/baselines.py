"""Baseline teams that were never trained, as checkpoints the arena plays like any other.

`random_checkpoint(scenario)`: every actor's weights and biases are zero, so every logit is 0 and the team's
actions are Gumbel-softmax samples at zero logits: random actions in the policies' own action space, from the
sampler the trained teams use (not uniform on the simplex), and softmax(0), the simplex's centre, under
`--deterministic`. Its agents' algorithm
is `random`, so tables and figures show it beside the trained teams. It lives in memory only (the checkpoint
loader accepts trained algorithms only); its hash is that of the weights it would write.
"""

from __future__ import annotations

import hashlib
import itertools
from pathlib import Path

import torch
from safetensors.torch import save

from agents.checkpoint import FORMAT, FORMAT_VERSION, AgentInfo, Checkpoint, checkpoint_meta
from arena.scenarios import get

RANDOM = "random"
BASELINES = (RANDOM,)


def random_checkpoint(scenario: str, hidden: tuple[int, ...] = (64, 64)) -> Checkpoint:
    spec = get(scenario)
    tensors = {}
    for agent, obs_dim in zip(spec.agents, spec.obs_dims, strict=True):
        for layer, (fan_in, fan_out) in enumerate(itertools.pairwise((obs_dim, *hidden, spec.act_dim))):
            tensors[f"actor.{agent}.{layer}.weight"] = torch.zeros(fan_in, fan_out)
            tensors[f"actor.{agent}.{layer}.bias"] = torch.zeros(fan_out)
    meta = checkpoint_meta(spec, "mpe2", dict.fromkeys(spec.agents, RANDOM), hidden, {},
                           {"baseline": "uniformly random actions: zero logits, Gumbel-softmax samples"}, 0, 0, 0.0)
    meta.update(format=FORMAT, format_version=FORMAT_VERSION,
                weights_sha256=hashlib.sha256(save(tensors)).hexdigest())
    agents = tuple(AgentInfo(agent, spec.role(agent), RANDOM, obs_dim, spec.act_dim)
                   for agent, obs_dim in zip(spec.agents, spec.obs_dims, strict=True))
    return Checkpoint(Path(f"{RANDOM}/{spec.name}"), meta, spec, agents, tuple(hidden), tensors)
