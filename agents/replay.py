"""A uniform replay buffer of joint transitions: one preallocated (runs, capacity, width) tensor used as a ring per
run, so adding B transitions of every run is one copy and sampling a minibatch for every learner of every run is
one gather. The runs of a stack fill in lockstep, so they share the cursor and the size."""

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
                 dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu", runs: int = 1) -> None:
        self.capacity, self.runs = capacity, runs
        # the shape of each of a Batch's fields in a row, in Batch's order
        self.shapes: tuple[tuple[int, ...], ...] = ((num_agents, max_obs), (num_agents, act_dim), (num_agents,),
                                                   (num_agents, max_obs))
        self.widths = [math.prod(shape) for shape in self.shapes]
        # left uninitialised: only the rows below `size` are ever read, so memory is taken as the buffer fills
        self.rows = torch.empty(runs, capacity, sum(self.widths), dtype=dtype, device=device)
        self.size = 0
        self.cursor = 0

    def __len__(self) -> int:
        return self.size

    def split(self, rows: Tensor) -> Batch:
        """Views of (..., width) rows as the fields of a Batch."""
        parts = rows.split(self.widths, -1)
        return Batch(*(part.unflatten(-1, shape) for part, shape in zip(parts, self.shapes, strict=True)))

    @staticmethod
    def row_bytes(num_agents: int, max_obs: int, act_dim: int, dtype: torch.dtype = torch.float32) -> int:
        """The bytes one transition takes."""
        return (2 * num_agents * max_obs + num_agents * act_dim + num_agents) * dtype.itemsize

    def add(self, batch: Batch) -> None:
        """Append B transitions of every run (leading dimensions (runs, B); a lone buffer also takes (B,)),
        overwriting the oldest once full."""
        lone = batch.obs.dim() == 3
        count = batch.obs.shape[0 if lone else 1]
        rows = torch.cat([field.reshape(self.runs, count, -1) for field in batch], 2)
        index = (self.cursor + torch.arange(count, device=rows.device)) % self.capacity
        self.rows.index_copy_(1, index, rows)
        self.cursor = (self.cursor + count) % self.capacity
        self.size = min(self.size + count, self.capacity)

    def sample_index(self, run: int, shape: tuple[int, ...], generator: torch.Generator) -> Tensor:
        """Uniformly drawn positions of run `run`'s rows, e.g. shape (learners, batch): one index set per
        learner, shared by every agent's data within it (as the released MADDPG code samples), for `gather`."""
        index = torch.randint(self.size, shape, generator=generator, device=self.rows.device)
        return index + run * self.capacity if run else index

    def gather(self, index: Tensor) -> Tensor:
        """Rows (*index.shape, width) at `sample_index` positions; `split` and `observations_and_actions` view
        them without copying."""
        # index_select on the flat index is about twice as fast on CPU as advanced indexing
        return self.rows.view(-1, self.rows.shape[-1]).index_select(0, index.flatten()).unflatten(0, index.shape)

    def sample(self, shape: tuple[int, ...], generator: torch.Generator) -> Tensor:
        """A lone buffer's rows (*shape, width) at uniformly drawn indices."""
        return self.gather(self.sample_index(0, shape, generator))

    def observations_and_actions(self, rows: Tensor) -> Tensor:
        """(..., N * max_obs + N * A): every agent's observation then every agent's action, side by side in a row
        and so in the order a centralised critic reads them."""
        return rows[..., : self.widths[0] + self.widths[1]]

    def state(self, run: int = 0) -> dict[str, Tensor]:
        """Run `run`'s filled rows, for checkpoints that resume training."""
        return {"replay.rows": self.rows[run, : self.size]}

    def load_state(self, tensors: dict[str, Tensor], cursor: int, run: int = 0) -> None:
        rows = tensors["replay.rows"]
        self.rows[run, : rows.shape[0]] = rows
        self.size, self.cursor = rows.shape[0], cursor
