"""The learners' numerics: ensembles equal separate networks, DDPG critics are local, gradient clipping is
per agent and variable, Gumbel-softmax samples, and how the MAAL variants differ from MADDPG."""

from __future__ import annotations

import copy

import pytest
import torch

from agents import maal
from agents.ensemble import EnsembleMLP, linear
from agents.learner import Hyperparameters, Learner, clip_per_member
from agents.replay import Batch, ReplayBuffer
from agents.sampling import gumbel_softmax
from arena.scenarios import get
from tests.rounding import assert_within, rounding_bound


def make_learner(algorithms: str | dict[str, str], scenario: str = "predator-prey",
                 dtype: torch.dtype = torch.float32, **hp) -> Learner:
    spec = get(scenario)
    algos = algorithms if isinstance(algorithms, dict) else dict.fromkeys(spec.agents, algorithms)
    return Learner(spec, algos, Hyperparameters(batch_size=64, **hp), torch.Generator().manual_seed(0), dtype=dtype)


def filled_replay(learner: Learner, n: int = 2000) -> ReplayBuffer:
    spec = learner.spec
    g = torch.Generator().manual_seed(1)
    replay = ReplayBuffer(n, spec.num_agents, learner.max_obs, spec.act_dim, dtype=learner.dtype)
    obs = torch.randn(n, spec.num_agents, learner.max_obs, generator=g) * learner_pad(learner)
    next_obs = torch.randn(n, spec.num_agents, learner.max_obs, generator=g) * learner_pad(learner)
    actions = torch.softmax(torch.randn(n, spec.num_agents, spec.act_dim, generator=g), -1)
    rewards = torch.randn(n, spec.num_agents, generator=g)
    replay.add(Batch(*(x.to(learner.dtype) for x in (obs, actions, rewards, next_obs))))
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
        layers = [(w[k], b[k, 0]) for w, b in zip(ensemble.weights, ensemble.biases, strict=True)]
        for layer, (w, b) in enumerate(layers):
            h = h @ w + b
            h = torch.relu(h) if layer < 2 else h
        # baddbmm against mm: two float32 kernels, each picked per CPU, so within twice the rounding bound
        with torch.no_grad():
            assert_within(out[k], h, 2 * rounding_bound(layers, x[k]), f"member {k}")


def test_ensemble_members_learn_independently() -> None:
    ensemble = EnsembleMLP(3, 4, (8,), 2, generator=torch.Generator().manual_seed(0))
    loss = ensemble(torch.randn(3, 6, 4))[1].square().sum()  # a loss of member 1 only
    grads = torch.autograd.grad(loss, list(ensemble.parameters()))
    for grad in grads:
        assert grad[0].abs().sum() == 0 and grad[2].abs().sum() == 0 and grad[1].abs().sum() > 0


@pytest.mark.parametrize("scenario", ["physical-deception", "predator-prey"])
def test_each_ddpg_critic_sees_its_own_observation_and_action_and_nothing_else(scenario: str) -> None:
    """Lowe et al. 2017's DDPG baseline is Q_i(o_i, a_i). After some update rounds (so masked weights would have
    moved if their gradients leaked), each DDPG critic's Q changes with its own observation and its own action
    and with no other agent's; the centralised critics beside them change with every agent's."""
    spec = get(scenario)
    algos = {agent: "ddpg" if i % 2 == 0 else "maddpg" for i, agent in enumerate(spec.agents)}
    learner = make_learner(algos, scenario)
    run_rounds(learner, filled_replay(learner), rounds=2)
    g = torch.Generator().manual_seed(0)
    n = spec.num_agents
    obs = torch.randn(n, 16, n, learner.max_obs, generator=g) * learner_pad(learner)
    actions = torch.rand(n, 16, n, spec.act_dim, generator=g)
    q = learner.q(learner.critics, obs, actions)
    for j in range(n):
        for what in ("obs", "action"):
            changed_obs, changed_actions = obs.clone(), actions.clone()
            if what == "obs":
                changed_obs[:, :, j, :spec.obs_dims[j]] += 1.0
            else:
                changed_actions[:, :, j] += 0.5
            # exact: an input a DDPG critic must not see meets weights that are exactly zero, adding +0 to its
            # sums in whatever order a kernel takes them
            changed = learner.q(learner.critics, changed_obs, changed_actions) != q  # (K, b)
            for i, algo in enumerate(learner.algorithms):
                sees = algo != "ddpg" or i == j
                assert bool(changed[i].all()) if sees else not bool(changed[i].any()), (algo, i, what, j)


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
    # bit for bit: a zero perturbation leaves the actions exactly as they were, and both then run the same code on
    # the same shapes on one machine
    for a, b in zip(run_rounds(maddpg, replay), run_rounds(m3ddpg, replay), strict=True):
        assert torch.equal(a, b)


