"""Float32 rounding bounds, for comparing two float32 evaluations that may sum in different orders (torch's and
onnxruntime's kernels, which each picks per CPU): what the arithmetic allows, not what one machine's kernels
happen to give."""

from __future__ import annotations

import torch

UNIT = 2.0**-24  # float32's unit roundoff: a correctly rounded operation is off by at most this part of its result


def rounding_bound(layers: list[tuple[torch.Tensor, torch.Tensor]], obs: torch.Tensor) -> torch.Tensor:
    """How far any float32 evaluation of the MLP `layers` ((in, out) weights) can be from its exact output on
    `obs`, per element, to first order in UNIT and whatever order the kernel sums in. A layer's output is a sum of
    n = fan-in + 1 terms (the bias one), which float32 gets within gamma_n (|x| |W| + |b|), gamma_n = n u / (1 - n u)
    (Higham, Accuracy and Stability of Numerical Algorithms, 3.1); an input off by d moves it by |W|^T d more, and
    a ReLU passes the error on except from a unit that is off either way (z < -d)."""
    h = obs.double()
    bound = torch.zeros_like(h)
    for layer, (weight, bias) in enumerate(layers):
        w, b = weight.double(), bias.double()
        n = w.shape[0] + 1
        z = h @ w + b
        bound = bound @ w.abs() + n * UNIT / (1 - n * UNIT) * (h.abs() @ w.abs() + b.abs())
        if layer < len(layers) - 1:
            bound = torch.where(z < -bound, 0.0, bound)
            h = z.clamp(min=0)
    return bound


def softmax_bound(p: torch.Tensor, logit_bound: torch.Tensor) -> torch.Tensor:
    """How far two float32 softmaxes can be apart, per element, where one's logits are within `logit_bound` of the
    other's and p is one of them: log-sum-exp moves by at most the largest logit change, so log p_i by twice it;
    and each side's own rounding (subtraction, exp of 1 ulp, a sum of A terms, a division) is (A + 6) u of p."""
    return p * torch.expm1(2 * logit_bound.amax(-1, keepdim=True)) + 2 * (p.shape[-1] + 6) * UNIT


def assert_within(got: torch.Tensor, want: torch.Tensor, bound: torch.Tensor, what: str) -> None:
    excess = (got.double() - want.double()).abs() - bound
    assert (excess <= 0).all(), (f"{what}: {int((excess > 0).sum())} of {excess.numel()} elements beyond the float32 "
                                 f"rounding bound, the worst by {excess.max().item():.3g}")
