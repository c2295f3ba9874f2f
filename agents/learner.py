"""MADDPG, M3DDPG and DDPG learners for every agent of a scenario, as stacked ensembles.

Reads beside Algorithm 1 of the M3DDPG paper. All N actors form one EnsembleMLP and all N critics another, so an
update round is a few batched matrix products for all agents at once. Each learner i draws its own minibatch
(shared by every agent's data within it, as the released code does); all learners update from the same
pre-round parameters and the targets move after every learner has stepped, as Algorithm 1 is written (the
released TF code steps agents one after another). With every MAAL rate zero, M3DDPG is exactly MADDPG.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import torch
from torch import Tensor
from torch.nn import functional

from agents import maal
from agents.ensemble import EnsembleMLP, linear
from agents.replay import Batch, ReplayBuffer
from agents.sampling import gumbel_softmax, softmax
from arena.scenarios import ScenarioSpec
from arena.settings import setting

ALGORITHMS = ("maddpg", "m3ddpg", "ddpg")
MAAL_VARIANTS = ("paper", "reference-code")
TARGET_INITS = ("independent", "copy")


@dataclass(frozen=True)
class Hyperparameters:
    """The training configuration. Defaults are the paper's (Lowe et al. 2017, whose settings the M3DDPG paper
    adopts), which are the released code's defaults (openai/maddpg and dadadidodi/m3ddpg `train.py`), except
    where a help text says otherwise. Every field is an `arena train` flag."""

    lr_actor: float = setting(1e-2, "Adam learning rate of the actors (released code: --lr 1e-2).")
    lr_critic: float = setting(1e-2, "Adam learning rate of the critics (released code: --lr 1e-2).")
    gamma: float = setting(0.95, "Discount factor.")
    batch_size: int = setting(1024, "Minibatch size per learner and update round.")
    buffer_size: int = setting(1_000_000, "Replay capacity in transitions.")
    learning_starts: int = setting(1024 * 25, "Transitions stored before the first update round (the released "
                                              "code: batch size x 25).")
    update_every: int = setting(100, "Transitions per update round.")
    tau: float = setting(0.01, "Polyak rate of the target networks.")
    grad_clip: float = setting(0.5, "Gradient-norm clip per agent and variable.")
    actor_reg: float = setting(1e-3, "Weight of mean(logits^2) in the actor loss.")
    hidden: tuple[int, ...] = setting((64, 64), "Hidden layer sizes (ReLU), comma-separated.")
    target_init: str = setting("independent", "Target networks: 'independent' (their own random initialisation, "
                                              "moved only by Polyak averaging, as in both released code bases) "
                                              "or 'copy' (start as copies).")
    alpha: float = setting(0.01, "MAAL rate for opponents. The paper picks it from the grid 0.1, 0.01, 0.001 per "
                                 "scenario and states no default; 0.01 is the grid's middle. The released code's "
                                 "default (--adv-eps) is 0.001.")
    alpha_team: float = setting(1e-5, "MAAL rate for teammates (the released code's --adv-eps-s). In the released "
                                      "code it has no effect: it only enters the actor's perturbed Q, which its "
                                      "actor loss ignores.")
    maal_variant: str = setting("paper", "'paper' (Eqs. 13-14) or 'reference-code' (the released code: the actor "
                                         "ignores its perturbed Q; the critic target perturbs every other agent "
                                         "with alpha). The released code exactly: --maal-variant reference-code "
                                         "--alpha 0.001.")
    maal_steps: int = setting(1, "Normalised gradient steps of alpha/K in MAAL's inner minimisation; 1 is the "
                                 "paper.")

    def __post_init__(self) -> None:
        positive = ("lr_actor", "lr_critic", "batch_size", "buffer_size", "update_every", "maal_steps")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name.replace('_', '-')} must be positive, got {getattr(self, name)}")
        for name in ("learning_starts", "grad_clip", "actor_reg", "alpha", "alpha_team"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name.replace('_', '-')} must be zero or positive, got {getattr(self, name)}")
        if not 0 <= self.gamma <= 1 or not 0 < self.tau <= 1:
            raise ValueError("gamma must be in [0, 1] and tau in (0, 1]")
        if self.maal_variant not in MAAL_VARIANTS:
            raise ValueError(f"unknown MAAL variant {self.maal_variant!r}; choose from {', '.join(MAAL_VARIANTS)}")
        if self.target_init not in TARGET_INITS:
            raise ValueError(f"unknown target init {self.target_init!r}; choose from {', '.join(TARGET_INITS)}")
        if not self.hidden or min(self.hidden) < 1:
            raise ValueError(f"hidden layer sizes must be positive, got {self.hidden}")

    def as_dict(self) -> dict[str, object]:
        return {**asdict(self), "hidden": list(self.hidden)}


def clip_per_member(grads: list[Tensor], max_norm: float) -> list[Tensor]:
    """tf.clip_by_norm on every agent's every variable: g * c / max(||g||, c), row k of a stacked tensor being
    agent k's variable (the released code's `minimize_and_clip`)."""
    clipped = []
    for grad in grads:
        norms = grad.flatten(1).norm(dim=1).clamp_min(max_norm)
        clipped.append(grad * (max_norm / norms).view(-1, *([1] * (grad.dim() - 1))))
    return clipped


def first_layer_weight(critics: EnsembleMLP, mask: Tensor | None) -> Tensor:
    """The critics' first-layer weight as they use it: DDPG's local critics see only their own columns."""
    return critics.weights[0] if mask is None else critics.weights[0] * mask


class CriticsAt:
    """Every learner's critic at fixed observations obs (K, b, N, max_obs), for any number of action sets.

    The first layer is split into its observation and action columns: the observation product is computed once
    here and reused for every set of actions evaluated at these observations (MAAL takes dQ/da at one point and
    Q at another), and gradients are taken with respect to the action columns only.
    """

    def __init__(self, critics: EnsembleMLP, obs: Tensor, mask: Tensor | None) -> None:
        self.critics = critics
        weight = first_layer_weight(critics, mask)
        split = obs.shape[-2] * obs.shape[-1]
        self.action_weight = weight[:, split:]  # (K, N * A, hidden)
        self.observed = linear(obs.flatten(2), weight[:, :split], critics.biases[0])

    def forward(self, actions: Tensor) -> tuple[Tensor, list[Tensor]]:
        """Q (K, b) at actions (K, b, N, A), and the ReLU outputs that the gradients below need."""
        q, hidden = self.critics.from_first_layer(torch.baddbmm(self.observed, actions.flatten(2), self.action_weight))
        return q[..., 0], hidden

    def action_gradient(self, actions: Tensor) -> Tensor:
        """dQ_k/da (K, b, N, A) at actions, per sample: the direction MAAL perturbs against."""
        q, hidden = self.forward(actions)
        first = self.critics.backward(hidden, torch.ones_like(q)[..., None])[2]
        return torch.bmm(first, self.action_weight.transpose(1, 2)).view_as(actions)

    def own_action_gradient(self, hidden: list[Tensor], grad: Tensor) -> Tensor:
        """Learner k's gradient with respect to its own agent k's action, feature-major (K, A, b), for output
        gradients grad (K, b) at the point `forward` saw."""
        first = self.critics.backward(hidden, grad[..., None])[2]
        k = self.action_weight.shape[0]  # learner k is agent k: its action columns are block k of N = K
        own_weight = self.action_weight.unflatten(1, (k, -1)).diagonal(dim1=0, dim2=1).permute(2, 0, 1)  # (K, A, h)
        return torch.bmm(own_weight, first.transpose(1, 2))


class Learner:
    """Actors, critics, their targets and optimisers for all N agents of a scenario."""

    def __init__(self, spec: ScenarioSpec, algorithms: dict[str, str], hp: Hyperparameters,
                 generator: torch.Generator, dtype: torch.dtype = torch.float32,
                 device: str | torch.device = "cpu", compile: bool = False) -> None:
        unknown = {algo for algo in algorithms.values() if algo not in ALGORITHMS}
        if unknown:
            raise ValueError(f"unknown algorithm {sorted(unknown)[0]!r}; choose from {', '.join(ALGORITHMS)}")
        self.spec, self.hp, self.dtype, self.device = spec, hp, dtype, torch.device(device)
        self.algorithms = [algorithms[agent] for agent in spec.agents]
        n, act = spec.num_agents, spec.act_dim
        obs_dims = list(spec.obs_dims)
        # observations are stored zero-padded to the widest agent's, (N, max_obs): actor i reads row i as it is and
        # the critics read all rows flattened; weights on padding zeros never get a gradient
        self.max_obs = max(obs_dims)
        critic_in = n * self.max_obs + n * act
        joint = sum(obs_dims) + n * act

        # a DDPG critic is local, Q_i(o_i, a_i): the centralised critic with the first-layer weights on everything
        # else masked to zero (and their gradients too, so they never move)
        mask = torch.ones(n, critic_in, 1, dtype=dtype)
        critic_fan_in = []
        for i, algo in enumerate(self.algorithms):
            if algo == "ddpg":
                mask[i] = 0.0
                mask[i, i * self.max_obs:(i + 1) * self.max_obs] = 1.0
                start = n * self.max_obs + i * act
                mask[i, start:start + act] = 1.0
                critic_fan_in.append(obs_dims[i] + act)
            else:
                critic_fan_in.append(joint)
        self.critic_mask = mask.to(self.device) if "ddpg" in self.algorithms else None

        kw: dict[str, Any] = {"generator": generator, "dtype": dtype, "device": self.device}
        self.actors = EnsembleMLP(n, self.max_obs, hp.hidden, act, fan_in=obs_dims, **kw)
        self.critics = EnsembleMLP(n, critic_in, hp.hidden, 1, fan_in=critic_fan_in, **kw)
        if hp.target_init == "independent":
            # both released code bases build the targets as networks of their own, randomly initialised like the
            # online ones and only ever moved by Polyak averaging (there is no initial copy)
            self.target_actors = EnsembleMLP(n, self.max_obs, hp.hidden, act, fan_in=obs_dims, **kw)
            self.target_critics = EnsembleMLP(n, critic_in, hp.hidden, 1, fan_in=critic_fan_in, **kw)
        else:
            self.target_actors, self.target_critics = copy.deepcopy(self.actors), copy.deepcopy(self.critics)
        self.target_actors.requires_grad_(False)
        self.target_critics.requires_grad_(False)
        fused = True if self.device.type in ("cpu", "cuda") else None  # None: torch picks for other devices
        self.actor_optimizer = torch.optim.Adam(self.actors.parameters(), lr=hp.lr_actor, fused=fused)
        self.critic_optimizer = torch.optim.Adam(self.critics.parameters(), lr=hp.lr_critic, fused=fused)

        # MAAL rates (learner i, agent j): opponents alpha, teammates alpha_team, never the learner's own agent
        team = [spec.role(agent) for agent in spec.agents]
        rates = torch.tensor([[0.0 if i == j else (hp.alpha if team[i] != team[j] else hp.alpha_team)
                               for j in range(n)] for i in range(n)], dtype=dtype)
        minimax = torch.tensor([algo == "m3ddpg" for algo in self.algorithms])[:, None]
        if hp.maal_variant == "paper":
            self.critic_rates = torch.where(minimax, rates, 0.0)
            self.actor_rates = self.critic_rates.clone()
        else:  # the released code: every other agent gets alpha in the critic target; the actor ignores MAAL
            others = ~torch.eye(n, dtype=torch.bool)
            self.critic_rates = torch.where(minimax & others, torch.tensor(hp.alpha, dtype=dtype), 0.0)
            self.actor_rates = torch.zeros_like(rates)
        self.critic_rates, self.actor_rates = self.critic_rates.to(self.device), self.actor_rates.to(self.device)
        # fixed at construction, so the update round never reads a device value to decide its path
        self.critic_maal, self.actor_maal = bool(self.critic_rates.any()), bool(self.actor_rates.any())
        # Inductor fuses the elementwise work between the products and removes most per-op overhead (README:
        # Speed). The random numbers are drawn outside, so a compiled run is as repeatable as an eager one, though
        # not bit-identical to it (fused kernels round differently).
        self._critic_gradients: Callable[[Batch, Tensor, Tensor], tuple[list[Tensor], Tensor]] = (
            torch.compile(self.critic_gradients, fullgraph=True, dynamic=False) if compile else self.critic_gradients)
        self._actor_gradients: Callable[[Batch, Tensor], tuple[list[Tensor], Tensor]] = (
            torch.compile(self.actor_gradients, fullgraph=True, dynamic=False) if compile else self.actor_gradients)

    # ---- acting ----------------------------------------------------------------------------------------------

    def pad_observations(self, obs: dict[str, Tensor]) -> Tensor:
        """Per-agent observations (B, obs_dim) -> (B, N, max_obs), zero-padded: the replay and actor layout."""
        return torch.stack([functional.pad(obs[agent], (0, self.max_obs - obs[agent].shape[-1]))
                            for agent in self.spec.agents], 1)

    def act(self, obs: Tensor, generator: torch.Generator | None, deterministic: bool = False) -> Tensor:
        """Actions (B, N, A) of every agent for padded observations (B, N, max_obs)."""
        logits = self.actors(obs.transpose(0, 1))  # (N, B, A)
        actions = softmax(logits) if deterministic else gumbel_softmax(logits, generator)
        return actions.transpose(0, 1)

    # ---- learning --------------------------------------------------------------------------------------------

    def critics_at(self, critics: EnsembleMLP, obs: Tensor) -> CriticsAt:
        return CriticsAt(critics, obs, self.critic_mask)

    def q(self, critics: EnsembleMLP, obs: Tensor, actions: Tensor) -> Tensor:
        """Q_k(x_k, a_k) for every learner k: obs (K, b, N, max_obs), actions (K, b, N, A) -> (K, b)."""
        return self.critics_at(critics, obs).forward(actions)[0]

    @torch.no_grad()
    def update(self, replay: ReplayBuffer, generator: torch.Generator) -> dict[str, Tensor]:
        """One update round: for every learner a critic step and an actor step, then Polyak averaging.

        The gradients are the explicit products of `agents.ensemble`; no autograd graph is built.
        """
        n, b, act = self.spec.num_agents, self.hp.batch_size, self.spec.act_dim
        rows = replay.sample((n, b), generator)  # learner k's minibatch is rows[k]
        next_uniform = torch.rand((n, act, n * b), generator=generator, dtype=self.dtype, device=self.device)
        own_uniform = torch.rand((n, act, b), generator=generator, dtype=self.dtype, device=self.device)
        batch = replay.split(rows)
        critic_grads, error = self._critic_gradients(batch, replay.observations_and_actions(rows), next_uniform)
        self._step(self.critic_optimizer, critic_grads)
        actor_grads, actor_loss = self._actor_gradients(batch, own_uniform)
        self._step(self.actor_optimizer, actor_grads)
        torch._foreach_lerp_(list(self.target_critics.parameters()), list(self.critics.parameters()), self.hp.tau)
        torch._foreach_lerp_(list(self.target_actors.parameters()), list(self.actors.parameters()), self.hp.tau)
        return {"critic_loss": error.square().mean(1), "actor_loss": actor_loss}

    def critic_gradients(self, batch: Batch, inputs: Tensor, next_uniform: Tensor) -> tuple[list[Tensor], Tensor]:
        """The critics' clipped gradients on the mean squared TD error, and the TD errors (K, b). inputs: the batch's
        observations and actions side by side; next_uniform: the target actions' Gumbel noise, (N, A, K * b)."""
        hp, n, b = self.hp, self.spec.num_agents, self.hp.batch_size
        rewards = batch.rewards.diagonal(dim1=0, dim2=2).T  # learner k's own reward on its batch, (K, b)
        # Eq. 14: the target under perturbed target actions a'*_j = mu'_j(o'_j) + eps'_j, from the target critic.
        # Target actor j acts on agent j's next observation in every learner's batch: (N, K * b, A).
        next_logits = self.target_actors(batch.next_obs.flatten(0, 1).transpose(0, 1), feature_major=True)
        next_actions = gumbel_softmax(next_logits, next_uniform, dim=1)  # (N, A, K * b)
        next_actions = next_actions.view(n, -1, n, b).permute(2, 3, 0, 1).contiguous()  # (K, b, N, A)
        target_critics = self.critics_at(self.target_critics, batch.next_obs)
        if self.critic_maal:
            next_actions = maal.perturb(target_critics.action_gradient, next_actions, self.critic_rates,
                                        hp.maal_steps)
        # `done` is always 0: the value bootstraps through the 25-step limit
        target = rewards + hp.gamma * target_critics.forward(next_actions)[0]

        first_weight = first_layer_weight(self.critics, self.critic_mask)
        q, hidden = self.critics.from_first_layer(linear(inputs, first_weight, self.critics.biases[0]))
        error = q[..., 0] - target
        grads = self.critics.gradients(inputs, hidden, (2.0 / b) * error[..., None])
        if self.critic_mask is not None:
            grads[0] = grads[0] * self.critic_mask
        return clip_per_member(grads, hp.grad_clip), error

    def actor_gradients(self, batch: Batch, own_uniform: Tensor) -> tuple[list[Tensor], Tensor]:
        """The actors' clipped gradients and losses (K,) under the current critics; own_uniform: the Gumbel noise of
        the actors' fresh actions, (K, A, b). Logits, actions and their gradients are feature-major, (K, A, b)."""
        hp, b = self.hp, self.hp.batch_size
        # Eq. 13: the actor's fresh action against the buffer's other actions, perturbed at that point
        own_obs = batch.obs.diagonal(dim1=0, dim2=2).permute(2, 0, 1)  # (K, b, max_obs)
        logits, hidden = self.actors.from_first_layer(linear(own_obs, self.actors.weights[0], self.actors.biases[0]),
                                                      feature_major=True)
        own = gumbel_softmax(logits, own_uniform, dim=1)
        actions = batch.actions.contiguous()
        actions.diagonal(dim1=0, dim2=2).copy_(own.permute(2, 1, 0))  # learner k's own action in row k
        critics = self.critics_at(self.critics, batch.obs)
        if self.actor_maal:
            actions = maal.perturb(critics.action_gradient, actions, self.actor_rates, hp.maal_steps)
        q, critic_hidden = critics.forward(actions)
        # loss_k = -mean_b Q_k + actor_reg * mean(logits_k^2); the perturbation carries no gradient, so dloss/dQ
        # reaches only the own action, then the softmax of the Gumbel-perturbed logits
        own_grad = critics.own_action_gradient(critic_hidden, torch.full_like(q, -1.0 / b))
        logit_grad = own * (own_grad - (own_grad * own).sum(1, keepdim=True))
        logit_grad += (2.0 * hp.actor_reg / logits[0].numel()) * logits
        loss = -q.mean(1) + hp.actor_reg * logits.square().mean((1, 2))
        grads = self.actors.gradients(own_obs, hidden, logit_grad, feature_major=True)
        return clip_per_member(grads, hp.grad_clip), loss

    def _step(self, optimizer: torch.optim.Optimizer, grads: list[Tensor]) -> None:
        for param, grad in zip(optimizer.param_groups[0]["params"], grads, strict=True):
            param.grad = grad
        optimizer.step()

    # ---- state -----------------------------------------------------------------------------------------------

    def actor_tensors(self) -> dict[str, Tensor]:
        """Each agent's actor at its true input width: `actor.<agent>.<layer>.weight|bias`."""
        tensors = {}
        for i, agent in enumerate(self.spec.agents):
            for layer, (weight, bias) in enumerate(zip(self.actors.weights, self.actors.biases, strict=True)):
                rows = self.spec.obs_dims[i] if layer == 0 else weight.shape[1]
                tensors[f"actor.{agent}.{layer}.weight"] = weight[i, :rows].detach().contiguous()
                tensors[f"actor.{agent}.{layer}.bias"] = bias[i, 0].detach().contiguous()
        return tensors
