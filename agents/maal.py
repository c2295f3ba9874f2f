"""Multi-Agent Adversarial Learning (MAAL, section 4 of the M3DDPG paper), for every learner at once.

Learner i's critic Q_i takes every agent's action. MAAL replaces the inner minimisation over the other agents'
actions (Eqs. 9-10) by a gradient step on a locally linear Q (Eqs. 11-12), normalised as in Eq. 16:

    g_j = dQ_i / da_j,    eps_j = -alpha_ij * g_j / ||g_j||,    a*_j = a_j + stop_gradient(eps_j),   j != i

with ||.|| taken per sample over agent j's own action dimensions, at the released code's scale (see
`normalised`). `steps` > 1 is the paper's stated future work: K normalised steps of alpha / K each, every one
re-linearising Q at the actions reached so far.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

# tf.nn.l2_normalize's epsilon, on the squared norm: a zero gradient gives a zero perturbation, never NaN
NORM_EPSILON = 1e-12


def normalised(gradient: Tensor) -> Tensor:
    """g / ||g|| over the last dimension (one agent's action), per sample, at the released code's scale.

    The released code (dadadidodi/m3ddpg, `maddpg/trainer/maddpg.py`) normalises tf.gradients of the batch-mean
    loss -mean_b(Q), i.e. g / b for a batch of b, with tf.nn.l2_normalize: x / sqrt(max(||x||^2, 1e-12)). So its
    epsilon acts on ||g||^2 / b^2: per-sample g is scaled by 1 / sqrt(max(||g||^2, 1e-12 b^2)), which differs
    from g / ||g|| when ||g|| < 1e-6 b. The batch is the second-to-last-but-one dimension of (K, b, N, A).
    """
    batch = gradient.shape[-3]
    return gradient * torch.rsqrt(gradient.square().sum(-1, keepdim=True).clamp_min(NORM_EPSILON * batch**2))


def perturb(gradient: Callable[[Tensor], Tensor], actions: Tensor, rates: Tensor, steps: int = 1) -> Tensor:
    """Worst-case perturbed actions for every learner.

    gradient: maps actions (K, batch, N, A), learner k's view of every agent's action, to dQ_k/da of the same
    shape, per sample (learner k's Q depends only on row k). rates: (K, N), alpha_kj, zero on each learner's own
    agent (its own action is never perturbed) and for learners without MAAL. Returns a* = a + eps with eps
    carrying no gradient; gradients still flow through `actions` itself (the actor's own fresh action in Eq. 13).
    """
    step_rates = (rates / steps)[:, None, :, None]  # (K, 1, N, 1)
    base = actions.detach()
    eps = torch.zeros_like(base)
    for _ in range(steps):
        eps = eps - step_rates * normalised(gradient(base + eps))  # Eq. 16 (Eq. 12 with a fixed-norm step)
    return actions + eps
