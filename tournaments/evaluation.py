"""Evaluating a normal team against an adversary team on the fixed configurations, batched through the engine.

Reproducibility is by construction, not by luck of floating point:
- every configuration has its own fixed stream of Gumbel noise, row c of one (SET_SIZE, 25, N, A) tensor of
  uniforms drawn from `noise_seed`; all cells share it (common random numbers), so two cells differ only by
  their policies. A Box agent acts with softmax(logits + g), g = -log(-log U); an agent of a team that acts with
  discrete actions (mpe2's default) with argmax(logits + g), a categorical sample of softmax(logits) from the
  same noise (the Gumbel-max trick), stepped as the Box action mpe2 makes of that discrete action;
- a discrete agent that moves and speaks has more discrete actions than Box entries (simple_reference's
  Discrete(50) = 5 moves x 10 messages, of a Box 15; world communication's leader, Discrete(20) of a Box 9), so
  its network gives n logits. Only where such an agent plays are the stacked logits laid out wider, at W = the
  widest output in play (`ScenarioSpec.logit_width`), each agent's entries beyond its own output at -inf, and the
  noise with them: entries 0 .. action_width - 1 are the uniforms above, the ones a Box agent in that seat sees,
  and the entries beyond come from a second stream (`wide_uniforms`: a generator seeded with noise_seed +
  `WIDE_NOISE_SEED_OFFSET`, drawn (SET_SIZE, 25, N, max n - action_width) in float64, only when such a team
  plays). Every other cell, Box teams' above all, is computed as before, to the bit;
- configurations are always evaluated in the same aligned blocks of `BLOCK` (block b holds configurations
  b*BLOCK .. (b+1)*BLOCK - 1 of the set, even when fewer are asked for), because SIMD tails and BLAS kernels
  make the last bits of a float depend on the batch shape (measured: a batch of 257 or 3 differs from one of
  2500 in the 6th digit of a return). A configuration's result is therefore the same whatever `count`, the
  order of cells, the number of jobs or the machine's scheduling.

`BLOCK` is the whole set: one block of 2500 worlds is faster per cell than several smaller ones (measured by
`benchmarks/crossplay_speed.py`), and a smaller `count` costs at most one block.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch
from torch import Tensor

from agents.sampling import softmax
from agents.teams import Team, widened
from arena.configs import SET_SIZE, ConfigSet, load
from arena.devices import check_device, device_setting
from arena.envs import MAX_CYCLES, BatchedEnv, make
from arena.errors import SettingsError
from arena.profiles import get_profile, profile_setting
from arena.scenarios import get
from arena.settings import setting
from tournaments.threats import Episode, Threat

BLOCK = SET_SIZE
# the second noise stream's seed is noise_seed + this. torch's CPU generator keeps a seed's low 32 bits only (2**40
# would seed the first stream again), so: no noise seed below 2**31 seeds another's first stream
WIDE_NOISE_SEED_OFFSET = 2**31


@dataclass(frozen=True)
class EvaluationSettings:
    """Everything besides the two teams that determines an evaluation's numbers."""

    count: int = setting(SET_SIZE, f"Evaluate on the first N of the {SET_SIZE} fixed configurations.")
    deterministic: bool = setting(False, "Act with softmax(logits) instead of Gumbel-softmax samples.")
    noise_seed: int = setting(0, "Seed of the per-configuration Gumbel noise streams.")
    profile: str = profile_setting()
    dtype: str = setting("float32", "The teams' and the worlds' float type: float32 or float64.")
    device: str = device_setting()

    def __post_init__(self) -> None:
        if not isinstance(self.count, int) or not 1 <= self.count <= SET_SIZE:
            raise SettingsError(f"the number of configurations must be between 1 and {SET_SIZE}, got {self.count!r}")
        if self.dtype not in ("float32", "float64"):
            raise SettingsError(f"dtype must be float32 or float64, got {self.dtype!r}")
        get_profile(self.profile)
        check_device(self.device)

    def as_dict(self) -> dict[str, object]:
        return {"count": self.count, "deterministic": self.deterministic, "noise_seed": self.noise_seed,
                "profile": self.profile, "dtype": self.dtype, "device": self.device, "block": BLOCK}


