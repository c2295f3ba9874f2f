"""Train AgileRL's MADDPG briefly on arena's PettingZoo view, vectorised by AgileRL's own AsyncPettingZooVecEnv,
exactly as one trains on mpe2's env: the view is a drop-in (same spaces, same worlds for the same seed, and every
copy of an unseeded env draws worlds of its own).

AgileRL pins pettingzoo and tensordict versions that differ from the ones arena's tests use, so install it in
an environment of its own:

    python -m venv agilerl-env && agilerl-env/bin/pip install agilerl -e .
    agilerl-env/bin/python examples/agilerl_maddpg.py --env predator-prey --steps 20000
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from agilerl.algorithms import MADDPG
from agilerl.components.data import MultiAgentTransition, transition_to_tensordict
from agilerl.components.replay_buffer import ReplayBuffer
from agilerl.vector.pz_async_vec_env import AsyncPettingZooVecEnv

from arena.envs import to_pettingzoo


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="predator-prey", help="A scenario name or mpe2 id.")
    parser.add_argument("--steps", type=int, default=20_000, help="Environment steps, summed over the copies.")
    parser.add_argument("--num-envs", type=int, default=8, help="Vectorised copies of the env.")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    torch.manual_seed(args.seed)
    env = AsyncPettingZooVecEnv([lambda: to_pettingzoo(args.env, continuous_actions=True)
                                 for _ in range(args.num_envs)])
    agents = env.possible_agents
    agent = MADDPG([env.single_observation_space(a) for a in agents],
                   [env.single_action_space(a) for a in agents], agent_ids=agents, batch_size=256, learn_step=100,
                   vect_noise_dim=args.num_envs)
    memory = ReplayBuffer(max_size=100_000)

    obs, info = env.reset()
    starts = np.concatenate([obs[a] for a in agents], axis=1)
    print(f"{args.num_envs} copies, {len({row.tobytes() for row in starts})} distinct start worlds")
    returns, totals, began = [], np.zeros(args.num_envs), time.time()
    for step in range(args.steps // args.num_envs):
        action, raw_action = agent.get_action(obs, infos=info)
        next_obs, reward, termination, truncation, info = env.step(action)
        transition = transition_to_tensordict(MultiAgentTransition(obs=obs, action=raw_action, reward=reward,
                                                                   next_obs=next_obs, done=termination))
        transition.batch_size = torch.Size([args.num_envs])
        memory.add(transition)
        if len(memory) >= agent.batch_size and step % max(1, agent.learn_step // args.num_envs) == 0:
            agent.learn(memory.sample(agent.batch_size))
        totals += np.mean([reward[a] for a in agents], axis=0)
        done = np.asarray(truncation[agents[0]], dtype=bool)
        if done.any():  # the vectorised env resets finished copies itself
            returns += totals[done].tolist()
            totals[done] = 0.0
            agent.reset_action_noise(np.flatnonzero(done).tolist())
        obs = next_obs
    env.close()
    tenth = max(1, len(returns) // 10)
    print(f"{len(returns)} episodes in {time.time() - began:.0f} s; mean return per agent and step summed over "
          f"the episode: first {tenth} episodes {np.mean(returns[:tenth]):.2f}, last {tenth} "
          f"{np.mean(returns[-tenth:]):.2f}")


if __name__ == "__main__":
    main()
