"""The agents layer's error types, in a module of their own so that the checkpoint reader and the ONNX reader
(which checks the models a checkpoint holds) share them without importing each other."""

from __future__ import annotations

from arena.errors import ArenaError


class CheckpointError(ArenaError):
    """A checkpoint that is missing, malformed, corrupt, or does not fit the scenario it claims."""


class TrainingStateError(ArenaError):
    """A training run's resumable state that is missing or unreadable, or was saved with other settings or at
    other episodes than the runs it is to resume with."""
