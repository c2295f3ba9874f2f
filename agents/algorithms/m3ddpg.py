"""M3DDPG (Li et al. 2019): MADDPG whose critic target (Eq. 14) and actor loss (Eq. 13) are taken at the other
agents' worst-case actions, found by MAAL (`agents.maal`).

MAAL rates (member i, agent j): alpha for opponents, alpha_team for teammates, never the member's own agent;
the `reference-code` variant is the released code's: every other agent gets alpha in the critic target, and the
actor ignores its perturbed Q.

In a cooperative scenario (no adversary team) every other agent is treated as the worst case's: it gets alpha.
This is the minimax objective as the paper writes it, Eqs. 6-10, a minimisation over every a_j with j != i
(Eqs. 13-14 perturb every j != i at rate alpha_j); the paper's split into competitors and "(smaller)
perturbations to collaborators" (end of section 4) is for mixed scenarios, and here it would leave only
alpha_team, 1e-5 by default: M3DDPG would be MADDPG in all but name.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import torch
from torch import Tensor

from agents import maal
from agents.algorithms import Algorithm, Member, register

if TYPE_CHECKING:
    from agents.learner import CriticsAt


@register
class M3DDPG(Algorithm):
    name = "m3ddpg"

    def __init__(self, members: Sequence[Member], rows: int, dtype: torch.dtype, device: torch.device) -> None:
        super().__init__(members, rows, dtype, device)
        agents = members[0].spec.num_agents if members else 0
        critic = torch.zeros(rows, agents, dtype=dtype)
        actor = torch.zeros(rows, agents, dtype=dtype)
        for member in members:
            spec, hp, i = member.spec, member.hp, member.agent
            team = [spec.role(agent) for agent in spec.agents]
            cooperative = not spec.adversary_team
            for j in range(agents):
                if j == i:
                    continue
                if hp.maal_variant == "paper":
                    opponent = cooperative or team[i] != team[j]
                    critic[member.row, j] = actor[member.row, j] = hp.alpha if opponent else hp.alpha_team
                else:
                    critic[member.row, j] = hp.alpha
        self.critic_rates, self.actor_rates = critic.to(device), actor.to(device)
        self.steps = max((member.hp.maal_steps for member in members), default=1)
        # fixed at construction, so the update round never reads a device value to decide its path
        self.critic_maal, self.actor_maal = bool(critic.any()), bool(actor.any())

    def target_actions(self, critics: CriticsAt, actions: Tensor) -> Tensor:
        if not self.critic_maal:
            return actions
        return maal.perturb(critics.action_gradient, actions, self.critic_rates, self.steps)

    def actor_actions(self, critics: CriticsAt, actions: Tensor) -> Tensor:
        if not self.actor_maal:
            return actions
        return maal.perturb(critics.action_gradient, actions, self.actor_rates, self.steps)