def test_each_perturbation_lowers_q_by_the_first_order_amount() -> None:
    """For a fixed critic, MAAL moves each other agent's action by its rate down that learner's Q gradient, so
    Q_i drops by sum_j alpha_ij ||dQ_i/da_j|| to first order (exactly, where no ReLU changes side)."""
    learner = make_learner("m3ddpg", alpha=1e-3, alpha_team=1e-4, dtype=torch.float64)
    spec, n = learner.spec, learner.spec.num_agents
    g = torch.Generator().manual_seed(0)
    obs = torch.randn(n, 256, n, learner.max_obs, generator=g, dtype=torch.float64) * learner_pad(learner)
    actions = torch.softmax(torch.randn(n, 256, n, spec.act_dim, generator=g, dtype=torch.float64), -1)
    critics = learner.critics_at(learner.critics, obs)
    rates = oracle_rates(learner)[1]
    perturbed = maal.perturb(critics.action_gradient, actions, rates)
    point = actions.clone().requires_grad_(True)
    (gradient,) = torch.autograd.grad(oracle_q(learner, learner.critics, obs, point).sum(), point)
    drop = oracle_q(learner, learner.critics, obs, actions) - oracle_q(learner, learner.critics, obs, perturbed)
    first_order = (rates[:, None, :] * gradient.norm(dim=-1)).sum(-1)  # (K, b)
    assert (drop > 0).all()
    exact = ((drop / first_order - 1).abs() < 1e-9).double().mean()
    assert exact > 0.95  # the rest are samples whose step crosses a ReLU kink
    for i in range(n):  # every other agent's action moved by exactly its rate, its own not at all
        torch.testing.assert_close((perturbed - actions)[i].norm(dim=-1), rates[i].expand(256, n), rtol=1e-9,
                                   atol=1e-15)


@pytest.mark.parametrize("variant", ["paper", "reference-code"])
def test_the_actor_gradient_is_taken_at_the_perturbed_point(variant: str) -> None:
    """Eq. 13: the actor's gradient is that of -Q at (own fresh sample, others' actions + eps). The paper variant
    equals autograd at the perturbed point and not at the unperturbed one; the released code's equals the
    unperturbed one (its actor loss ignores the perturbed Q)."""
    learner = make_learner("m3ddpg", alpha=0.1, alpha_team=0.01, maal_variant=variant, dtype=torch.float64)
    replay = filled_replay(learner)
    n, b, act = learner.spec.num_agents, learner.hp.batch_size, learner.spec.act_dim
    g = torch.Generator().manual_seed(4)
    batch = replay.split(replay.sample((n, b), g))
    own_uniform = torch.rand((n, act, b), generator=g, dtype=torch.float64)
    with torch.no_grad():
        explicit, _ = learner.actor_gradients(batch, own_uniform)
    params = list(learner.actors.parameters())
    oracle = {flag: clip_per_member(list(torch.autograd.grad(
        oracle_actor_loss(learner, batch, own_uniform.transpose(1, 2), perturbed=flag), params)), 0.5)
        for flag in (True, False)}
    for mine, expected in zip(explicit, oracle[variant == "paper"], strict=True):
        torch.testing.assert_close(mine, expected, rtol=1e-9, atol=1e-12)
    if variant == "paper":  # and the perturbation matters: the unperturbed gradient is another one
        assert any((mine - other).abs().max() > 1e-6 for mine, other in zip(explicit, oracle[False], strict=True))


def test_reference_code_acts_only_through_the_critic_target() -> None:
    """Zero the critic-target perturbation: the reference-code variant is then MADDPG, the paper's is not."""
    replay = filled_replay(make_learner("maddpg"))
    base = run_rounds(make_learner("maddpg"), replay)
    reference = make_learner("m3ddpg", alpha=0.1, maal_variant="reference-code")
    reference.part("m3ddpg").critic_rates.zero_()
    paper = make_learner("m3ddpg", alpha=0.1)
    paper.part("m3ddpg").critic_rates = torch.zeros_like(paper.part("m3ddpg").critic_rates)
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
    """Every target actor and target critic moves to (1 - tau) target + tau online after the round's steps."""
    learner = make_learner("m3ddpg", tau=0.25)
    pairs = ((learner.target_actors, learner.actors), (learner.target_critics, learner.critics))
    before = [[p.clone() for p in target.parameters()] for target, _ in pairs]
    learner.update(filled_replay(learner), torch.Generator().manual_seed(0))
    for old_params, (target, online) in zip(before, pairs, strict=True):
        for old, new, now in zip(old_params, target.parameters(), online.parameters(), strict=True):
            # lerp against the formula: elementwise, a few float32 ulps of values under 1 apart at most
            torch.testing.assert_close(new, 0.75 * old + 0.25 * now)


