"""MADDPG, M3DDPG and DDPG learners for every agent of a scenario, as stacked ensembles.

Reads beside Algorithm 1 of the M3DDPG paper. All N actors form one EnsembleMLP and all N critics another, so an
update round is a few batched matrix products for all agents at once. Each learner i draws its own minibatch
(shared by every agent's data within it, as the released code does); all learners update from the same
pre-round parameters and the targets move after every learner has stepped, as Algorithm 1 is written (the
released TF code steps agents one after another). With every MAAL rate zero, M3DDPG is exactly MADDPG.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import torch
from torch import Tensor, nn
from torch.nn import functional

from agents.algorithms import ALGORITHMS, Algorithm, Member, check_algorithm
from agents.ensemble import EnsembleMLP, baddbmm, bmm, linear
from agents.replay import Batch, ReplayBuffer
from agents.sampling import gumbel_softmax, softmax
from arena.errors import SettingsError
from arena.scenarios import ScenarioSpec
from arena.settings import setting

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
                raise SettingsError(f"{name.replace('_', '-')} must be positive, got {getattr(self, name)}")
        for name in ("learning_starts", "grad_clip", "actor_reg", "alpha", "alpha_team"):
            if not getattr(self, name) >= 0:
                raise SettingsError(f"{name.replace('_', '-')} must be zero or positive, got {getattr(self, name)}")
        if not 0 <= self.gamma <= 1 or not 0 < self.tau <= 1:
            raise SettingsError("gamma must be in [0, 1] and tau in (0, 1]")
        if self.maal_variant not in MAAL_VARIANTS:
            raise SettingsError(f"unknown MAAL variant {self.maal_variant!r}; choose from {', '.join(MAAL_VARIANTS)}")
        if self.target_init not in TARGET_INITS:
            raise SettingsError(f"unknown target init {self.target_init!r}; choose from {', '.join(TARGET_INITS)}")
        if not self.hidden or min(self.hidden) < 1:
            raise SettingsError(f"hidden layer sizes must be positive, got {self.hidden}")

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
    """Every learner's critic at fixed observations obs (K, b, N, max_obs), K rows of runs of N `agents` each, for
    any number of action sets.

    The first layer is split into its observation and action columns: the observation product is computed once
    here and reused for every set of actions evaluated at these observations (MAAL takes dQ/da at one point and
    Q at another), and gradients are taken with respect to the action columns only.
    """

    def __init__(self, critics: EnsembleMLP, obs: Tensor, mask: Tensor | None, agents: int) -> None:
        self.critics, self.agents = critics, agents
        weight = first_layer_weight(critics, mask)
        split = obs.shape[-2] * obs.shape[-1]
        self.action_weight = weight[:, split:]  # (K, N * A, hidden)
        self.observed = linear(obs.flatten(2), weight[:, :split], critics.biases[0], critics.one_by_one)

    def forward(self, actions: Tensor) -> tuple[Tensor, list[Tensor]]:
        """Q (K, b) at actions (K, b, N, A), and the ReLU outputs that the gradients below need."""
        q, hidden = self.critics.from_first_layer(baddbmm(self.observed, actions.flatten(2), self.action_weight,
                                                          self.critics.one_by_one))
        return q[..., 0], hidden

    def action_gradient(self, actions: Tensor) -> Tensor:
        """dQ_k/da (K, b, N, A) at actions, per sample: the direction MAAL perturbs against."""
        q, hidden = self.forward(actions)
        first = self.critics.backward(hidden, torch.ones_like(q)[..., None])[2]
        return bmm(first, self.action_weight.transpose(1, 2), self.critics.one_by_one).view_as(actions)

    def own_action_gradient(self, hidden: list[Tensor], grad: Tensor) -> Tensor:
        """Learner k's gradient with respect to its own agent k's action, feature-major (K, A, b), for output
        gradients grad (K, b) at the point `forward` saw."""
        first = self.critics.backward(hidden, grad[..., None])[2]
        n = self.agents  # row k is agent k % N of its run: its action columns are block k % N
        own_weight = (self.action_weight.unflatten(0, (-1, n)).unflatten(2, (n, -1)).diagonal(dim1=1, dim2=2)
                      .permute(0, 3, 1, 2).flatten(0, 1))  # (K, A, h)
        return bmm(own_weight, first.transpose(1, 2), self.critics.one_by_one)


# hyper-parameters that may differ between the runs of one stack: they enter only an algorithm's own state
PER_RUN = ("alpha", "alpha_team", "maal_variant", "target_init")


def unshared_field(hps: Sequence[Hyperparameters]) -> tuple[str, int, int] | None:
    """(field, run i, run j) for the first hyper-parameter outside `PER_RUN` on which runs i and j differ, else
    None: runs of one stack share shapes, schedule and optimiser settings, so they step in lockstep."""
    first = hps[0].as_dict()
    for j, hp in enumerate(hps[1:], 1):
        for name, value in hp.as_dict().items():
            if name not in PER_RUN and value != first[name]:
                return name, 0, j
    return None


class Learner:
    """Actors, critics, their targets and optimisers for all N agents of a scenario, for K runs at once.

    The runs' agents are stacked in the ensembles' leading dimension, row r * N + i being agent i of run r, and
    one update round updates them all. Each run brings its own algorithms, initialisation generator and
    per-run hyper-parameters (`PER_RUN`); rows never mix, so a run's numbers are those it gets alone. A single
    mapping, Hyperparameters and generator make a lone run.
    """

    def __init__(self, spec: ScenarioSpec, algorithms: Mapping[str, str] | Sequence[Mapping[str, str]],
                 hp: Hyperparameters | Sequence[Hyperparameters],
                 generator: torch.Generator | Sequence[torch.Generator], dtype: torch.dtype = torch.float32,
                 device: str | torch.device = "cpu", compile: bool = False) -> None:
        runs = [algorithms] if isinstance(algorithms, Mapping) else list(algorithms)
        hps = [hp] * len(runs) if isinstance(hp, Hyperparameters) else list(hp)
        generators = [generator] * len(runs) if isinstance(generator, torch.Generator) else list(generator)
        if not runs or len(hps) != len(runs) or len(generators) != len(runs):
            raise ValueError(f"a stack needs one algorithm set, hyper-parameters and generator per run, got "
                             f"{len(runs)}, {len(hps)} and {len(generators)}")
        if (different := unshared_field(hps)) is not None:
            name, i, j = different
            raise ValueError(f"runs {i} and {j} cannot share a stack: their {name.replace('_', '-')} differs")
        for algos in runs:
            for algo in algos.values():
                check_algorithm(algo)
        self.spec, self.hp, self.hps, self.dtype, self.device = spec, hps[0], hps, dtype, torch.device(device)
        self.runs = len(runs)
        self.algorithms = [algos[agent] for algos in runs for agent in spec.agents]  # per row
        n, act = spec.num_agents, spec.action_width
        obs_dims, act_dims = list(spec.obs_dims), list(spec.act_dims)
        # observations are stored zero-padded to the widest agent's, (N, max_obs): actor i reads row i as it is and
        # the critics read all rows flattened; weights on padding zeros never get a gradient
        self.max_obs = max(obs_dims)
        # actions likewise, at the widest agent's width A: agent i's Box in its first act_dims[i] entries; where
        # widths differ, padding logits are -inf (actions exactly 0) and the critics' weights on padding are masked
        critic_in = n * self.max_obs + n * act
        members = [Member(r * n + i, i, spec, hps[r]) for r in range(self.runs) for i in range(n)]

        # an algorithm's critic inputs: the centralised critic with the first-layer weights on every agent it does
        # not read masked to zero (and their gradients too, so they never move); DDPG's is Q_i(o_i, a_i)
        mask = torch.zeros(len(members), critic_in, 1, dtype=dtype)
        critic_fan_in = []
        for member, algo in zip(members, self.algorithms, strict=True):
            seen = ALGORITHMS[algo].critic_inputs(member)
            for j in seen:
                mask[member.row, j * self.max_obs:(j + 1) * self.max_obs] = 1.0
                start = n * self.max_obs + j * act
                mask[member.row, start:start + act_dims[j]] = 1.0
            critic_fan_in.append(sum(obs_dims[j] + act_dims[j] for j in seen))
        self.critic_mask = None if bool(mask.all()) else mask.to(self.device)
        # where widths differ: every row's padding entries (K * N, A), True on padding, and its own width (K * N,)
        self.padding: Tensor | None = None
        self.own_widths: Tensor | None = None
        if spec.mixed_widths:
            widths = torch.tensor(act_dims * self.runs, device=self.device)
            self.padding = torch.arange(act, device=self.device) >= widths[:, None]
            self.own_widths = widths.to(dtype)

        networks = []
        for r, (hp_r, g) in enumerate(zip(hps, generators, strict=True)):
            kw: dict[str, Any] = {"generator": g, "dtype": dtype, "device": self.device}
            fan_in = critic_fan_in[r * n:(r + 1) * n]
            actor_widths = act_dims if spec.mixed_widths else None
            actors = EnsembleMLP(n, self.max_obs, hp_r.hidden, act, fan_in=obs_dims, fan_out=actor_widths, **kw)
            critics = EnsembleMLP(n, critic_in, hp_r.hidden, 1, fan_in=fan_in, **kw)
            if hp_r.target_init == "independent":
                # both released code bases build the targets as networks of their own, randomly initialised like
                # the online ones and only ever moved by Polyak averaging (there is no initial copy)
                targets = (EnsembleMLP(n, self.max_obs, hp_r.hidden, act, fan_in=obs_dims, fan_out=actor_widths,
                                       **kw),
                           EnsembleMLP(n, critic_in, hp_r.hidden, 1, fan_in=fan_in, **kw))
            else:
                targets = (copy.deepcopy(actors), copy.deepcopy(critics))
            networks.append((actors, critics, *targets))
        self.actors, self.critics, self.target_actors, self.target_critics = (
            EnsembleMLP.concatenate(list(parts)) for parts in zip(*networks, strict=True))
        self.target_actors.requires_grad_(False)
        for network in (self.actors, self.critics, self.target_actors, self.target_critics):
            network.one_by_one = self.runs > 1 and n == 1  # a lone run of one agent: bmm's batch-of-one kernels
        self.target_critics.requires_grad_(False)
        # Adam and Polyak averaging see every run's parameters as tensors of their own (views of the stack's):
        # elementwise kernels round their vectorised body and their scalar tail differently, so a run must sit
        # where it sits alone, at the start of a tensor of its own size, for its numbers to be its lone run's
        self.run_actors, self.run_critics = self.run_views(self.actors), self.run_views(self.critics)
        self.run_target_actors = self.run_views(self.target_actors)
        self.run_target_critics = self.run_views(self.target_critics)
        fused = True if self.device.type in ("cpu", "cuda") else None  # None: torch picks for other devices
        self.actor_optimizer = torch.optim.Adam(self.run_actors, lr=self.hp.lr_actor, fused=fused)
        self.critic_optimizer = torch.optim.Adam(self.run_critics, lr=self.hp.lr_critic, fused=fused)

        # each algorithm present, in registration order, with its own members' state (M3DDPG: its MAAL rates)
        self.parts = [ALGORITHMS[name]([m for m in members if self.algorithms[m.row] == name], len(members),
                                       dtype, self.device) for name in ALGORITHMS if name in self.algorithms]
        # Inductor fuses the elementwise work between the products and removes most per-op overhead (README:
        # Speed). The random numbers are drawn outside, so a compiled run is as repeatable as an eager one, though
        # not bit-identical to it (fused kernels round differently).
        self._critic_gradients: Callable[[Batch, Tensor, Tensor], tuple[list[Tensor], Tensor]] = (
            torch.compile(self.critic_gradients, fullgraph=True, dynamic=False) if compile else self.critic_gradients)
        self._actor_gradients: Callable[[Batch, Tensor], tuple[list[Tensor], Tensor]] = (
            torch.compile(self.actor_gradients, fullgraph=True, dynamic=False) if compile else self.actor_gradients)

    def run_views(self, network: EnsembleMLP) -> list[Tensor]:
        """Every run's rows of every parameter, run by run, as leaf tensors sharing the stack's memory (a lone
        run's: the parameters themselves)."""
        if self.runs == 1:
            return list(network.parameters())
        n = self.spec.num_agents
        return [nn.Parameter(param.detach()[r * n:(r + 1) * n], requires_grad=param.requires_grad)
                for r in range(self.runs) for param in network.parameters()]

    def optimizer_state(self, optimizer: torch.optim.Optimizer, run: int) -> dict[int, dict[str, Tensor]]:
        """Run `run`'s Adam state, indexed as its lone run's optimizer indexes it."""
        per_run = len(optimizer.param_groups[0]["params"]) // self.runs
        state = optimizer.state_dict()["state"]
        return {j: state[run * per_run + j] for j in range(per_run) if run * per_run + j in state}

    def load_optimizer_states(self, optimizer: torch.optim.Optimizer, states: Sequence[dict[int, dict[str, Tensor]]]
                              ) -> None:
        """Every run's Adam state, as `optimizer_state` gives them."""
        per_run = len(optimizer.param_groups[0]["params"]) // self.runs
        merged = {run * per_run + j: value for run, state in enumerate(states) for j, value in state.items()}
        optimizer.load_state_dict({"state": merged, "param_groups": optimizer.state_dict()["param_groups"]})

    def part(self, name: str) -> Algorithm:
        """The algorithm `name`'s part of this learner (its state, e.g. M3DDPG's rates)."""
        return next(part for part in self.parts if part.name == name)

    # ---- acting ----------------------------------------------------------------------------------------------

    def pad_observations(self, obs: dict[str, Tensor]) -> Tensor:
        """Per-agent observations (B, obs_dim) -> (B, N, max_obs), zero-padded: the replay and actor layout."""
        return torch.stack([functional.pad(obs[agent], (0, self.max_obs - obs[agent].shape[-1]))
                            for agent in self.spec.agents], 1)

    def logits(self, obs: Tensor) -> Tensor:
        """Every row's logits (K * N, B, A) for the runs' padded observations (K, B, N, max_obs), padding at -inf."""
        return self.masked(self.actors(obs.transpose(1, 2).flatten(0, 1)), -1)

    def masked(self, logits: Tensor, dim: int, fill: float = -math.inf) -> Tensor:
        """Logits (K * N, B, A), or feature-major (K * N, A, B) for `dim` 1, with padding entries set to `fill`; -inf
        makes a (Gumbel-)softmax exactly 0 there. Uniform widths have no padding: the logits themselves."""
        if self.padding is None:
            return logits
        return logits.masked_fill(self.padding[:, None, :] if dim == -1 else self.padding[:, :, None], fill)

    def act(self, obs: Tensor, generators: torch.Generator | Sequence[torch.Generator] | None,
            deterministic: bool = False) -> Tensor:
        """Actions (K, B, N, A) of every agent of every run for padded observations (K, B, N, max_obs); run r's
        Gumbel noise comes from generators[r] (one generator: a lone run)."""
        logits = self.logits(obs)
        if deterministic:
            actions = softmax(logits)
        else:
            per_run = [generators] if isinstance(generators, torch.Generator) else list(generators or ())
            if len(per_run) != self.runs:
                raise ValueError(f"acting needs one generator per run ({self.runs}), got {len(per_run)}")
            shape = (self.spec.num_agents, *logits.shape[1:])
            uniform = torch.cat([torch.rand(shape, generator=g, dtype=self.dtype, device=self.device)
                                 for g in per_run])
            actions = gumbel_softmax(logits, uniform)
        return actions.unflatten(0, (self.runs, -1)).transpose(1, 2)

    # ---- learning --------------------------------------------------------------------------------------------

    def critics_at(self, critics: EnsembleMLP, obs: Tensor) -> CriticsAt:
        return CriticsAt(critics, obs, self.critic_mask, self.spec.num_agents)

    def q(self, critics: EnsembleMLP, obs: Tensor, actions: Tensor) -> Tensor:
        """Q_k(x_k, a_k) for every row k: obs (K * N, b, N, max_obs), actions (K * N, b, N, A) -> (K * N, b)."""
        return self.critics_at(critics, obs).forward(actions)[0]

    @torch.no_grad()
    def update(self, replay: ReplayBuffer, generators: torch.Generator | Sequence[torch.Generator]
               ) -> dict[str, Tensor]:
        """One update round of every run: for every learner a critic step and an actor step, then Polyak
        averaging. Run r's minibatches and noise come from generators[r] (one generator: a lone run).

        The gradients are the explicit products of `agents.ensemble`; no autograd graph is built.
        """
        per_run = [generators] if isinstance(generators, torch.Generator) else list(generators)
        n, b, act = self.spec.num_agents, self.hp.batch_size, self.spec.action_width
        draws = []
        for run, generator in enumerate(per_run):  # each run draws what it draws alone, in the same order
            index = replay.sample_index(run, (n, b), generator)  # learner k's minibatch is row k
            draws.append((index,
                          torch.rand((n, act, n * b), generator=generator, dtype=self.dtype, device=self.device),
                          torch.rand((n, act, b), generator=generator, dtype=self.dtype, device=self.device)))
        indices, next_uniform, own_uniform = (torch.cat(parts) for parts in zip(*draws, strict=True))
        rows = replay.gather(indices)
        batch = replay.split(rows)
        critic_grads, error = self._critic_gradients(batch, replay.observations_and_actions(rows), next_uniform)
        self._step(self.critic_optimizer, critic_grads)
        actor_grads, actor_loss = self._actor_gradients(batch, own_uniform)
        self._step(self.actor_optimizer, actor_grads)
        torch._foreach_lerp_(self.run_target_critics, self.run_critics, self.hp.tau)
        torch._foreach_lerp_(self.run_target_actors, self.run_actors, self.hp.tau)
        return {"critic_loss": error.square().mean(1), "actor_loss": actor_loss}

    def critic_gradients(self, batch: Batch, inputs: Tensor, next_uniform: Tensor) -> tuple[list[Tensor], Tensor]:
        """The critics' clipped gradients on the mean squared TD error, and the TD errors (K * N, b). inputs: the
        batch's observations and actions side by side; next_uniform: the target actions' Gumbel noise,
        (K * N, A, N * b)."""
        hp, n, b = self.hp, self.spec.num_agents, self.hp.batch_size
        runs = self.runs
        # learner k's own reward on its batch, (K * N, b)
        rewards = batch.rewards.unflatten(0, (runs, n)).diagonal(dim1=1, dim2=3).transpose(1, 2).flatten(0, 1)
        # Eq. 14: the target under perturbed target actions a'*_j = mu'_j(o'_j) + eps'_j, from the target critic.
        # Target actor j of a run acts on agent j's next observation in every learner's batch of that run:
        # (K * N, N * b, max_obs).
        next_obs = batch.next_obs.unflatten(0, (runs, n)).flatten(1, 2).transpose(1, 2).flatten(0, 1)
        next_logits = self.masked(self.target_actors(next_obs, feature_major=True), 1)
        next_actions = gumbel_softmax(next_logits, next_uniform, dim=1)  # (K * N, A, N * b)
        next_actions = next_actions.view(runs, n, -1, n, b).permute(0, 3, 4, 1, 2).reshape(runs * n, b, n, -1)
        target_critics = self.critics_at(self.target_critics, batch.next_obs)
        for part in self.parts:
            next_actions = part.target_actions(target_critics, next_actions)
        # `done` is always 0: the value bootstraps through the 25-step limit
        target = rewards + hp.gamma * target_critics.forward(next_actions)[0]

        first_weight = first_layer_weight(self.critics, self.critic_mask)
        q, hidden = self.critics.from_first_layer(linear(inputs, first_weight, self.critics.biases[0],
                                                         self.critics.one_by_one))
        error = q[..., 0] - target
        grads = self.critics.gradients(inputs, hidden, (2.0 / b) * error[..., None])
        if self.critic_mask is not None:
            grads[0] = grads[0] * self.critic_mask
        return clip_per_member(grads, hp.grad_clip), error

    def actor_gradients(self, batch: Batch, own_uniform: Tensor) -> tuple[list[Tensor], Tensor]:
        """The actors' clipped gradients and losses (K * N,) under the current critics; own_uniform: the Gumbel
        noise of the actors' fresh actions, (K * N, A, b). Logits, actions and their gradients are feature-major,
        (K * N, A, b)."""
        hp, n, b = self.hp, self.spec.num_agents, self.hp.batch_size
        runs = self.runs
        # Eq. 13: the actor's fresh action against the buffer's other actions, perturbed at that point
        own_obs = batch.obs.unflatten(0, (runs, n)).diagonal(dim1=1, dim2=3).permute(0, 3, 1, 2).flatten(0, 1)
        logits, hidden = self.actors.from_first_layer(linear(own_obs, self.actors.weights[0], self.actors.biases[0],
                                                             self.actors.one_by_one),
                                                      feature_major=True)
        own = gumbel_softmax(self.masked(logits, 1), own_uniform, dim=1)
        actions = batch.actions.contiguous()
        # learner k's own action in its agent's slot
        actions.unflatten(0, (runs, n)).diagonal(dim1=1, dim2=3).copy_(own.unflatten(0, (runs, n)).permute(0, 3, 2, 1))
        critics = self.critics_at(self.critics, batch.obs)
        for part in self.parts:
            actions = part.actor_actions(critics, actions)
        q, critic_hidden = critics.forward(actions)
        # loss_k = -mean_b Q_k + actor_reg * mean(logits_k^2); the perturbation carries no gradient, so dloss/dQ
        # reaches only the own action, then the softmax of the Gumbel-perturbed logits
        own_grad = critics.own_action_gradient(critic_hidden, torch.full_like(q, -1.0 / b))
        logit_grad = own * (own_grad - (own_grad * own).sum(1, keepdim=True))
        if self.own_widths is None:
            logit_grad += (2.0 * hp.actor_reg / logits[0].numel()) * logits
            loss = -q.mean(1) + hp.actor_reg * logits.square().mean((1, 2))
        else:  # the regulariser is the mean over each agent's own logits: padding counts neither in sum nor size
            logits = self.masked(logits, 1, 0.0)
            sizes = (self.own_widths * b)[:, None, None]
            logit_grad += (2.0 * hp.actor_reg / sizes) * logits
            loss = -q.mean(1) + hp.actor_reg * logits.square().sum((1, 2)) / sizes[:, 0, 0]
        grads = self.actors.gradients(own_obs, hidden, logit_grad, feature_major=True)
        return clip_per_member(grads, hp.grad_clip), loss

    def _step(self, optimizer: torch.optim.Optimizer, grads: list[Tensor]) -> None:
        n = self.spec.num_agents
        per_run = [grad[r * n:(r + 1) * n] for r in range(self.runs) for grad in grads]
        for param, grad in zip(optimizer.param_groups[0]["params"], per_run, strict=True):
            param.grad = grad
        optimizer.step()

    # ---- state -----------------------------------------------------------------------------------------------

    def actor_tensors(self, run: int = 0) -> dict[str, Tensor]:
        """Each agent's actor of run `run` at its true input and output widths: `actor.<agent>.<layer>.weight|bias`."""
        tensors = {}
        last = len(self.actors.weights) - 1
        for i, agent in enumerate(self.spec.agents):
            row = run * self.spec.num_agents + i
            for layer, (weight, bias) in enumerate(zip(self.actors.weights, self.actors.biases, strict=True)):
                rows = self.spec.obs_dims[i] if layer == 0 else weight.shape[1]
                columns = self.spec.act_dims[i] if layer == last else weight.shape[2]
                tensors[f"actor.{agent}.{layer}.weight"] = weight[row, :rows, :columns].detach().contiguous()
                tensors[f"actor.{agent}.{layer}.bias"] = bias[row, 0, :columns].detach().contiguous()
        return tensors
