"""Stacked MLPs: K independent networks of one shape evaluated with batched matrix products, and their gradients
written out by hand.

All agents' actors form one ensemble and all agents' critics another, so a forward pass for every agent is a
handful of `baddbmm` calls instead of 2N small networks. Inputs are (K, batch, in_features); member k only ever
sees row k, and its parameters get gradients from its own loss only, so the ensemble trains exactly as K
separate networks would (Adam is elementwise). Members whose true input is narrower than `in_features` see
zero-padded inputs, and the weights on those zeros never receive a gradient.

The learners' update round is the hot path of training, so its backward passes are explicit products here
rather than autograd's: no graph is recorded, the products take the layouts that are fast on CPU, and callers
compute only the input gradients they use (the critics' action columns, never their observation columns).
`tests/test_learner.py` checks every gradient, and whole update rounds, against autograd.
"""

from __future__ import annotations

import itertools
import math

import torch
from torch import Tensor, nn

# below this many output columns a product runs faster on CPU with the weight stored output-major
NARROW = 16


def bmm(a: Tensor, b: Tensor, one_by_one: bool = False) -> Tensor:
    """torch.bmm, or with `one_by_one` one product per member: a lone run of a single member (a disruptor) gets
    bmm's batch-of-one kernels, which round differently from the batched ones (a one-row product, for one),
    so a stack of such runs calls them member by member to equal its lone runs."""
    if one_by_one and a.shape[0] > 1:
        return torch.cat([torch.bmm(a[k:k + 1], b[k:k + 1]) for k in range(a.shape[0])])
    return torch.bmm(a, b)


def baddbmm(bias: Tensor, a: Tensor, b: Tensor, one_by_one: bool = False) -> Tensor:
    """torch.baddbmm, or with `one_by_one` one product per member (see `bmm`); bias (K or 1, rows, columns)."""
    if one_by_one and a.shape[0] > 1:
        bias = bias.expand(a.shape[0], *bias.shape[1:])
        return torch.cat([torch.baddbmm(bias[k:k + 1], a[k:k + 1], b[k:k + 1]) for k in range(a.shape[0])])
    return torch.baddbmm(bias, a, b)


def linear(x: Tensor, weight: Tensor, bias: Tensor, one_by_one: bool = False) -> Tensor:
    """bias + x @ weight for (K, batch, in) inputs, (K, in, out) weights and (K, 1, out) biases."""
    if weight.shape[-1] == 1:  # a single output (a Q value): a product and a sum is faster than a bmm
        return (x * weight.transpose(1, 2)).sum(-1, keepdim=True) + bias
    if weight.shape[-1] < NARROW:
        weight = weight.transpose(1, 2).contiguous().transpose(1, 2)
    return baddbmm(bias, x, weight, one_by_one)


def input_gradient(grad: Tensor, weight: Tensor, one_by_one: bool = False) -> Tensor:
    """grad @ weight^T, the gradient of a layer's inputs from the gradient of its outputs."""
    if weight.shape[-1] == 1:  # an outer product: broadcasting is faster than a bmm with one inner column
        return grad * weight.transpose(1, 2)
    return bmm(grad, weight.transpose(1, 2), one_by_one)


def weight_gradient(x: Tensor, grad: Tensor, one_by_one: bool = False) -> Tensor:
    """x^T @ grad, the gradient of a (K, in, out) weight whose layer saw inputs x and got output gradients grad."""
    if grad.shape[-1] < NARROW:  # (grad^T x)^T: the narrow side as the product's rows is faster on CPU
        return bmm(grad.transpose(1, 2), x, one_by_one).transpose(1, 2).contiguous()
    return bmm(x.transpose(1, 2), grad, one_by_one)


def relu_backward(grad: Tensor, output: Tensor) -> Tensor:
    """grad where the ReLU's output is positive, else 0; one fused pass (torch.where with a scalar is ~20x slower)."""
    return torch.ops.aten.threshold_backward(grad, output, 0)


