"""Action sampling: the released code's Gumbel-softmax actions and the written-out softmax they use.

Acting, target actions, the reparameterised actor loss, evaluation and the naive mpe2 reference all draw actions
through these two functions, so they are one module that imports nothing above torch.
"""

from __future__ import annotations

import torch
from torch import Tensor


def softmax(logits: Tensor, dim: int = -1) -> Tensor:
    """softmax over the (short) action dimension, written out: on CPU, torch.softmax over a last dimension of 5 is
    slower than these three elementwise passes."""
    e = (logits - logits.amax(dim, keepdim=True)).exp()
    return e / e.sum(dim, keepdim=True)


def gumbel_softmax(logits: Tensor, noise: torch.Generator | Tensor | None, dim: int = -1) -> Tensor:
    """softmax(logits - log(-log U)), U ~ Uniform(0, 1), temperature 1, no straight-through step: the released
    code's action sample, used for acting, for target actions and (reparameterised) in the actor loss. U is drawn
    from the generator `noise`, or is `noise` itself when that is a tensor of logits' shape."""
    # torch.rand is in [0, 1): u = 0 only sends that entry to probability 0, and u = 1, the one value that
    # would give NaN, never occurs
    u = noise if isinstance(noise, Tensor) else torch.rand(logits.shape, generator=noise, dtype=logits.dtype,
                                                           device=logits.device)
    return softmax(logits - torch.log(-torch.log(u)), dim)


def actions_of(outputs: Tensor, outputs_actions: bool, generator: torch.Generator | None,
               deterministic: bool) -> Tensor:
    """A team's actions from its networks' outputs: Gumbel-softmax samples or softmax of logits, or the outputs
    themselves where the networks act directly."""
    if outputs_actions:
        return outputs
    return softmax(outputs) if deterministic else gumbel_softmax(outputs, generator)