def test_targets_start_independent_or_as_copies() -> None:
    """Both released code bases create the target networks with their own random initialisation (no initial
    copy); `target_init="copy"` starts them as copies. Either way the online networks are the same draws."""
    independent, copied = make_learner("maddpg"), make_learner("maddpg", target_init="copy")
    for online, target, online_copy, target_copy in (
            (independent.actors, independent.target_actors, copied.actors, copied.target_actors),
            (independent.critics, independent.target_critics, copied.critics, copied.target_critics)):
        for p, pc, tc in zip(online.parameters(), online_copy.parameters(), target_copy.parameters(), strict=True):
            assert torch.equal(p, pc) and torch.equal(pc, tc)
        for p, t in zip(online.weights, target.weights, strict=True):  # biases start at zero in both
            assert not torch.equal(p, t)
            torch.testing.assert_close(t.abs().amax((1, 2)), p.abs().amax((1, 2)), rtol=0.1, atol=0)  # same bound


def test_actor_and_critic_rates_are_separate_tensors() -> None:
    learner = make_learner("m3ddpg", alpha=0.1)
    learner.part("m3ddpg").actor_rates.zero_()
    assert learner.part("m3ddpg").critic_rates.any()


def test_maal_rates_are_the_papers() -> None:
    """The learners' rates against the paper's teams written out (not the scenario's own roles)."""
    for scenario in NORMAL_TEAMS:
        for variant in ("paper", "reference-code"):
            learner = make_learner("m3ddpg", scenario, alpha=0.1, alpha_team=0.001, maal_variant=variant)
            critic, actor = oracle_rates(learner)
            torch.testing.assert_close(learner.part("m3ddpg").critic_rates, critic, rtol=0, atol=0)
            torch.testing.assert_close(learner.part("m3ddpg").actor_rates, actor, rtol=0, atol=0)
    mixed = make_learner({"adversary_0": "m3ddpg", "adversary_1": "maddpg", "adversary_2": "ddpg",
                          "agent_0": "m3ddpg"}, alpha=0.1)
    torch.testing.assert_close(mixed.part("m3ddpg").critic_rates, oracle_rates(mixed)[0], rtol=0, atol=0)
    assert (mixed.part("m3ddpg").critic_rates[1:3] == 0).all() and (mixed.part("m3ddpg").critic_rates[0] > 0).sum() == 3


@pytest.mark.parametrize("field", ["batch_size", "lr_actor", "maal_steps"])
def test_bad_hyperparameters(field: str) -> None:
    with pytest.raises(ValueError, match=field.replace("_", "-")):
        Hyperparameters(**{field: 0})
    with pytest.raises(ValueError, match="MAAL variant"):
        Hyperparameters(maal_variant="other")
    with pytest.raises(ValueError, match="unknown algorithm"):
        make_learner("td3")



# ---- the explicit gradients against autograd ----------------------------------------------------------------
# In float64 on one machine, but through different code (explicit products, autograd's own), so they round
# differently, and differently per CPU: a few float64 ulps per operation. Measured, every tolerance below is at
# least 100x what rounding does (update rounds: 1.5e-13 against 1e-9 relative and 1e-11 absolute).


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


# The paper's teams, written out (section 5 and the scenario descriptions: each scenario has one adversary; in
# predator-prey the three slower predators are the normal agents and the prey is the adversary). The oracle
# builds MAAL's rates and DDPG's local inputs from these, never from the learner's own settings.
NORMAL_TEAMS = {
    "covert-communication": {"alice_0", "bob_0"},
    "keep-away": {"agent_0"},
    "physical-deception": {"agent_0", "agent_1"},
    "predator-prey": {"adversary_0", "adversary_1", "adversary_2"},
    "cooperative-navigation": {"agent_0", "agent_1", "agent_2"},  # mpe2's simple_spread: no adversary
    "cooperative-communication": {"speaker_0", "listener_0"},  # simple_speaker_listener: no adversary
    "world-communication": {"leadadversary_0", "adversary_0", "adversary_1", "adversary_2"},
}


