"""The arena's own error types: input a user can act on, refused with a message that says what to do.

Every such error is an `ArenaError`, which the command line reports as one line; anything else is a bug (in the
arena or a library it calls) and keeps its traceback. `ArenaError` is a ValueError, so code that catches bad
values keeps working.
"""

from __future__ import annotations


class ArenaError(ValueError):
    """Bad input that the message tells the user how to fix."""


class SettingsError(ArenaError):
    """A setting outside its range, or settings that contradict each other."""


class SchedulerError(ArenaError):
    """A dask scheduler that cannot be reached."""
