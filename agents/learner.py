"""MADDPG, M3DDPG and DDPG learners for every agent of a scenario, as stacked ensembles.

Reads beside Algorithm 1 of the M3DDPG paper. All N actors form one EnsembleMLP and all N critics another, so an
update round is a few batched matrix products for all agents at once. Each learner i draws its own minibatch
(shared by every agent's data within it, as the released code does); all learners update from the same
pre-round parameters and the targets move after every learner has stepped, as Algorithm 1 is written (the
released TF code steps agents one after another). With every MAAL rate zero, M3DDPG is exactly MADDPG.
"""

from __future__ import annotations

import copy
from dataclasses import asdict, dataclass

import torch
from torch import Tensor
from torch.nn import functional

from agents import maal
from agents.ensemble import EnsembleMLP
from agents.replay import Batch, ReplayBuffer
from arena.scenarios import ScenarioSpec

ALGORITHMS = ("maddpg", "m3ddpg", "ddpg")
MAAL_VARIANTS = ("paper", "reference-code")


@dataclass(frozen=True)
class Hyperparameters:
    """The paper's training configuration (the released code's defaults); every field is an `arena train` flag."""

    lr_actor: float = 1e-2
    lr_critic: float = 1e-2
    gamma: float = 0.95
    batch_size: int = 1024
    buffer_size: int = 1_000_000
    learning_starts: int = 1024 * 25  # transitions before the first update round
    update_every: int = 100  # transitions per update round
    tau: float = 0.01
    grad_clip: float = 0.5
    actor_reg: float = 1e-3  # weight of mean(logits^2) in the actor loss
    hidden: tuple[int, ...] = (64, 64)
    alpha: float = 0.01  # MAAL rate for opponents
    alpha_team: float = 1e-5  # MAAL rate for teammates
    maal_variant: str = "paper"
    maal_steps: int = 1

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
        if not self.hidden or min(self.hidden) < 1:
            raise ValueError(f"hidden layer sizes must be positive, got {self.hidden}")

    def as_dict(self) -> dict[str, object]:
        return {**asdict(self), "hidden": list(self.hidden)}


def softmax(logits: Tensor) -> Tensor:
    """softmax over the (short) action dimension, written out: torch.softmax over a last dimension of 5 is about
    3x slower on CPU than these three elementwise passes."""
    e = (logits - logits.amax(-1, keepdim=True)).exp()
    return e / e.sum(-1, keepdim=True)


def gumbel_softmax(logits: Tensor, generator: torch.Generator | None) -> Tensor:
    """softmax(logits - log(-log U)), U ~ Uniform(0, 1), temperature 1, no straight-through step: the released
    code's action sample, used for acting, for target actions and (reparameterised) in the actor loss."""
    # torch.rand is in [0, 1): u = 0 only sends that entry to probability 0, and u = 1, the one value that
    # would give NaN, never occurs
    u = torch.rand(logits.shape, generator=generator, dtype=logits.dtype, device=logits.device)
    return softmax(logits - torch.log(-torch.log(u)))


def clip_per_member(grads: list[Tensor], max_norm: float) -> list[Tensor]:
    """tf.clip_by_norm on every agent's every variable: g * c / max(||g||, c), row k of a stacked tensor being
    agent k's variable (the released code's `minimize_and_clip`)."""
    clipped = []
    for grad in grads:
        norms = grad.flatten(1).norm(dim=1).clamp_min(max_norm)
        clipped.append(grad * (max_norm / norms).view(-1, *([1] * (grad.dim() - 1))))
    return clipped