@lru_cache(maxsize=8)
def uniforms(scenario: str, noise_seed: int) -> Tensor:
    spec = get(scenario)
    generator = torch.Generator().manual_seed(noise_seed)
    # drawn in float64 once, so float32 and float64 evaluations see the same noise up to rounding; at the widest
    # agent's width where widths differ (the noise on an agent's padding is never used)
    return torch.rand((SET_SIZE, MAX_CYCLES, spec.num_agents, spec.action_width), generator=generator,
                      dtype=torch.float64)


@lru_cache(maxsize=2)
def wide_uniforms(scenario: str, noise_seed: int) -> Tensor:
    """The noise of stacked logits beyond the action width, for discrete agents with more actions than Box entries:
    (SET_SIZE, 25, N, max(action_counts) - action_width) float64 from its own stream (the module docstring), so
    that drawing it changes no draw of `uniforms`; the same whichever agents play discretely."""
    spec = get(scenario)
    generator = torch.Generator().manual_seed(noise_seed + WIDE_NOISE_SEED_OFFSET)
    return torch.rand((SET_SIZE, MAX_CYCLES, spec.num_agents, max(spec.action_counts) - spec.action_width),
                      generator=generator, dtype=torch.float64)


def noise_uniforms(scenario: str, noise_seed: int, width: int | None = None) -> Tensor:
    """The uniforms of stacked logits of `width` (the action width unless told): `uniforms`, extended past the
    action width by `wide_uniforms`."""
    spec = get(scenario)
    shared = uniforms(spec.name, noise_seed)
    if width is None or width == spec.action_width:
        return shared
    return torch.cat((shared, wide_uniforms(spec.name, noise_seed)[..., : width - spec.action_width]), -1)


@lru_cache(maxsize=8)
def gumbel_noise(scenario: str, noise_seed: int, lo: int, hi: int, dtype: torch.dtype,
                 device: torch.device, width: int | None = None) -> Tensor:
    """-log(-log U) for configurations lo..hi-1, laid out (steps, N, B, width) for the stacked logits: computed
    once per process for the same arguments, not once per cell (the same floats; read-only to its users)."""
    u = noise_uniforms(scenario, noise_seed, width)[lo:hi].permute(1, 2, 0, 3)
    return (-torch.log(-torch.log(u))).to(dtype=dtype, device=device).contiguous()


def own_boxes(env: BatchedEnv, rows: Sequence[int], world: Tensor, width: int) -> Tensor:
    """World actions (D, B, world width) of agents `rows` as each one's own Box, in the padded layout (D, B, width)."""
    boxes = world.new_zeros(*world.shape[:2], width)
    for k, i in enumerate(rows):
        own = world[k, :, env.action_slices[i]]
        boxes[k, :, : own.shape[-1]] = own
    return boxes


@dataclass(frozen=True)
class EpisodeReturns:
    """Episode returns per configuration, in configuration order."""

    config: np.ndarray  # (C,) configuration ids
    normal: np.ndarray  # (C,) the normal team's return: the sum over steps of its members' mean reward
    adversary: np.ndarray  # (C,) the adversary team's return, likewise


# called with a block's first configuration, its worlds and the step's rewards (N, B) in the scenario's agent
# order: once after the reset (no rewards yet) and after every step
Watcher = Callable[[int, BatchedEnv, Tensor | None], None]


