"""MADDPG (Lowe et al. 2017): centralised critics Q_i(x, a_1..a_N) judged at the buffer's and the target
actors' actions, the registry's defaults."""

from __future__ import annotations

from agents.algorithms import Algorithm, register


@register
class MADDPG(Algorithm):
    name = "maddpg"
