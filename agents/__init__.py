"""Learners, policies and checkpoints: MADDPG, M3DDPG (MAAL) and DDPG on the batched particle worlds."""
