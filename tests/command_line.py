"""The `arena` command line driven from the tests as a user drives it: `arena.cli.main` with the user's argv, its
exit code, stdout and stderr captured.

`in_process` runs it in the test's own process, which has the library imported already: a refusal costs
milliseconds instead of the seconds a fresh interpreter spends importing torch, pandas and matplotlib. What
only a separate process shows (the installed script, signals, start-up imports) is tested with `subprocess`.
"""

from __future__ import annotations

import contextlib
import io
import sys
import traceback
import warnings
from dataclasses import dataclass
from unittest import mock

from arena.cli import main


@dataclass(frozen=True)
class Done:
    """What a user's shell would see: like `subprocess.CompletedProcess` for the fields the tests read."""

    returncode: int
    stdout: str
    stderr: str


def in_process(*args: str) -> Done:
    """`arena ARGS...` in this process. An exception escaping `main` ends as the interpreter would end it: its
    traceback on stderr and exit code 1, so a test that forbids tracebacks sees it."""
    out, err = io.StringIO(), io.StringIO()
    formatwarning = warnings.formatwarning  # main() sets its one-line format for the process
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
            mock.patch.object(sys, "argv", ["arena", *args]):
        try:
            main()
            code = 0
        except SystemExit as done:
            code = done.code if isinstance(done.code, int) else (0 if done.code is None else 1)
        except Exception:  # what the interpreter shows for an uncaught exception
            traceback.print_exc()
            code = 1
        finally:
            warnings.formatwarning = formatwarning
    return Done(code, out.getvalue(), err.getvalue())
