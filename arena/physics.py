"""Particle-world physics on batched state arrays.

The world is plain tensors laid out entity-major and batch-last: agent positions and velocities ``(N, 2, B)``
and landmark positions ``(L, 2, B)`` (no landmark in the four scenarios ever moves). Batch-last keeps every
elementwise operation a long contiguous loop over worlds, which is what vectorises on a CPU. One step is a
function of (state, actions) with no Python loop over worlds, agents or entity pairs: contacts are evaluated for
every colliding pair at once and scattered back onto the agents with one incidence-matrix product.
Constants are mpe2's ``World`` defaults, identical in the 2018 MPE. `Dynamics` scales them per agent (a shifted
world for robustness tests); without it the step is exactly mpe2's.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor
from torch.nn import functional

from arena.profiles import Profile

DT = 0.1
DAMPING = 0.25
CONTACT_FORCE = 1e2
CONTACT_MARGIN = 1e-3
DEFAULT_ACCEL = 5.0  # mpe2 `_set_action` sensitivity when an agent's accel is unset
MOVES = 5  # a movement action's entries or choices: still, -x, +x, -y, +y (mpe2's dim_p * 2 + 1)


@dataclass(frozen=True)
class Bodies:
    """Physical properties of a scenario's entities, agents in mpe2 order, then landmarks."""

    agent_size: tuple[float, ...]
    landmark_size: tuple[float, ...]
    agent_collide: tuple[bool, ...]
    landmark_collide: tuple[bool, ...]
    movable: tuple[bool, ...]  # per agent; one that does not move (crypto, the speaker) is never pushed either
    accel: tuple[float, ...] = ()  # per agent; () means DEFAULT_ACCEL for all
    max_speed: tuple[float | None, ...] = ()  # per agent; () means no limit for any


@dataclass(frozen=True)
class Dynamics:
    """Per-agent factors on the physics, agents in mpe2 order; 1 leaves a quantity as the scenario has it.
    `mass` divides the forces on the agent (mpe2's ``p_force / mass``; every agent's mass is 1), `damping` scales
    DAMPING, `accel` the movement sensitivity and `max_speed` the speed limit (where the agent has one)."""

    mass: tuple[float, ...]
    damping: tuple[float, ...]
    accel: tuple[float, ...]
    max_speed: tuple[float, ...]

    @classmethod
    def scaling(cls, num_agents: int, quantity: str, agents: Sequence[int], factor: float) -> Dynamics:
        """`quantity` (a field name) of the agents at `agents` multiplied by `factor`, everything else as it is."""
        factors = {name: (1.0,) * num_agents for name in QUANTITIES}
        factors[quantity] = tuple(factor if i in agents else 1.0 for i in range(num_agents))
        return cls(**factors)


QUANTITIES = ("mass", "damping", "accel", "max_speed")


