"""World profiles: which MPE the batched engine reproduces.

``mpe2`` is the maintained MPE (Farama's mpe2 1.1.x, PettingZoo wrappers included); ``mpe-2018`` is OpenAI's
2018 multi-agent particle environment that the M3DDPG paper ran on. They differ in exactly these places
(openai/multiagent-particle-envs ``multiagent/core.py``, ``environment.py`` and ``scenarios/`` against mpe2 1.1's
``_mpe_utils/core.py``, ``simple_env.py`` and its scenarios):

1. integration order: mpe2 moves positions with the *old* velocity, then updates the velocity; the 2018 world
   updates the velocity first and moves with the new one (semi-implicit Euler);
2. the movement action's sign: mpe2 ``u = [a2 - a1, a4 - a3]``, 2018 ``u = [a1 - a2, a3 - a4]``;
3. physical deception: the adversary's reward is minus the Euclidean distance to the goal in mpe2 and minus the
   squared distance in 2018;
4. action clipping, which is not part of either world but of how actions reach it: mpe2's PettingZoo envs wrap
   the world in ``ClipOutOfBoundsWrapper`` (actions clipped to the Box [0, 1]); the 2018 environment passed
   actions through unchanged. Policies that emit softmax vectors never notice the difference;
5. shared rewards: in a world the 2018 scenario marks ``collaborative`` (speaker-listener, reference) the 2018
   environment gives every agent the sum of all agents' rewards (its ``shared_reward``); mpe2 ignores the flag;
6. simple_reference: each agent's own reward is minus the squared distance in 2018 and minus the distance in mpe2,
   which also mixes it with the mean over agents by ``local_ratio`` (the 2018 world has no ``local_ratio``);
7. simple_world_comm: a prey's reward adds 0.05 times its distance to the nearest food in 2018 and subtracts it in
   mpe2.

8. simple_spread: each agent's own reward in 2018 is the whole landmark term (minus the sum over landmarks of the
   nearest agent's distance) minus one per agent it touches, itself included (its distance to itself, 0, is below
   twice its size), and the world is collaborative, so 5. sums it; mpe2 mixes the landmark term with minus one per
   *other* agent touched by ``local_ratio``.

Everything else in simple, simple_speaker_listener, simple_reference, simple_spread and simple_world_comm is the
same in both.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from arena.errors import SettingsError
from arena.settings import setting


@dataclass(frozen=True)
class Profile:
    name: str
    position_first: bool  # True: p += v dt with the old v, then v update (mpe2); False: v first (2018)
    action_sign: float  # +1: u = a[2] - a[1] (mpe2); -1: u = a[1] - a[2] (2018)
    squared_deception_adversary: bool  # physical deception adversary reward: -d^2 (2018) instead of -d
    clip_actions: bool  # clip actions to [0, 1] as mpe2's ClipOutOfBoundsWrapper does
    shared_collaborative_reward: bool  # every agent of a collaborative world gets the sum of all rewards (2018)
    squared_reference_reward: bool  # simple_reference: own reward -d^2 and no local_ratio mix (2018) instead of -d
    food_distance_bonus: bool  # world communication: prey gain (2018) or lose 0.05 x the nearest food's distance
    self_contact_navigation_reward: bool  # cooperative navigation: own reward landmark term - contacts, self included

    def __str__(self) -> str:
        return self.name


PROFILES: dict[str, Profile] = {
    "mpe2": Profile("mpe2", position_first=True, action_sign=1.0, squared_deception_adversary=False,
                    clip_actions=True, shared_collaborative_reward=False, squared_reference_reward=False,
                    food_distance_bonus=False, self_contact_navigation_reward=False),
    "mpe-2018": Profile("mpe-2018", position_first=False, action_sign=-1.0, squared_deception_adversary=True,
                        clip_actions=False, shared_collaborative_reward=True, squared_reference_reward=True,
                        food_distance_bonus=True, self_contact_navigation_reward=True),
}


def get_profile(name: str | Profile) -> Profile:
    if isinstance(name, Profile):
        return name
    try:
        return PROFILES[name]
    except KeyError:
        raise SettingsError(f"unknown profile {name!r}; valid profiles: {', '.join(PROFILES)}") from None


def profile_setting() -> Any:
    """The `profile` field of a settings dataclass."""
    return setting("mpe2", f"World: {' or '.join(PROFILES)}.")
