"""A uniform replay buffer of joint transitions, preallocated as tensors (a ring of `capacity` rows)."""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor


class Batch(NamedTuple):
    obs: Tensor  # (..., N, max_obs): every agent's observation, zero-padded to the widest
    actions: Tensor  # (..., N, A)
    rewards: Tensor  # (..., N)
    next_obs: Tensor  # (..., N, max_obs)


class ReplayBuffer:
    def __init__(self, capacity: int, num_agents: int, max_obs: int, act_dim: int,
                 dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu") -> None:
        self.capacity = capacity
        kw = {"dtype": dtype, "device": device}
        self.storage = Batch(
            obs=torch.zeros(capacity, num_agents, max_obs, **kw),
            actions=torch.zeros(capacity, num_agents, act_dim, **kw),
            rewards=torch.zeros(capacity, num_agents, **kw),
            next_obs=torch.zeros(capacity, num_agents, max_obs, **kw),
        )
        self.size = 0
        self.cursor = 0

    def __len__(self) -> int:
        return self.size

    def add(self, batch: Batch) -> None:
        """Append B transitions (leading dimension B), overwriting the oldest once full."""
        count = batch.obs.shape[0]
        rows = (self.cursor + torch.arange(count, device=batch.obs.device)) % self.capacity
        for store, values in zip(self.storage, batch, strict=True):
            store.index_copy_(0, rows, values)
        self.cursor = (self.cursor + count) % self.capacity
        self.size = min(self.size + count, self.capacity)

    def sample(self, shape: tuple[int, ...], generator: torch.Generator) -> Batch:
        """Transitions at uniformly drawn rows, e.g. shape (learners, batch): one index set per learner,
        shared by every agent's data within it (as the released MADDPG code samples)."""
        device = self.storage.obs.device
        index = torch.randint(self.size, shape, generator=generator, device=device)
        return Batch(*(store[index] for store in self.storage))

    def state(self) -> dict[str, Tensor]:
        """The filled rows, for checkpoints that resume training."""
        return {f"replay.{name}": store[: self.size] for name, store in zip(Batch._fields, self.storage, strict=True)}

    def load_state(self, tensors: dict[str, Tensor], cursor: int) -> None:
        size = tensors["replay.obs"].shape[0]
        for name, store in zip(Batch._fields, self.storage, strict=True):
            store[:size] = tensors[f"replay.{name}"]
        self.size, self.cursor = size, cursor
