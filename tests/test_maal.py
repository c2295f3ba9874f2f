"""MAAL (Eqs. 12-16) on its own: step sizes, direction, the untouched own action, and stop-gradient."""

from __future__ import annotations

import torch

from agents import maal

K, B, N, A = 3, 64, 3, 5


CURVATURE = torch.tensor([0.5, 1.0, 2.0, 4.0, 8.0], dtype=torch.float64)


def quadratic_q(weights: torch.Tensor):
    """Q_k(a) = sum_j <w_kj, a_kj> + 0.5 * sum(c * a_kj^2): convex, anisotropic, with gradient w + c a."""
    def q(actions: torch.Tensor) -> torch.Tensor:
        return (weights[:, None] * actions).sum((-1, -2)) + 0.5 * (CURVATURE * actions.square()).sum((-1, -2))
    return q


def quadratic_gradient(weights: torch.Tensor):
    """dQ/da of quadratic_q, per sample: what the learners' critics hand to maal.perturb."""
    return lambda actions: weights[:, None] + CURVATURE * actions


# float64 throughout: the perturbation and the formulas written out here round apart by a few float64 ulps of
# numbers of size 1 (measured 2e-16), on any CPU; 1e-12 allows that, not a wrong step. A zero rate adds an exact
# zero, so those comparisons are exact.
def setup(seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    actions = torch.rand(K, B, N, A, generator=g, dtype=torch.float64)
    weights = torch.randn(K, N, A, generator=g, dtype=torch.float64)
    rates = torch.tensor([[0.0, 0.1, 0.01], [0.1, 0.0, 0.1], [0.01, 0.1, 0.0]], dtype=torch.float64)
    return actions, weights, rates


def test_each_perturbed_action_moves_by_exactly_its_rate() -> None:
    actions, weights, rates = setup()
    perturbed = maal.perturb(quadratic_gradient(weights), actions, rates)
    moved = (perturbed - actions).norm(dim=-1)  # (K, B, N)
    torch.testing.assert_close(moved, rates[:, None, :].expand(K, B, N), rtol=0, atol=1e-12)


def test_the_learners_own_action_is_never_perturbed() -> None:
    actions, weights, rates = setup()
    perturbed = maal.perturb(quadratic_gradient(weights), actions, rates)
    for k in range(K):
        assert torch.equal(perturbed[k, :, k], actions[k, :, k])


def test_the_perturbation_points_down_the_gradient() -> None:
    actions, weights, rates = setup()
    q, dq = quadratic_q(weights), quadratic_gradient(weights)
    perturbed = maal.perturb(dq, actions, rates)
    gradient = weights[:, None] + CURVATURE * actions  # dQ/da of the quadratic
    expected = actions - rates[:, None, :, None] * gradient / gradient.norm(dim=-1, keepdim=True)
    torch.testing.assert_close(perturbed, expected, rtol=0, atol=1e-12)
    # to first order Q decreases: a small step lowers every learner's Q
    small = maal.perturb(dq, actions, rates * 1e-3)
    assert (q(small) < q(actions)).all()


def test_gradients_do_not_flow_through_the_perturbation() -> None:
    actions, weights, rates = setup()
    actions.requires_grad_(True)
    perturbed = maal.perturb(quadratic_gradient(weights), actions, rates)
    (gradient,) = torch.autograd.grad(perturbed.sum(), actions)
    assert torch.equal(gradient, torch.ones_like(actions))  # d(a + stop_gradient(eps)) / da = 1


def test_zero_rates_change_nothing_even_for_a_zero_gradient() -> None:
    actions, weights, _ = setup()
    flat = maal.perturb(torch.zeros_like, actions, torch.full((K, N), 0.1, dtype=torch.float64))
    assert torch.equal(flat, actions)  # zero gradient: zero perturbation, not NaN (tf.nn.l2_normalize)
    still = maal.perturb(quadratic_gradient(weights), actions, torch.zeros(K, N, dtype=torch.float64))
    assert torch.equal(still, actions)


def test_k_steps_of_alpha_over_k() -> None:
    actions, weights, rates = setup()
    q, dq = quadratic_q(weights), quadratic_gradient(weights)
    one = maal.perturb(dq, actions, rates, steps=1)
    four = maal.perturb(dq, actions, rates, steps=4)
    assert ((four - actions).norm(dim=-1) <= rates[:, None, :] + 1e-12).all()  # at most alpha in total
    assert not torch.allclose(one, four)
    manual = actions.clone()
    for _ in range(4):
        gradient = weights[:, None] + CURVATURE * manual
        step = (rates / 4)[:, None, :, None] * gradient / gradient.norm(dim=-1, keepdim=True)
        manual = manual - torch.where(rates[:, None, :, None] > 0, step, 0.0)
    torch.testing.assert_close(four, manual, rtol=0, atol=1e-12)
    assert (q(four) <= q(one) + 1e-9).all()  # re-linearising does at least as well on a convex Q


def test_normalisation_at_the_released_scale() -> None:
    """dadadidodi/m3ddpg: tf.nn.l2_normalize(tf.gradients(-mean_b Q, a_j), axis=1), i.e. x / sqrt(max(||x||^2,
    1e-12)) of x = -g / b, written out here as TF computes it. For per-sample gradients far below 1e-6 * b the
    epsilon caps the step below alpha, exactly as in the released code."""
    actions, weights, rates = setup()
    for scale in (1.0, 1e-5, 1e-8):  # ||g|| ~ 1, and below the released code's cut-off of 1e-6 * 64
        gradient = scale * (weights[:, None] + CURVATURE * actions)
        x = -gradient / B
        released = x / x.square().sum(-1, keepdim=True).clamp_min(1e-12).sqrt()
        expected = actions + rates[:, None, :, None] * released
        torch.testing.assert_close(maal.perturb(lambda a, g=gradient: g, actions, rates), expected, rtol=1e-12,
                                   atol=1e-15)
