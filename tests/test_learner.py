"""The learners' numerics: ensembles equal separate networks, DDPG critics are local, gradient clipping is
per agent and variable, Gumbel-softmax samples, and how the MAAL variants differ from MADDPG."""

from __future__ import annotations

import pytest
import torch
from torch.nn import functional

from agents.ensemble import EnsembleMLP, linear
from agents.learner import Hyperparameters, Learner, clip_per_member
from agents.replay import Batch, ReplayBuffer
from agents.sampling import gumbel_softmax
from arena.scenarios import get


def make_learner(algorithms: str | dict[str, str], scenario: str = "predator-prey", **hp) -> Learner:
    spec = get(scenario)
    algos = algorithms if isinstance(algorithms, dict) else dict.fromkeys(spec.agents, algorithms)
    return Learner(spec, algos, Hyperparameters(batch_size=64, **hp), torch.Generator().manual_seed(0))


def filled_replay(learner: Learner, n: int = 2000) -> ReplayBuffer:
    spec = learner.spec
    g = torch.Generator().manual_seed(1)
    replay = ReplayBuffer(n, spec.num_agents, learner.max_obs, spec.act_dim)
    obs = torch.randn(n, spec.num_agents, learner.max_obs, generator=g) * learner_pad(learner)
    next_obs = torch.randn(n, spec.num_agents, learner.max_obs, generator=g) * learner_pad(learner)
    actions = torch.softmax(torch.randn(n, spec.num_agents, spec.act_dim, generator=g), -1)
    replay.add(Batch(obs, actions, torch.randn(n, spec.num_agents, generator=g), next_obs))
    return replay


def learner_pad(learner: Learner) -> torch.Tensor:
    pad = torch.zeros(learner.spec.num_agents, learner.max_obs)
    for i, dim in enumerate(learner.spec.obs_dims):
        pad[i, :dim] = 1.0
    return pad


def parameters(learner: Learner) -> list[torch.Tensor]:
    return [p.detach().clone() for module in (learner.actors, learner.critics, learner.target_actors,
                                              learner.target_critics) for p in module.parameters()]


def run_rounds(learner: Learner, replay: ReplayBuffer, rounds: int = 3) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(2)
    for _ in range(rounds):
        learner.update(replay, g)
    return parameters(learner)


def test_ensemble_member_equals_a_separate_mlp() -> None:
    ensemble = EnsembleMLP(3, 10, (8, 8), 4, generator=torch.Generator().manual_seed(0))
    x = torch.randn(3, 5, 10)
    out = ensemble(x)
    for k in range(3):
        h = x[k]
        for layer, (w, b) in enumerate(zip(ensemble.weights, ensemble.biases, strict=True)):
            h = h @ w[k] + b[k, 0]
            h = torch.relu(h) if layer < 2 else h
        torch.testing.assert_close(out[k], h)


def test_ensemble_members_learn_independently() -> None:
    ensemble = EnsembleMLP(3, 4, (8,), 2, generator=torch.Generator().manual_seed(0))
    loss = ensemble(torch.randn(3, 6, 4))[1].square().sum()  # a loss of member 1 only
    grads = torch.autograd.grad(loss, list(ensemble.parameters()))
    for grad in grads:
        assert grad[0].abs().sum() == 0 and grad[2].abs().sum() == 0 and grad[1].abs().sum() > 0


def test_ddpg_critics_are_local() -> None:
    spec = get("physical-deception")
    learner = make_learner({"adversary_0": "ddpg", "agent_0": "maddpg", "agent_1": "ddpg"}, "physical-deception")
    g = torch.Generator().manual_seed(0)
    obs = torch.randn(3, 16, 3, learner.max_obs, generator=g)
    actions = torch.rand(3, 16, 3, spec.act_dim, generator=g)
    q = learner.q(learner.critics, obs, actions)
    changed_obs, changed_actions = obs.clone(), actions.clone()
    changed_obs[:, :, 1] += 1.0  # agent_0's observation and action change
    changed_actions[:, :, 1] += 1.0
    q2 = learner.q(learner.critics, changed_obs, changed_actions)
    assert torch.equal(q[0], q2[0]) and torch.equal(q[2], q2[2])  # the DDPG critics never see agent_0
    assert not torch.equal(q[1], q2[1])  # the centralised one does