def evaluate(scenario: str, normal: Team, adversary: Team, settings: EvaluationSettings,
             configs: ConfigSet | None = None, watch: Watcher | None = None,
             threats: Sequence[Threat] = ()) -> EpisodeReturns:
    """Play `normal` against `adversary` on the first `settings.count` configurations of the fixed set, or of
    `configs` (another set drawn the same way, e.g. the zoo's held-out alpha-selection set). `watch` sees every
    step of every block (replays record a match from it). `threats` (`tournaments.threats`) perturb the physics,
    the observations the teams see and the actions the env receives, in order."""
    spec = get(scenario)
    configs = load(spec.name) if configs is None else configs
    if settings.count > len(configs):
        raise SettingsError(f"{spec.name}: {settings.count} configurations asked for, the set has {len(configs)}")
    dtype = getattr(torch, settings.dtype)
    device = torch.device(settings.device)
    if sorted(normal.agents) != sorted(spec.normal_team) or sorted(adversary.agents) != sorted(spec.adversary_team):
        raise ValueError(f"{spec.name}: the teams must be its normal team {list(spec.normal_team)} and its "
                         f"adversary {list(spec.adversary_team)}")
    # agent order of the stacked (normal, adversary) logits -> the scenario's order
    order = torch.tensor([(normal.agents + adversary.agents).index(agent) for agent in spec.agents], device=device)
    normal_rows = [spec.agents.index(agent) for agent in spec.normal_team]
    adversary_rows = [spec.agents.index(agent) for agent in spec.adversary_team]
    acting = [spec.agents.index(agent) for team in (normal, adversary) if team.outputs_actions for agent in team.agents]
    discrete_agents = [agent for team in (normal, adversary) for agent in team.discrete_agents]
    discrete = [spec.agents.index(agent) for agent in discrete_agents]
    discrete_rows = torch.tensor(discrete, dtype=torch.long)[:, None]  # each agent indexes its own table
    # W: the action width A, or wider where a discrete agent has more actions than Box entries (module docstring)
    width = spec.logit_width(discrete_agents)
    wide = width > spec.action_width
    # agents of different widths: padding logits at -inf, and each agent's own Box stepped as a dict
    widths = torch.tensor(spec.output_widths(discrete_agents), device=device)[:, None, None]
    padding = torch.arange(width, device=device) >= widths if spec.mixed_widths or wide else None  # (N, 1, W)
    shifts = [shift for threat in threats if (shift := threat.dynamics(spec)) is not None]
    if len(shifts) > 1:
        raise SettingsError(f"{spec.name}: one threat at a time may shift the physics")
    env = None
    normal_returns, adversary_returns = [], []
    for block in range(math.ceil(settings.count / BLOCK)):
        lo, hi = block * BLOCK, min((block + 1) * BLOCK, len(configs))
        if env is None or env.num_envs != hi - lo:
            env = make(spec.name, hi - lo, profile=settings.profile, dtype=dtype, device=device,
                       dynamics=shifts[0] if shifts else None)
        noise = None if settings.deterministic else gumbel_noise(spec.name, settings.noise_seed, lo, hi, dtype,
                                                                 device, width)
        episode = Episode(spec, lo, hi, settings.noise_seed, dtype, device, {"normal": normal, "adversary": adversary})
        obs = env.reset(configs[lo:hi])
        if watch is not None:
            watch(lo, env, None)
        returns = torch.zeros(spec.num_agents, hi - lo, dtype=dtype, device=device)
        with torch.no_grad():
            for t in range(MAX_CYCLES):
                episode.step, episode.noise = t, None if noise is None else noise[t]
                for threat in threats:
                    obs = threat.observe(obs, episode)
                episode.obs = obs
                stacked = (normal.logits(obs), adversary.logits(obs))
                logits = torch.cat([widened(part, width) for part in stacked] if wide else stacked)[order]  # (N, B, W)
                masked = logits if padding is None else logits.masked_fill(padding, -math.inf)
                noisy = masked if noise is None else masked + noise[t]
                # Box agents act on the first A entries, as in a cell without wide agents
                actions = softmax(noisy[..., : spec.action_width] if wide else noisy)
                if discrete:  # a categorical sample under the same noise (Gumbel-max), or the argmax: its Box action
                    boxes = env.discrete_actions[discrete_rows, noisy[discrete].argmax(-1)]
                    actions[discrete] = boxes if padding is None else own_boxes(env, discrete, boxes, spec.action_width)
                if acting:  # the noise stays aligned with the agents whatever the teams output
                    actions[acting] = logits[acting, :, : spec.action_width]
                for threat in threats:
                    actions = threat.act(actions, episode)
                step = env.step(actions.transpose(0, 1) if padding is None else
                                {agent: actions[i, :, :width] for i, (agent, width)
                                 in enumerate(zip(spec.agents, spec.act_dims, strict=True))})
                rewards = torch.stack([step.rewards[agent] for agent in spec.agents])
                returns += rewards
                obs = step.obs
                if watch is not None:
                    watch(lo, env, rewards)
        normal_returns.append(returns[normal_rows].mean(0))
        adversary_returns.append(returns[adversary_rows].mean(0))
    count = settings.count
    return EpisodeReturns(configs.index[:count].copy(),
                          torch.cat(normal_returns)[:count].double().cpu().numpy(),
                          torch.cat(adversary_returns)[:count].double().cpu().numpy())