class EnsembleMLP(nn.Module):
    """K MLPs in -> hidden -> ... -> out with ReLU between layers and a linear output; `one_by_one`: every
    product member by member (see `bmm`)."""

    one_by_one = False

    def __init__(self, members: int, in_features: int, hidden: tuple[int, ...], out_features: int,
                 fan_in: list[int] | None = None, generator: torch.Generator | None = None,
                 dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu",
                 fan_out: list[int] | None = None) -> None:
        super().__init__()
        sizes = (in_features, *hidden, out_features)
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        last = len(sizes) - 2
        for layer, (fan_in_layer, fan_out_layer) in enumerate(itertools.pairwise(sizes)):
            weight = torch.empty(members, fan_in_layer, fan_out_layer, dtype=dtype)
            # Glorot-uniform weights and zero biases, the initialisation of the original TF code's layers; the
            # first layer uses each member's true input width and the output layer its true output width (the
            # rest of its columns, padding, are zero), so padded members start as unpadded ones would
            true_fan_in = fan_in if layer == 0 and fan_in is not None else [fan_in_layer] * members
            true_fan_out = fan_out if layer == last and fan_out is not None else [fan_out_layer] * members
            for k in range(members):
                bound = math.sqrt(6.0 / (true_fan_in[k] + true_fan_out[k]))
                weight[k].uniform_(-bound, bound, generator=generator)
                weight[k, :, true_fan_out[k]:] = 0.0
            self.weights.append(nn.Parameter(weight.to(device)))
            self.biases.append(nn.Parameter(torch.zeros(members, 1, fan_out_layer, dtype=dtype, device=device)))

    @classmethod
    def concatenate(cls, parts: list[EnsembleMLP]) -> EnsembleMLP:
        """One ensemble of every part's members, in order (parts of one layer shape); a single part is itself."""
        if len(parts) == 1:
            return parts[0]
        stacked = cls.__new__(cls)
        nn.Module.__init__(stacked)
        layers = zip(*(p.weights for p in parts), strict=True), zip(*(p.biases for p in parts), strict=True)
        stacked.weights, stacked.biases = (nn.ParameterList([torch.cat(x).detach() for x in xs]) for xs in layers)
        return stacked

    def members(self, rows: slice) -> EnsembleMLP:
        """Members `rows` as an ensemble of their own that shares this one's memory, so it follows its training
        (for evaluation: no gradients reach it)."""
        part = type(self).__new__(type(self))
        nn.Module.__init__(part)
        part.weights, part.biases = (nn.ParameterList([nn.Parameter(p.detach()[rows], requires_grad=False)
                                                       for p in params]) for params in (self.weights, self.biases))
        return part

    def forward(self, x: Tensor, feature_major: bool = False) -> Tensor:
        """(K, batch, in_features) -> (K, batch, out_features), or (K, out_features, batch) if feature_major."""
        return self.from_first_layer(linear(x, self.weights[0], self.biases[0], self.one_by_one), feature_major)[0]

    def from_first_layer(self, pre_activation: Tensor, feature_major: bool = False) -> tuple[Tensor, list[Tensor]]:
        """The network from its first layer's pre-activation (K, batch, hidden[0]), which it overwrites, on: the
        output, and the ReLU outputs that `backward` needs. Callers that build the first layer themselves (the
        critics, whose first layer is split into observation and action columns) start here.

        feature_major=True gives the output as (K, out_features, batch): for a narrow output (5 action logits)
        the layout in which work along the features, a softmax, vectorises over the batch.
        """
        hidden = [pre_activation.relu_()]
        for weight, bias in zip(self.weights[1:-1], self.biases[1:-1], strict=True):
            hidden.append(linear(hidden[-1], weight, bias, self.one_by_one).relu_())
        weight, bias = self.weights[-1], self.biases[-1]
        if feature_major:  # W^T copied: with both operands transposed views CPU bmm takes a path ~12x slower
            return baddbmm(bias.transpose(1, 2), weight.transpose(1, 2).contiguous(), hidden[-1].transpose(1, 2),
                           self.one_by_one), hidden
        return linear(hidden[-1], weight, bias, self.one_by_one), hidden

    def backward(self, hidden: list[Tensor], grad: Tensor,
                 feature_major: bool = False) -> tuple[list[Tensor], list[Tensor], Tensor]:
        """Back from output gradients (K, batch, out), or (K, out, batch) if feature_major, through every layer
        but the first: the gradients of weights[1:] and biases[1:], and of the first layer's pre-activation."""
        last = len(self.weights) - 1
        if feature_major:  # the output layer in the transposed layout, then the usual one
            weight_grads = [bmm(grad, hidden[-1], self.one_by_one).transpose(1, 2).contiguous()]
            bias_grads = [grad.sum(2).unsqueeze(1)]
            grad = relu_backward(bmm(grad.transpose(1, 2), self.weights[last].transpose(1, 2), self.one_by_one),
                                 hidden[-1])
            last -= 1
        else:
            weight_grads, bias_grads = [], []
        for layer in range(last, 0, -1):
            weight_grads.append(weight_gradient(hidden[layer - 1], grad, self.one_by_one))
            bias_grads.append(grad.sum(1, keepdim=True))
            grad = relu_backward(input_gradient(grad, self.weights[layer], self.one_by_one), hidden[layer - 1])
        return weight_grads[::-1], bias_grads[::-1], grad

    def gradients(self, x: Tensor, hidden: list[Tensor], grad: Tensor, feature_major: bool = False) -> list[Tensor]:
        """Every parameter's gradient, in `parameters()` order, for inputs x and output gradients grad."""
        weight_grads, bias_grads, first = self.backward(hidden, grad, feature_major)
        return [weight_gradient(x, first, self.one_by_one), *weight_grads, first.sum(1, keepdim=True), *bias_grads]