def test_clip_per_member_is_tf_clip_by_norm() -> None:
    grads = [torch.tensor([[3.0, 4.0], [0.03, 0.04]]), torch.tensor([[[1.0]], [[-2.0]]])]
    clipped = clip_per_member(grads, 0.5)
    torch.testing.assert_close(clipped[0], torch.tensor([[0.3, 0.4], [0.03, 0.04]]))  # only the large row
    torch.testing.assert_close(clipped[1], torch.tensor([[[0.5]], [[-0.5]]]))


def test_gumbel_softmax_samples_the_softmax_categorical() -> None:
    logits = torch.tensor([[1.0, 0.0, -1.0, 2.0, 0.5]]).expand(200_000, -1)
    samples = gumbel_softmax(logits, torch.Generator().manual_seed(0))
    torch.testing.assert_close(samples.sum(-1), torch.ones(200_000))
    assert (samples >= 0).all()
    frequencies = torch.bincount(samples.argmax(-1), minlength=5).double() / 200_000
    torch.testing.assert_close(frequencies, torch.softmax(logits[0].double(), 0), atol=5e-3, rtol=0)


def test_m3ddpg_with_zero_rates_is_maddpg_bit_for_bit() -> None:
    maddpg = make_learner("maddpg")
    m3ddpg = make_learner("m3ddpg", alpha=0.0, alpha_team=0.0)
    replay = filled_replay(maddpg)
    for a, b in zip(run_rounds(maddpg, replay), run_rounds(m3ddpg, replay), strict=True):
        assert torch.equal(a, b)


def test_m3ddpg_departs_from_maddpg() -> None:
    replay = filled_replay(make_learner("maddpg"))
    base = run_rounds(make_learner("maddpg"), replay)
    minimax = run_rounds(make_learner("m3ddpg", alpha=0.1), replay)
    assert not all(torch.equal(a, b) for a, b in zip(base, minimax, strict=True))


def test_maal_rates_of_the_two_variants() -> None:
    spec = get("predator-prey")  # three predators (normal) and the prey (adversary)
    paper = make_learner("m3ddpg", alpha=0.1, alpha_team=0.001)
    reference = make_learner("m3ddpg", alpha=0.1, alpha_team=0.001, maal_variant="reference-code")
    team = torch.tensor([spec.role(a) == "normal" for a in spec.agents])
    same_team = team[:, None] == team[None, :]
    eye = torch.eye(4, dtype=torch.bool)
    expected = torch.where(eye, 0.0, torch.where(same_team, 0.001, 0.1))
    torch.testing.assert_close(paper.critic_rates, expected)
    torch.testing.assert_close(paper.actor_rates, expected)
    torch.testing.assert_close(reference.critic_rates, torch.where(eye, 0.0, 0.1))  # teammates get alpha too
    assert (reference.actor_rates == 0).all()  # the released actor ignores its perturbed Q
    mixed = make_learner({"adversary_0": "m3ddpg", "adversary_1": "maddpg", "adversary_2": "ddpg",
                          "agent_0": "m3ddpg"}, alpha=0.1)
    assert (mixed.critic_rates[1:3] == 0).all() and (mixed.critic_rates[0] > 0).sum() == 3


def test_reference_code_acts_only_through_the_critic_target() -> None:
    """Zero the critic-target perturbation: the reference-code variant is then MADDPG, the paper's is not."""
    replay = filled_replay(make_learner("maddpg"))
    base = run_rounds(make_learner("maddpg"), replay)
    reference = make_learner("m3ddpg", alpha=0.1, maal_variant="reference-code")
    reference.critic_rates.zero_()
    paper = make_learner("m3ddpg", alpha=0.1)
    paper.critic_rates = torch.zeros_like(paper.critic_rates)
    assert all(torch.equal(a, b) for a, b in zip(base, run_rounds(reference, replay), strict=True))
    assert not all(torch.equal(a, b) for a, b in zip(base, run_rounds(paper, replay), strict=True))


def test_an_update_round_improves_the_critic_fit() -> None:
    learner = make_learner("maddpg", lr_critic=1e-2)
    replay = filled_replay(learner)
    g = torch.Generator().manual_seed(3)
    first = learner.update(replay, g)["critic_loss"].mean()
    for _ in range(60):
        last = learner.update(replay, g)["critic_loss"].mean()
    assert last < first


