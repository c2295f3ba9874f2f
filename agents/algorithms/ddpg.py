"""DDPG, Lowe et al. 2017's baseline: each agent's critic is local, Q_i(o_i, a_i), as the released code's
`local_q_func`; otherwise MADDPG."""

from __future__ import annotations

from agents.algorithms import Algorithm, Member, register


@register
class DDPG(Algorithm):
    name = "ddpg"

    @classmethod
    def critic_inputs(cls, member: Member) -> tuple[int, ...]:
        return (member.agent,)
