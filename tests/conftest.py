"""Test session settings."""

from __future__ import annotations

import os

import torch

# under pytest-xdist each worker gets its share of the cores, so torch's thread pools do not oversubscribe them
_workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
torch.set_num_threads(max(1, (os.cpu_count() or 1) // _workers))