def test_targets_follow_by_polyak_averaging() -> None:
    learner = make_learner("maddpg", tau=0.25)
    before_target = [p.clone() for p in learner.target_actors.parameters()]
    learner.update(filled_replay(learner), torch.Generator().manual_seed(0))
    for old, new, online in zip(before_target, learner.target_actors.parameters(), learner.actors.parameters(),
                                strict=True):
        torch.testing.assert_close(new, 0.75 * old + 0.25 * online)


@pytest.mark.parametrize("field", ["batch_size", "lr_actor", "maal_steps"])
def test_bad_hyperparameters(field: str) -> None:
    with pytest.raises(ValueError, match=field.replace("_", "-")):
        Hyperparameters(**{field: 0})
    with pytest.raises(ValueError, match="MAAL variant"):
        Hyperparameters(maal_variant="other")
    with pytest.raises(ValueError, match="unknown algorithm"):
        make_learner("td3")



# ---- the explicit gradients against autograd ----------------------------------------------------------------


def test_ensemble_gradients_equal_autograd() -> None:
    for out in (1, 5, 32):  # the single-output, narrow and wide layouts of agents.ensemble, and feature-major
        ensemble = EnsembleMLP(3, 10, (8, 6), out, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
        x = torch.randn(3, 7, 10, dtype=torch.float64)
        upstream = torch.randn(3, 7, out, dtype=torch.float64)
        expected = torch.autograd.grad((ensemble(x) * upstream).sum(), list(ensemble.parameters()))
        with torch.no_grad():
            output, hidden = ensemble.from_first_layer(linear(x, ensemble.weights[0], ensemble.biases[0]))
            actual = ensemble.gradients(x, hidden, upstream)
            output_t, hidden_t = ensemble.from_first_layer(linear(x, ensemble.weights[0], ensemble.biases[0]),
                                                           feature_major=True)
            actual_t = ensemble.gradients(x, hidden_t, upstream.transpose(1, 2), feature_major=True)
        torch.testing.assert_close(output, ensemble(x))
        torch.testing.assert_close(output_t, output.transpose(1, 2))
        for a, t, e in zip(actual, actual_t, expected, strict=True):
            torch.testing.assert_close(a, e, rtol=1e-12, atol=1e-12)
            torch.testing.assert_close(t, e, rtol=1e-12, atol=1e-12)


def autograd_round(learner: Learner, replay: ReplayBuffer, generator: torch.Generator) -> None:
    """One update round written plainly with autograd, drawing the same random numbers in the same order as
    Learner.update (which keeps them feature-major): the oracle for its explicit gradients."""
    hp, n, b = learner.hp, learner.spec.num_agents, learner.hp.batch_size

    def forward(network: EnsembleMLP, x: torch.Tensor) -> torch.Tensor:
        for layer, (weight, bias) in enumerate(zip(network.weights, network.biases, strict=True)):
            x = x @ weight + bias
            x = x.relu() if layer < len(network.weights) - 1 else x
        return x

    def q(critics: EnsembleMLP, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        x = torch.cat((obs.flatten(2), actions.flatten(2)), -1)
        if learner.critic_mask is not None:
            x = x * learner.critic_mask.transpose(1, 2)
        return forward(critics, x)[..., 0]

    def perturb(critics: EnsembleMLP, obs: torch.Tensor, actions: torch.Tensor, rates: torch.Tensor) -> torch.Tensor:
        eps = torch.zeros_like(actions)
        for _ in range(hp.maal_steps):
            point = (actions.detach() + eps).requires_grad_(True)
            (gradient,) = torch.autograd.grad(q(critics, obs, point).sum(), point)
            eps = eps - (rates / hp.maal_steps)[:, None, :, None] * functional.normalize(gradient, dim=-1, eps=1e-12)
        return actions + eps

    def step(optimizer: torch.optim.Optimizer, network: EnsembleMLP, loss: torch.Tensor) -> None:
        params = list(network.parameters())
        for param, grad in zip(params, clip_per_member(list(torch.autograd.grad(loss, params)), hp.grad_clip),
                               strict=True):
            param.grad = grad
        optimizer.step()

    act = learner.spec.act_dim
    batch = replay.split(replay.sample((n, b), generator))
    next_uniform = torch.rand((n, act, n * b), generator=generator, dtype=learner.dtype).transpose(1, 2)
    own_uniform = torch.rand((n, act, b), generator=generator, dtype=learner.dtype).transpose(1, 2)
    rewards = batch.rewards.diagonal(dim1=0, dim2=2).T
    next_logits = forward(learner.target_actors, batch.next_obs.flatten(0, 1).transpose(0, 1))
    next_actions = gumbel_softmax(next_logits, next_uniform).view(n, n, b, -1).permute(1, 2, 0, 3).detach()
    if learner.critic_maal:
        next_actions = perturb(learner.target_critics, batch.next_obs, next_actions, learner.critic_rates)
    target = (rewards + hp.gamma * q(learner.target_critics, batch.next_obs, next_actions)).detach()
    step(learner.critic_optimizer, learner.critics,
         (q(learner.critics, batch.obs, batch.actions) - target).square().mean(1).sum())
    logits = forward(learner.actors, batch.obs.diagonal(dim1=0, dim2=2).permute(2, 0, 1))
    own = gumbel_softmax(logits, own_uniform)
    eye = torch.eye(n, dtype=torch.bool)[:, None, :, None]
    actions = torch.where(eye, own[:, :, None], batch.actions)
    if learner.actor_maal:
        actions = perturb(learner.critics, batch.obs, actions, learner.actor_rates)
    step(learner.actor_optimizer, learner.actors,
         (-q(learner.critics, batch.obs, actions).mean(1) + hp.actor_reg * logits.square().mean((1, 2))).sum())
    with torch.no_grad():
        for target_net, online in ((learner.target_critics, learner.critics), (learner.target_actors, learner.actors)):
            for t, p in zip(target_net.parameters(), online.parameters(), strict=True):
                t.lerp_(p, hp.tau)


@pytest.mark.parametrize(("scenario", "algorithms", "hp"), [
    ("predator-prey", "maddpg", {}),
    ("predator-prey", "m3ddpg", {"alpha": 0.1, "alpha_team": 0.01}),
    ("predator-prey", "m3ddpg", {"alpha": 0.1, "maal_variant": "reference-code"}),
    ("keep-away", "m3ddpg", {"alpha": 0.05, "maal_steps": 3}),
    ("covert-communication", "ddpg", {}),
    ("physical-deception", {"adversary_0": "ddpg", "agent_0": "maddpg", "agent_1": "m3ddpg"}, {"alpha": 0.1}),
])
def test_update_round_equals_autograd(scenario: str, algorithms: str | dict[str, str], hp: dict) -> None:
    """Three update rounds with the explicit gradients equal three written with autograd, in float64, for every
    algorithm and MAAL variant (predator-prey's prey has a narrower observation: padding is covered)."""
    spec = get(scenario)
    algos = algorithms if isinstance(algorithms, dict) else dict.fromkeys(spec.agents, algorithms)
    learners = [Learner(spec, algos, Hyperparameters(batch_size=64, **hp), torch.Generator().manual_seed(0),
                        dtype=torch.float64) for _ in range(2)]
    replay = filled_replay(learners[0]).rows.double()
    buffer = ReplayBuffer(replay.shape[0], spec.num_agents, learners[0].max_obs, spec.act_dim, dtype=torch.float64)
    buffer.add(buffer.split(replay))
    explicit, oracle = torch.Generator().manual_seed(5), torch.Generator().manual_seed(5)
    for _ in range(3):
        learners[0].update(buffer, explicit)
        autograd_round(learners[1], buffer, oracle)
    for a, b in zip(parameters(learners[0]), parameters(learners[1]), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-9, atol=1e-11)


def test_compiled_update_round_matches_eager() -> None:
    """`compile=True` (torch.compile of the gradients and the Adam step) gives the eager round's parameters to
    float32 rounding: the same random numbers, the same algorithm."""
    spec = get("keep-away")
    hp = Hyperparameters(batch_size=64, alpha=0.1)
    learners = [Learner(spec, dict.fromkeys(spec.agents, "m3ddpg"), hp, torch.Generator().manual_seed(0),
                        compile=compiled) for compiled in (False, True)]
    replay = filled_replay(learners[0])
    results = [run_rounds(learner, replay) for learner in learners]
    for eager, compiled in zip(*results, strict=True):
        torch.testing.assert_close(compiled, eager, rtol=1e-4, atol=1e-5)