class Physics:
    """Batched contact forces and integration for one scenario, on one dtype and device."""

    def __init__(self, bodies: Bodies, profile: Profile, dtype: torch.dtype, device: torch.device,
                 blocks: int = 1, dynamics: Dynamics | None = None) -> None:
        self.movable = any(bodies.movable)
        self.blocks = blocks  # worlds in this many equal blocks, each computed as a batch of its own would be
        self.position_first = profile.position_first
        self.action_sign = profile.action_sign
        num_agents = len(bodies.agent_size)
        sizes = bodies.agent_size + bodies.landmark_size
        collide = bodies.agent_collide + bodies.landmark_collide
        moves = bodies.movable + (False,) * len(bodies.landmark_size)  # no landmark moves
        # mpe2 visits each unordered pair once; one matters when both collide and one of them moves
        pairs = [(a, b) for a, b in itertools.combinations(range(len(sizes)), 2)
                 if collide[a] and collide[b] and (moves[a] or moves[b])]
        self.has_contacts = bool(pairs)
        if pairs:
            first, second = zip(*pairs, strict=True)
            self.pair_first = torch.tensor(first, device=device)
            self.pair_second = torch.tensor(second, device=device)
            self.pair_min_dist = torch.tensor([[sizes[a] + sizes[b]] for a, b in pairs], dtype=dtype, device=device)
            # incidence[n, p] = +1 / -1 when agent n is the first / second entity of pair p and moves (mpe2: +f on
            # a, -f on b, each only if it is movable)
            incidence = torch.zeros(num_agents, len(pairs), dtype=dtype)
            for p, (a, b) in enumerate(pairs):
                if moves[a]:
                    incidence[a, p] = 1.0
                if moves[b]:
                    incidence[b, p] = -1.0
            self.incidence = incidence.to(device)
        accel = bodies.accel or (DEFAULT_ACCEL,) * num_agents
        self.accel = torch.tensor(accel, dtype=dtype, device=device)[:, None, None]
        limits = bodies.max_speed or (None,) * num_agents
        self.has_speed_limit = any(limit is not None for limit in limits)
        self.max_speed = torch.tensor([torch.inf if s is None else s for s in limits], dtype=dtype,
                                      device=device)[:, None, None]
        self.mass: Tensor | None = None
        self.damping: Tensor | None = None
        if dynamics is not None:
            def factors(values: tuple[float, ...]) -> Tensor:
                if len(values) != num_agents:
                    raise ValueError(f"dynamics need one factor per agent ({num_agents}), got {len(values)}")
                return torch.tensor(values, dtype=dtype, device=device)[:, None, None]

            self.accel = self.accel * factors(dynamics.accel)
            self.max_speed = self.max_speed * factors(dynamics.max_speed)
            self.mass = factors(dynamics.mass)
            self.damping = DAMPING * factors(dynamics.damping)

    def movement(self, actions: Tensor) -> Tensor:
        """Movement force u (N, 2, B) from world actions (N, width, B) whose first 5 entries are the movement
        (zeros for an agent that does not move): [a2 - a1, a4 - a3] * accel."""
        u = actions[:, 2:5:2] - actions[:, 1:4:2]
        if self.action_sign < 0:
            u = -u
        return u * self.accel

    def contact_forces(self, agent_pos: Tensor, landmark_pos: Tensor) -> Tensor:
        """Sum of soft contact forces on each agent (N, 2, B): mpe2's `get_collision_force` for every pair."""
        entities = torch.cat((agent_pos, landmark_pos), dim=0)
        delta = entities[self.pair_first] - entities[self.pair_second]  # (P, 2, B)
        dist = delta.square().sum(1).sqrt()
        # penetration = logaddexp(0, -(dist - dist_min) / k) * k, i.e. a softplus with sharpness 1/k
        overlap = -(dist - self.pair_min_dist) / CONTACT_MARGIN
        if self.blocks > 1:  # softplus rounds its vectorised body and its scalar tail differently: block by block,
            # every block's numbers are those of a batch of its own
            soft = torch.cat([functional.softplus(block.contiguous()) for block in overlap.chunk(self.blocks, -1)], -1)
        else:
            soft = functional.softplus(overlap)
        penetration = soft * CONTACT_MARGIN
        force = CONTACT_FORCE * delta / dist[:, None] * penetration[:, None]
        return (self.incidence @ force.flatten(1)).view_as(agent_pos)

    def step(self, agent_pos: Tensor, agent_vel: Tensor, landmark_pos: Tensor,
             actions: Tensor) -> tuple[Tensor, Tensor]:
        """Advance positions and velocities by one dt under the world actions (N, width, B). An agent that does not
        move has no movement and no contact force, so from rest it stays where it is: p + 0 dt and 0 (1 - damping)
        + 0 dt are exact."""
        if not self.movable:
            return agent_pos, agent_vel
        force = self.movement(actions)
        if self.has_contacts:
            force = force + self.contact_forces(agent_pos, landmark_pos)
        if self.position_first:  # mpe2: move with the old velocity
            agent_pos = agent_pos + agent_vel * DT
        if self.mass is None or self.damping is None:
            agent_vel = agent_vel * (1 - DAMPING) + force * DT  # mass is 1
        else:  # shifted: at factors of 1 the same floats, since x / 1 and 0.25 * 1 are exact
            agent_vel = agent_vel * (1 - self.damping) + force / self.mass * DT
        if self.has_speed_limit:
            speed = agent_vel.square().sum(1, keepdim=True).sqrt()
            agent_vel = torch.where(speed > self.max_speed, agent_vel / speed * self.max_speed, agent_vel)
        if not self.position_first:  # 2018 MPE: move with the new velocity
            agent_pos = agent_pos + agent_vel * DT
        return agent_pos, agent_vel
