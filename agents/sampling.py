"""Action sampling: the released code's Gumbel-softmax actions and the written-out softmax they use, and the
categorical samples of teams that act with discrete actions (mpe2's default), drawn from the same uniforms.

Acting, target actions, the reparameterised actor loss, evaluation and the naive mpe2 reference all draw actions
through these two functions, so they are one module that imports nothing above torch.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor


def softmax(logits: Tensor, dim: int = -1) -> Tensor:
    """softmax over the (short) action dimension, written out: on CPU, torch.softmax over a last dimension of 5 is
    slower than these three elementwise passes."""
    e = (logits - logits.amax(dim, keepdim=True)).exp()
    return e / e.sum(dim, keepdim=True)


def gumbel_perturbed(logits: Tensor, noise: torch.Generator | Tensor | None) -> Tensor:
    """logits - log(-log U), U ~ Uniform(0, 1), drawn from the generator `noise`, or `noise` itself when that is a
    tensor of logits' shape: its softmax is a Gumbel-softmax sample, its argmax a categorical sample."""
    # torch.rand is in [0, 1): u = 0 only sends that entry to probability 0, and u = 1, the one value that
    # would give NaN, never occurs
    u = noise if isinstance(noise, Tensor) else torch.rand(logits.shape, generator=noise, dtype=logits.dtype,
                                                           device=logits.device)
    return logits - torch.log(-torch.log(u))


def gumbel_softmax(logits: Tensor, noise: torch.Generator | Tensor | None, dim: int = -1) -> Tensor:
    """softmax(logits - log(-log U)), U ~ Uniform(0, 1), temperature 1, no straight-through step: the released
    code's action sample, used for acting, for target actions and (reparameterised) in the actor loss. U is drawn
    from the generator `noise`, or is `noise` itself when that is a tensor of logits' shape."""
    return softmax(gumbel_perturbed(logits, noise), dim)


def actions_of(agents: Sequence[str], outputs: Tensor, outputs_actions: bool, discrete_agents: Sequence[str],
               generator: torch.Generator | None, deterministic: bool) -> dict[str, Tensor]:
    """A team's actions, agent -> action, from its networks' outputs (K, B, A) for its K `agents`: the outputs
    themselves where the networks act directly; else, from one draw of uniforms U for the whole team,
    Gumbel-softmax samples (B, A) (softmax under `deterministic`) and, for `discrete_agents`, categorical samples
    of softmax(logits) as indices (B,): argmax(logits - log(-log U)), the Gumbel-max trick (argmax under
    `deterministic`), so a discrete agent sees the noise a Box agent in its place would."""
    if outputs_actions:
        return dict(zip(agents, outputs, strict=True))
    noisy = outputs if deterministic else gumbel_perturbed(outputs, generator)
    return {agent: row.argmax(-1) if agent in discrete_agents else action
            for agent, row, action in zip(agents, noisy, softmax(noisy), strict=True)}
