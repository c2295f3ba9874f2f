"""Stacked MLPs: K independent networks of one shape evaluated with batched matrix products.

All agents' actors form one ensemble and all agents' critics another, so a forward pass for every agent is a
handful of `baddbmm` calls instead of 2N small networks. Inputs are (K, batch, in_features); member k only ever
sees row k, and its parameters get gradients from its own loss only, so the ensemble trains exactly as K
separate networks would (Adam is elementwise). Members whose true input is narrower than `in_features` see
zero-padded inputs, and the weights on those zeros never receive a gradient.
"""

from __future__ import annotations

import itertools
import math

import torch
from torch import Tensor, nn


class EnsembleMLP(nn.Module):
    """K MLPs in -> hidden -> ... -> out with ReLU between layers and a linear output."""

    def __init__(self, members: int, in_features: int, hidden: tuple[int, ...], out_features: int,
                 fan_in: list[int] | None = None, generator: torch.Generator | None = None,
                 dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu") -> None:
        super().__init__()
        sizes = (in_features, *hidden, out_features)
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for layer, (fan_in_layer, fan_out) in enumerate(itertools.pairwise(sizes)):
            weight = torch.empty(members, fan_in_layer, fan_out, dtype=dtype)
            # Glorot-uniform weights and zero biases, the initialisation of the original TF code's layers; the
            # first layer uses each member's true input width, so padded members start as unpadded ones would
            true_fan_in = fan_in if layer == 0 and fan_in is not None else [fan_in_layer] * members
            for k in range(members):
                bound = math.sqrt(6.0 / (true_fan_in[k] + fan_out))
                weight[k].uniform_(-bound, bound, generator=generator)
            self.weights.append(nn.Parameter(weight.to(device)))
            self.biases.append(nn.Parameter(torch.zeros(members, 1, fan_out, dtype=dtype, device=device)))

    def forward(self, x: Tensor) -> Tensor:
        """(K, batch, in_features) -> (K, batch, out_features)."""
        last = len(self.weights) - 1
        for layer, (weight, bias) in enumerate(zip(self.weights, self.biases, strict=True)):
            if weight.shape[-1] == 1:
                # a single output (a Q value) as a product and sum: 3x faster on CPU than a one-column bmm
                x = (x * weight.transpose(1, 2)).sum(-1, keepdim=True) + bias
            else:
                x = torch.baddbmm(bias, x, weight)
            if layer < last:
                x = x.relu_()  # in place: the product's backward needs its inputs, not its output
        return x