class Learner:
    """Actors, critics, their targets and optimisers for all N agents of a scenario."""

    def __init__(self, spec: ScenarioSpec, algorithms: dict[str, str], hp: Hyperparameters,
                 generator: torch.Generator, dtype: torch.dtype = torch.float32,
                 device: str | torch.device = "cpu") -> None:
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

        # a DDPG critic is local, Q_i(o_i, a_i): the centralised input with everything else masked to zero
        mask = torch.ones(n, 1, critic_in, dtype=dtype)
        critic_fan_in = []
        for i, algo in enumerate(self.algorithms):
            if algo == "ddpg":
                mask[i] = 0.0
                mask[i, 0, i * self.max_obs:(i + 1) * self.max_obs] = 1.0
                start = n * self.max_obs + i * act
                mask[i, 0, start:start + act] = 1.0
                critic_fan_in.append(obs_dims[i] + act)
            else:
                critic_fan_in.append(joint)
        self.critic_mask = mask.to(self.device) if "ddpg" in self.algorithms else None

        kw = {"generator": generator, "dtype": dtype, "device": self.device}
        self.actors = EnsembleMLP(n, self.max_obs, hp.hidden, act, fan_in=obs_dims, **kw)
        self.critics = EnsembleMLP(n, critic_in, hp.hidden, 1, fan_in=critic_fan_in, **kw)
        self.target_actors = copy.deepcopy(self.actors).requires_grad_(False)
        self.target_critics = copy.deepcopy(self.critics).requires_grad_(False)
        fused = {"fused": True} if self.device.type in ("cpu", "cuda") else {}
        self.actor_optimizer = torch.optim.Adam(self.actors.parameters(), lr=hp.lr_actor, **fused)
        self.critic_optimizer = torch.optim.Adam(self.critics.parameters(), lr=hp.lr_critic, **fused)

        # MAAL rates (learner i, agent j): opponents alpha, teammates alpha_team, never the learner's own agent
        team = [spec.role(agent) for agent in spec.agents]
        rates = torch.tensor([[0.0 if i == j else (hp.alpha if team[i] != team[j] else hp.alpha_team)
                               for j in range(n)] for i in range(n)], dtype=dtype)
        minimax = torch.tensor([algo == "m3ddpg" for algo in self.algorithms])[:, None]
        if hp.maal_variant == "paper":
            self.critic_rates = torch.where(minimax, rates, 0.0)
            self.actor_rates = self.critic_rates
        else:  # the released code: every other agent gets alpha in the critic target; the actor ignores MAAL
            others = ~torch.eye(n, dtype=torch.bool)
            self.critic_rates = torch.where(minimax & others, hp.alpha, 0.0).to(dtype)
            self.actor_rates = torch.zeros_like(rates)
        self.critic_rates, self.actor_rates = self.critic_rates.to(self.device), self.actor_rates.to(self.device)
        self.eye = torch.eye(n, dtype=torch.bool, device=self.device)[:, None, :, None]  # (K, 1, N, 1)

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

    def q(self, critics: EnsembleMLP, obs: Tensor, actions: Tensor) -> Tensor:
        """Q_k(x_k, a_k) for every learner k: obs (K, b, N, max_obs), actions (K, b, N, A) -> (K, b)."""
        inputs = torch.cat((obs.flatten(2), actions.flatten(2)), -1)
        if self.critic_mask is not None:
            inputs = inputs * self.critic_mask
        return critics(inputs)[..., 0]

    def update(self, replay: ReplayBuffer, generator: torch.Generator) -> dict[str, Tensor]:
        """One update round: for every learner a critic step and an actor step, then Polyak averaging."""
        hp, n = self.hp, self.spec.num_agents
        batch: Batch = replay.sample((n, hp.batch_size), generator)
        rewards = batch.rewards.diagonal(dim1=0, dim2=2).T  # learner k's own reward on its batch, (K, b)

        # Eq. 14: the target under perturbed target actions a'*_j = mu'_j(o'_j) + eps'_j, from the target critic
        with torch.no_grad():
            next_logits = self.target_actors(batch.next_obs.permute(2, 0, 1, 3).flatten(1, 2))
            next_actions = gumbel_softmax(next_logits.view(n, n, hp.batch_size, -1).permute(1, 2, 0, 3), generator)
        if bool(self.critic_rates.any()):
            next_actions = maal.perturb(lambda a: self.q(self.target_critics, batch.next_obs, a), next_actions,
                                        self.critic_rates, hp.maal_steps)
        with torch.no_grad():  # `done` is always 0: the value bootstraps through the 25-step limit
            target = rewards + hp.gamma * self.q(self.target_critics, batch.next_obs, next_actions)
        critic_loss = (self.q(self.critics, batch.obs, batch.actions) - target).square().mean(1)
        self._step(self.critic_optimizer, self.critics, critic_loss.sum())

        # Eq. 13: the actor's fresh action against the buffer's other actions, perturbed at that point
        own_obs = batch.obs.diagonal(dim1=0, dim2=2).permute(2, 0, 1)  # (K, b, max_obs)
        logits = self.actors(own_obs)
        own = gumbel_softmax(logits, generator)
        actions = torch.where(self.eye, own[:, :, None], batch.actions)
        if bool(self.actor_rates.any()):
            actions = maal.perturb(lambda a: self.q(self.critics, batch.obs, a), actions, self.actor_rates,
                                   hp.maal_steps)
        actor_loss = -self.q(self.critics, batch.obs, actions).mean(1) + hp.actor_reg * logits.square().mean((1, 2))
        self._step(self.actor_optimizer, self.actors, actor_loss.sum())

        with torch.no_grad():
            torch._foreach_lerp_(list(self.target_critics.parameters()), list(self.critics.parameters()), hp.tau)
            torch._foreach_lerp_(list(self.target_actors.parameters()), list(self.actors.parameters()), hp.tau)
        return {"critic_loss": critic_loss.detach(), "actor_loss": actor_loss.detach()}

    def _step(self, optimizer: torch.optim.Optimizer, network: EnsembleMLP, loss: Tensor) -> None:
        params = list(network.parameters())
        grads = torch.autograd.grad(loss, params)
        for param, grad in zip(params, clip_per_member(list(grads), self.hp.grad_clip), strict=True):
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
