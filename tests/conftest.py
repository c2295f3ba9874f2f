"""Test session settings."""

from __future__ import annotations

import os
import signal

import torch

# under pytest-xdist each worker gets its share of the cores, so torch's thread pools do not oversubscribe them
_workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
torch.set_num_threads(max(1, (os.cpu_count() or 1) // _workers))

# Started as a background job of a non-interactive shell (`pytest &` in a script), this process inherits SIGINT
# ignored, and an ignored signal stays ignored across exec: the Ctrl-C tests' subprocesses would never see theirs.
# A terminal's Ctrl-C, for this process and so for its children.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
