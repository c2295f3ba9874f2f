"""A uniform replay buffer of joint transitions: one preallocated (capacity, width) tensor used as a ring, so
adding B transitions is one copy and sampling a minibatch for every learner is one gather."""

from __future__ import annotations

import math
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
        # the shape of each of a Batch's fields in a row, in Batch's order
        self.shapes: tuple[tuple[int, ...], ...] = ((num_agents, max_obs), (num_agents, act_dim), (num_agents,),
                                                   (num_agents, max_obs))
        self.widths = [math.prod(shape) for shape in self.shapes]
        self.rows = torch.zeros(capacity, sum(self.widths), dtype=dtype, device=device)
        self.size = 0
        self.cursor = 0

    def __len__(self) -> int:
        return self.size

    def split(self, rows: Tensor) -> Batch:
        """Views of (..., width) rows as the fields of a Batch."""
        parts = rows.split(self.widths, -1)
        return Batch(*(part.unflatten(-1, shape) for part, shape in zip(parts, self.shapes, strict=True)))

    def add(self, batch: Batch) -> None:
        """Append B transitions (leading dimension B), overwriting the oldest once full."""
        count = batch.obs.shape[0]
        rows = torch.cat([field.reshape(count, -1) for field in batch], 1)
        index = (self.cursor + torch.arange(count, device=rows.device)) % self.capacity
        self.rows.index_copy_(0, index, rows)
        self.cursor = (self.cursor + count) % self.capacity
        self.size = min(self.size + count, self.capacity)

    def sample(self, shape: tuple[int, ...], generator: torch.Generator) -> Tensor:
        """Rows (*shape, width) at uniformly drawn indices, e.g. shape (learners, batch): one index set per
        learner, shared by every agent's data within it (as the released MADDPG code samples). `split` and
        `observations_and_actions` view them without copying."""
        index = torch.randint(self.size, shape, generator=generator, device=self.rows.device)
        # index_select on the flat index is about twice as fast on CPU as advanced indexing
        return self.rows.index_select(0, index.flatten()).unflatten(0, shape)

    def observations_and_actions(self, rows: Tensor) -> Tensor:
        """(..., N * max_obs + N * A): every agent's observation then every agent's action, side by side in a row
        and so in the order a centralised critic reads them."""
        return rows[..., : self.widths[0] + self.widths[1]]

    def state(self) -> dict[str, Tensor]:
        """The filled rows, for checkpoints that resume training."""
        return {"replay.rows": self.rows[: self.size]}

    def load_state(self, tensors: dict[str, Tensor], cursor: int) -> None:
        rows = tensors["replay.rows"]
        self.rows[: rows.shape[0]] = rows
        self.size, self.cursor = rows.shape[0], cursor