def oracle_rates(learner: Learner) -> tuple[torch.Tensor, torch.Tensor]:
    """(critic rates, actor rates), (K, N): Eqs. 13-14 with alpha for opponents and alpha_team for teammates in
    the paper variant; the released code's in `reference-code` (critic: every other agent alpha; actor: none).
    With no adversary (a cooperative scenario) every other agent is the minimisation's, as Eq. 6 writes it: alpha."""
    spec, hp = learner.spec, learner.hp
    normal = NORMAL_TEAMS[spec.name]
    cooperative = normal == set(spec.agents)
    critic = torch.zeros(spec.num_agents, spec.num_agents, dtype=learner.dtype)
    actor = torch.zeros_like(critic)
    for i, (learner_agent, algo) in enumerate(zip(spec.agents, learner.algorithms, strict=True)):
        for j, agent in enumerate(spec.agents):
            if algo != "m3ddpg" or i == j:
                continue
            opponent = cooperative or (learner_agent in normal) != (agent in normal)
            if hp.maal_variant == "paper":
                critic[i, j] = actor[i, j] = hp.alpha if opponent else hp.alpha_team
            else:
                critic[i, j] = hp.alpha
    return critic, actor


def oracle_inputs(learner: Learner, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """Critic inputs (K, b, N * max_obs + N * A): everything for a centralised critic; for a DDPG learner only
    its own observation and its own action (Lowe et al. 2017's DDPG baseline, the released code's local_q_func),
    every other column zero."""
    keep_obs = torch.ones(obs.shape[0], 1, obs.shape[2], 1, dtype=obs.dtype)
    keep_act = torch.ones(obs.shape[0], 1, obs.shape[2], 1, dtype=obs.dtype)
    for i, algo in enumerate(learner.algorithms):
        if algo == "ddpg":
            keep_obs[i], keep_act[i] = 0.0, 0.0
            keep_obs[i, 0, i], keep_act[i, 0, i] = 1.0, 1.0
    return torch.cat(((obs * keep_obs).flatten(2), (actions * keep_act).flatten(2)), -1)


def forward(network: EnsembleMLP, x: torch.Tensor) -> torch.Tensor:
    for layer, (weight, bias) in enumerate(zip(network.weights, network.biases, strict=True)):
        x = x @ weight + bias
        x = x.relu() if layer < len(network.weights) - 1 else x
    return x


def oracle_q(learner: Learner, critics: EnsembleMLP, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    return forward(critics, oracle_inputs(learner, obs, actions))[..., 0]


def oracle_perturb(learner: Learner, critics: EnsembleMLP, obs: torch.Tensor, actions: torch.Tensor,
                   rates: torch.Tensor) -> torch.Tensor:
    """MAAL as dadadidodi/m3ddpg writes it: tf.gradients of the batch-mean loss -mean(Q) with respect to each
    agent's action, tf.nn.l2_normalize'd over that action (x / sqrt(max(sum x^2, 1e-12))), stop-gradient, times
    the rate, added to every other agent's action; `maal_steps` such steps of rate / steps."""
    steps = learner.hp.maal_steps
    eps = torch.zeros_like(actions)
    for _ in range(steps):
        point = (actions.detach() + eps).requires_grad_(True)
        (ascent,) = torch.autograd.grad(-oracle_q(learner, critics, obs, point).mean(1).sum(), point)
        unit = ascent / ascent.square().sum(-1, keepdim=True).clamp_min(1e-12).sqrt()
        eps = eps + (rates / steps)[:, None, :, None] * unit
    return actions + eps.detach()


def oracle_actor_loss(learner: Learner, batch: Batch, own_uniform: torch.Tensor, perturbed: bool = True
                      ) -> torch.Tensor:
    """Eq. 13 for every learner: -mean Q at (fresh own sample, the others' buffer actions + MAAL perturbation)
    plus the released code's 1e-3 * mean(logits^2); own_uniform (K, b, A)."""
    n = learner.spec.num_agents
    logits = forward(learner.actors, batch.obs.diagonal(dim1=0, dim2=2).permute(2, 0, 1))
    own = gumbel_softmax(logits, own_uniform)
    eye = torch.eye(n, dtype=torch.bool)[:, None, :, None]
    actions = torch.where(eye, own[:, :, None], batch.actions)
    rates = oracle_rates(learner)[1]
    if perturbed and rates.any():
        actions = oracle_perturb(learner, learner.critics, batch.obs, actions, rates)
    q = oracle_q(learner, learner.critics, batch.obs, actions)
    return (-q.mean(1) + learner.hp.actor_reg * logits.square().mean((1, 2))).sum()


def autograd_round(learner: Learner, replay: ReplayBuffer, generator: torch.Generator) -> None:
    """One update round written plainly with autograd from the paper and the released code, drawing the same
    random numbers in the same order as Learner.update (which keeps them feature-major): the oracle for its
    explicit gradients. It reads no rate, mask or schedule of the learner's, only its networks and optimisers."""
    hp, n, b = learner.hp, learner.spec.num_agents, learner.hp.batch_size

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
    # Eq. 14: target actions are Gumbel samples of the target actors, perturbed against the target critic
    next_logits = forward(learner.target_actors, batch.next_obs.flatten(0, 1).transpose(0, 1))
    next_actions = gumbel_softmax(next_logits, next_uniform).view(n, n, b, -1).permute(1, 2, 0, 3).detach()
    critic_rates = oracle_rates(learner)[0]
    if critic_rates.any():
        next_actions = oracle_perturb(learner, learner.target_critics, batch.next_obs, next_actions, critic_rates)
    target = (rewards + hp.gamma * oracle_q(learner, learner.target_critics, batch.next_obs, next_actions)).detach()
    step(learner.critic_optimizer, learner.critics,
         (oracle_q(learner, learner.critics, batch.obs, batch.actions) - target).square().mean(1).sum())
    step(learner.actor_optimizer, learner.actors, oracle_actor_loss(learner, batch, own_uniform))
    with torch.no_grad():
        for target_net, online in ((learner.target_critics, learner.critics), (learner.target_actors, learner.actors)):
            for t, p in zip(target_net.parameters(), online.parameters(), strict=True):
                t.lerp_(p, hp.tau)  # Polyak: (1 - tau) t + tau p


@pytest.mark.parametrize(("scenario", "algorithms", "hp"), [
    ("predator-prey", "maddpg", {}),
    ("predator-prey", "m3ddpg", {"alpha": 0.1, "alpha_team": 0.01}),
    ("predator-prey", "m3ddpg", {"alpha": 0.1, "maal_variant": "reference-code"}),
    ("keep-away", "m3ddpg", {"alpha": 0.05, "maal_steps": 3}),
    ("covert-communication", "ddpg", {}),
    ("physical-deception", {"adversary_0": "ddpg", "agent_0": "maddpg", "agent_1": "m3ddpg"}, {"alpha": 0.1}),
    ("cooperative-navigation", "maddpg", {}),
    ("cooperative-navigation", "m3ddpg", {"alpha": 0.1, "alpha_team": 0.01}),
    ("cooperative-navigation", "m3ddpg", {"alpha": 0.1, "maal_variant": "reference-code"}),
    ("cooperative-navigation", "ddpg", {}),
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
    # inductor's code sums and fuses in its own orders, per CPU; after three float32 rounds the parameters here
    # differ by 8e-7 at most, 40x below what is allowed
    for eager, compiled in zip(*results, strict=True):
        torch.testing.assert_close(compiled, eager, rtol=1e-4, atol=1e-5)


def released_order_round(start: Learner, replay: ReplayBuffer, seed: int) -> list[torch.Tensor]:
    """One update round in the released code's order: agent after agent, each one's target networks moved right
    after its own steps, so agent i's critic target already sees the moved target actors of agents 0..i-1.

    Learner i's steps touch only row i (its own critic and actor), so the round is emulated exactly with the
    learner itself: for each i, a copy of the starting learner whose target-actor rows j < i are moved as agent
    j's steps left them, one simultaneous round, and its row i kept."""
    n, tau = start.spec.num_agents, start.hp.tau
    moved_actors = [p.detach().clone() for p in start.target_actors.parameters()]
    rows: list[list[torch.Tensor]] = []
    for i in range(n):
        learner = copy.deepcopy(start)
        with torch.no_grad():
            for target, moved in zip(learner.target_actors.parameters(), moved_actors, strict=True):
                target[:i] = moved[:i]
        learner.update(replay, torch.Generator().manual_seed(seed))
        with torch.no_grad():
            for moved, online, target in zip(moved_actors, learner.actors.parameters(),
                                             start.target_actors.parameters(), strict=True):
                moved[i] = target[i].lerp(online[i], tau)
        rows.append([p[i] for p in parameters(learner)])
    return [torch.stack(per_agent) for per_agent in zip(*rows, strict=True)]


@pytest.mark.parametrize("algo", ["maddpg", "m3ddpg"])
def test_simultaneous_updates_against_the_released_agent_by_agent_order(algo: str) -> None:
    """This project updates every agent from the same pre-round parameters (Algorithm 1 as written); the released
    code steps agents one after another. How far apart one round of each leaves the parameters, per agent, as the
    norm of the difference over the norm of the round's own change (predator-prey, float64, the paper's tau):

    - on the very first round, when the target networks are fresh independent draws: none for the first agent,
      at most 0.06% for the predators' critics and 2% for the prey's (the last agent, which sees three moved
      target actors); the prey's first actor step differs by 8% (MADDPG) to 13% (M3DDPG);
    - after 200 rounds: at most 0.06% for every critic and 0.001% for every actor.
    """
    start = make_learner(algo, alpha=0.01, dtype=torch.float64)
    replay = filled_replay(start)
    bounds = {0: (0.15, 0.03), 200: (1e-4, 1e-3)}  # warm-up rounds: (actors, critics)
    warm_up = torch.Generator().manual_seed(1)
    done = 0
    for rounds, (actor_bound, critic_bound) in bounds.items():
        for _ in range(rounds - done):
            start.update(replay, warm_up)
        done = rounds
        before = parameters(start)
        simultaneous = copy.deepcopy(start)
        simultaneous.update(replay, torch.Generator().manual_seed(9))
        together, in_order = parameters(simultaneous), released_order_round(start, replay, 9)
        per_module = len(before) // 4  # parameters() lists actors, critics, target actors, target critics
        for module, bound in ((0, actor_bound), (1, critic_bound)):
            part = slice(module * per_module, (module + 1) * per_module)
            change = sum((a - b).flatten(1).square().sum(1) for a, b in zip(together[part], before[part], strict=True))
            gap = sum((a - b).flatten(1).square().sum(1) for a, b in zip(together[part], in_order[part], strict=True))
            relative = (gap / change).sqrt()
            # the first agent's round is the same computation in both orders (up to the last bits of Adam's
            # first, sign-like step on near-zero gradients)
            assert relative[0] < 1e-6 and (relative[1:] > 1e-7).all() and (relative < bound).all(), relative.tolist()


# ---- agents of different action widths -------------------------------------------------------------------------


class UnpaddedOracle:
    """Every agent's actor and critic as a network of its own true widths (no padding anywhere), started from a
    padded learner's real weights, stepped with autograd and Adams of their own: what a mixed-width learner's
    rows must equal. Agent j's action is its own a_j entries; a critic reads every agent's observation (as the
    replay stores it) and every agent's own action, side by side."""

    def __init__(self, learner: Learner) -> None:
        spec, hp = learner.spec, learner.hp
        self.learner, self.widths = learner, list(spec.act_dims)
        n, a, obs = spec.num_agents, spec.action_width, learner.max_obs
        real = torch.cat([torch.ones(n * obs, dtype=torch.bool)]
                         + [torch.arange(a) < width for width in self.widths])  # the critic's real input rows
        self.nets = {}
        for name in ("actors", "critics", "target_actors", "target_critics"):
            ensemble, per_agent = getattr(learner, name), []
            for i in range(n):
                layers = []
                for layer, (weight, bias) in enumerate(zip(ensemble.weights, ensemble.biases, strict=True)):
                    w, b = weight[i].detach().clone(), bias[i, 0].detach().clone()
                    if name.endswith("actors") and layer == 0:
                        w = w[: spec.obs_dims[i]]
                    if name.endswith("actors") and layer == len(ensemble.weights) - 1:
                        w, b = w[:, : self.widths[i]], b[: self.widths[i]]
                    if name.endswith("critics") and layer == 0:
                        w = w[real]
                    layers.append((w.requires_grad_(True), b.requires_grad_(True)))
                per_agent.append(layers)
            self.nets[name] = per_agent
        self.adams = {name: [torch.optim.Adam([p for layer in agent for p in layer], lr=lr)
                             for agent in self.nets[name]]
                      for name, lr in (("actors", hp.lr_actor), ("critics", hp.lr_critic))}

    @staticmethod
    def run(layers: list, x: torch.Tensor) -> torch.Tensor:
        for k, (w, b) in enumerate(layers):
            x = x @ w + b
            x = x.relu() if k < len(layers) - 1 else x
        return x

    def logits(self, name: str, i: int, obs: torch.Tensor) -> torch.Tensor:
        return self.run(self.nets[name][i], obs[..., : self.learner.spec.obs_dims[i]])

    def q(self, name: str, k: int, obs: torch.Tensor, actions: list[torch.Tensor]) -> torch.Tensor:
        """Learner k's Q at obs (b, N, max_obs) and each agent's own action (b, a_j); a DDPG learner reads only
        its own observation and action."""
        ddpg = self.learner.algorithms[k] == "ddpg"
        keep = [not ddpg or j == k for j in range(len(actions))]
        obs = obs * torch.tensor(keep, dtype=obs.dtype)[:, None]
        parts = [obs.flatten(1)] + [act if kept else act * 0 for act, kept in zip(actions, keep, strict=True)]
        return self.run(self.nets[name][k], torch.cat(parts, -1))[:, 0]

    def perturb(self, name: str, k: int, obs: torch.Tensor, actions: list[torch.Tensor], rates: torch.Tensor
                ) -> list[torch.Tensor]:
        steps = self.learner.hp.maal_steps
        eps = [torch.zeros_like(act) for act in actions]
        for _ in range(steps):
            point = [(act.detach() + e).requires_grad_(True) for act, e in zip(actions, eps, strict=True)]
            grads = torch.autograd.grad(-self.q(name, k, obs, point).mean(), point)
            eps = [e + (rates[k, j] / steps) * g / g.square().sum(-1, keepdim=True).clamp_min(1e-12).sqrt()
                   for j, (e, g) in enumerate(zip(eps, grads, strict=True))]
        return [act + e.detach() for act, e in zip(actions, eps, strict=True)]

    def step(self, name: str, k: int, loss: torch.Tensor) -> None:
        params = [p for layer in self.nets[name][k] for p in layer]
        grads = torch.autograd.grad(loss, params)
        for param, grad in zip(params, grads, strict=True):  # tf.clip_by_norm per variable
            param.grad = grad * (self.learner.hp.grad_clip / grad.norm().clamp_min(self.learner.hp.grad_clip))
        self.adams[name][k].step()

    def round(self, replay: ReplayBuffer, generator: torch.Generator) -> None:
        """Learner.update's round, drawing its random numbers in its order; each agent uses the first a_j
        entries of its noise."""
        learner, hp = self.learner, self.learner.hp
        n, b, a, widths = learner.spec.num_agents, hp.batch_size, learner.spec.action_width, self.widths
        batch = replay.split(replay.sample((n, b), generator))
        next_uniform = torch.rand((n, a, n * b), generator=generator, dtype=learner.dtype)
        own_uniform = torch.rand((n, a, b), generator=generator, dtype=learner.dtype)
        critic_rates, actor_rates = oracle_rates(learner)
        for k in range(n):  # critic k on learner k's minibatch
            next_actions = [gumbel_softmax(self.logits("target_actors", j, batch.next_obs[k, :, j]),
                                           next_uniform[j, : widths[j], k * b:(k + 1) * b].T).detach()
                            for j in range(n)]
            if critic_rates[k].any():
                next_actions = self.perturb("target_critics", k, batch.next_obs[k], next_actions, critic_rates)
            target = batch.rewards[k, :, k] + hp.gamma * self.q("target_critics", k, batch.next_obs[k], next_actions)
            buffer = [batch.actions[k, :, j, : widths[j]] for j in range(n)]
            self.step("critics", k, (self.q("critics", k, batch.obs[k], buffer) - target.detach()).square().mean())
        for k in range(n):  # actor k, under the critics as they stepped
            logits = self.logits("actors", k, batch.obs[k, :, k])
            actions = [batch.actions[k, :, j, : widths[j]] for j in range(n)]
            actions[k] = gumbel_softmax(logits, own_uniform[k, : widths[k]].T)
            if actor_rates[k].any():
                actions = self.perturb("critics", k, batch.obs[k], actions, actor_rates)
            loss = -self.q("critics", k, batch.obs[k], actions).mean() + hp.actor_reg * logits.square().mean()
            self.step("actors", k, loss)
        with torch.no_grad():
            for target, online in (("target_critics", "critics"), ("target_actors", "actors")):
                for t_agent, o_agent in zip(self.nets[target], self.nets[online], strict=True):
                    for t_layer, o_layer in zip(t_agent, o_agent, strict=True):
                        for t, o in zip(t_layer, o_layer, strict=True):
                            t.lerp_(o, hp.tau)


def mixed_replay(learner: Learner, n: int = 600) -> ReplayBuffer:
    """Random transitions in the padded layout: each agent's action a softmax over its own entries, 0 beyond."""
    spec, g = learner.spec, torch.Generator().manual_seed(1)
    a = spec.action_width
    padding = torch.arange(a) >= torch.tensor(spec.act_dims)[:, None]
    replay = ReplayBuffer(n, spec.num_agents, learner.max_obs, a, dtype=learner.dtype)
    obs, next_obs = (torch.randn(n, spec.num_agents, learner.max_obs, generator=g, dtype=learner.dtype)
                     * learner_pad(learner).to(learner.dtype) for _ in range(2))
    actions = torch.softmax(torch.randn(n, spec.num_agents, a, generator=g, dtype=learner.dtype)
                            .masked_fill(padding, -torch.inf), -1)
    replay.add(Batch(obs, actions, torch.randn(n, spec.num_agents, generator=g, dtype=learner.dtype), next_obs))
    return replay


@pytest.mark.parametrize(("scenario", "algorithms", "hp"), [
    ("cooperative-communication", "m3ddpg", {"alpha": 0.1}),
    ("world-communication", {"leadadversary_0": "m3ddpg", "adversary_0": "maddpg", "adversary_1": "ddpg",
                             "adversary_2": "m3ddpg", "agent_0": "m3ddpg", "agent_1": "maddpg"},
     {"alpha": 0.1, "alpha_team": 0.01, "maal_steps": 2}),
])
def test_a_mixed_width_update_round_equals_unpadded_networks(scenario: str, algorithms: str | dict[str, str],
                                                             hp: dict) -> None:
    """Agents of different Box widths, laid out at the widest: two update rounds of the padded learner equal
    autograd on networks of each agent's own widths (float64), and nothing on the padding ever moves: the
    actors' padded output columns stay 0 and the critics' first-layer rows on padded actions keep their values."""
    spec = get(scenario)
    algos = algorithms if isinstance(algorithms, dict) else dict.fromkeys(spec.agents, algorithms)
    learner = Learner(spec, algos, Hyperparameters(batch_size=32, hidden=(16, 16), **hp),
                      torch.Generator().manual_seed(0), dtype=torch.float64)
    oracle = UnpaddedOracle(learner)
    replay = mixed_replay(learner)
    critic_rows = learner.critics.weights[0].detach().clone()
    explicit, plain = torch.Generator().manual_seed(5), torch.Generator().manual_seed(5)
    for _ in range(2):
        learner.update(replay, explicit)
        oracle.round(replay, plain)
    fresh = UnpaddedOracle(learner)  # the learner's real weights, sliced as the oracle's were at the start
    for name in oracle.nets:
        for mine, expected in zip(fresh.nets[name], oracle.nets[name], strict=True):
            for (w, b), (w_o, b_o) in zip(mine, expected, strict=True):
                torch.testing.assert_close(w, w_o, rtol=1e-9, atol=1e-11)
                torch.testing.assert_close(b, b_o, rtol=1e-9, atol=1e-11)
    n, a = spec.num_agents, spec.action_width
    padding = torch.arange(a) >= torch.tensor(spec.act_dims)[:, None]  # (N, A)
    for actors in (learner.actors, learner.target_actors):
        assert (actors.weights[-1].transpose(1, 2)[padding] == 0).all()
        assert (actors.biases[-1][:, 0][padding] == 0).all()
    rows = torch.cat([torch.zeros(n * learner.max_obs, dtype=torch.bool), padding.flatten()])
    after = learner.critics.weights[0]  # (the targets' padded rows are masked too; Polyak moves them, unused)
    assert torch.equal(critic_rows[:, rows], after[:, rows]) and not torch.equal(critic_rows[:, ~rows], after[:, ~rows])
    # the padded actions the learner acts with are exactly 0, and each agent's own entries sum to 1
    acted = learner.act(replay.split(replay.rows[0, :8]).obs[None], torch.Generator().manual_seed(3))[0]
    assert (acted[:, padding] == 0).all()
    torch.testing.assert_close(acted.sum(-1), torch.ones(8, n, dtype=torch.float64))


def test_mixed_width_networks_start_as_their_own_widths_would() -> None:
    """Glorot bounds from each agent's true widths: the actors' output layer from its own fan-out (its padded
    columns zero), the critics' first layer from the real inputs they read (DDPG: its own observation and action
    only), drawn in the learner's order from its generator."""
    spec = get("world-communication")
    algos = {**dict.fromkeys(spec.agents, "maddpg"), "adversary_1": "ddpg"}
    hidden = (8, 8)
    learner = Learner(spec, algos, Hyperparameters(hidden=hidden), torch.Generator().manual_seed(0))
    widths, obs = list(spec.act_dims), list(spec.obs_dims)
    n, a, max_obs = spec.num_agents, spec.action_width, max(obs)
    fan_in = [sum(obs) + sum(widths) if algos[agent] != "ddpg" else obs[i] + widths[i]
              for i, agent in enumerate(spec.agents)]
    g = torch.Generator().manual_seed(0)
    actors = EnsembleMLP(n, max_obs, hidden, a, fan_in=obs, fan_out=widths, generator=g)
    critics = EnsembleMLP(n, n * max_obs + n * a, hidden, 1, fan_in=fan_in, generator=g)
    for mine, expected in ((learner.actors, actors), (learner.critics, critics)):
        for w, w_e in zip(mine.weights, expected.weights, strict=True):
            assert torch.equal(w, w_e)
    last = actors.weights[-1]
    for i, width in enumerate(widths):
        bound = (6.0 / (hidden[-1] + width)) ** 0.5
        assert (last[i, :, width:] == 0).all() and last[i, :, :width].abs().max() <= bound
